"""`pmech check-driver`: is the drive driver running on this graph conformant to msg_docs/?
(``--driver SPEC``: is that in-process DriveHardware fit for the loop's own thread?)
Each check passes, warns or fails with its figures (drivers/checker.py, core/conformance.py);
the exit code is 0 when none fails, 3 otherwise (as a cell run that lost control)."""

from __future__ import annotations

import argparse
import json

from .common import LostControl, load_config


def cmd_check_driver(args: argparse.Namespace) -> None:
    p = load_config(args.config, args.set)
    if args.driver:  # a DriveHardware the loop's own thread would host (drivers/hw_checker.py)
        from ..drivers import hw_checker
        checks = hw_checker.check(args.driver, p, args.probe_torque)
    else:
        from ..drivers.checker import Checker
        checker = Checker(p, args.namespace or "", args.probe_torque)
        try:
            checks = checker.run(args.driver_node)
        finally:
            checker.close()
    from ..core.conformance import verdict
    result = verdict(checks)
    if args.json:
        print(json.dumps({"result": result, "checks": [c.as_dict() for c in checks]}, indent=2))
    else:
        width = max(len(c.name) for c in checks)
        for c in checks:
            print(f"{c.status.upper():4}  {c.name:<{width}}  {c.summary}")
        print(f"check-driver: {result.upper()}")
    if result != "pass":
        raise LostControl(f"the driver does not follow msg_docs/: "
                          f"{', '.join(c.name for c in checks if c.status == 'fail')}")
