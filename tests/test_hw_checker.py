"""`pmech check-driver --driver SPEC` (drivers/hw_checker.py): an in-process DriveHardware
checked as the loop's own thread uses it. Wall clock: the timing checks may warn on a
loaded host; what a check finds about the hardware itself does not depend on the host."""

import math
import subprocess
import sys
import time

from pmech_ros.core import conformance as C
from pmech_ros.core import params as P
from pmech_ros.drivers import hw_checker
from pmech_ros.drivers.hardware import Encoders
from pmech_ros.drivers.simulated import SimulatedDrives
from tests.conftest import PAPER, ROOT

NAMES = ["bring-up", "drive state", "units and ranges", "period budget", "stale command"]


class DegreesDrives(SimulatedDrives):
    """Encoders in degrees: a unit a vendor's first draft gets wrong."""

    def read(self):
        e = super().read()
        return Encoders(*(tuple(math.degrees(v) for v in pair)
                          for pair in (e.q, e.q_dot, e.phi, e.phi_dot)))


class Unreachable(SimulatedDrives):
    def __init__(self, params):
        raise OSError("no such device: can7")


def params(**changes):
    return P.override(P.load_file(PAPER), **{
        "can.channel": f"pmech-check-{time.monotonic_ns()}", **changes})


def by_name(checks):
    return {c.name: c for c in checks}


def test_the_canopen_drives_pass_and_stop_by_themselves_on_a_stale_command():
    checks = hw_checker.check("canopen", params(), 0.05)
    assert [c.name for c in checks] == NAMES
    got = by_name(checks)
    assert got["bring-up"].status == C.PASS and "500 Hz" in got["bring-up"].summary
    assert got["units and ranges"].status == C.PASS
    stale = got["stale command"]
    # the drives' RPDO deadline, EMCY 0x8250 (on a host that stalls the process past the
    # consumer time, their heartbeat consumer's may come first: also their own stop; one that
    # stalled the probing past the stale limit leaves the check not judged)
    assert stale.status == C.PASS and "the drives stopped by themselves" in stale.summary or \
        stale.status == C.WARN and stale.summary.startswith("not judged"), stale
    assert C.verdict(checks) == "pass"


def test_hardware_without_a_watchdog_of_its_own_is_warned_about():
    got = by_name(hw_checker.check("sim", params(), 0.05))
    assert got["stale command"].status == C.WARN
    assert "no stop of the drives' own" in got["stale command"].summary


def test_encoders_in_degrees_fail_naming_the_unit():
    got = by_name(hw_checker.check("tests.test_hw_checker:DegreesDrives", params(), 0.05))
    assert got["units and ranges"].status == C.FAIL
    assert "in degrees" in got["units and ranges"].summary


def test_hardware_that_cannot_be_built_fails_its_bring_up_naming_why():
    (only,) = hw_checker.check("tests.test_hw_checker:Unreachable", params(), 0.05)
    assert only.status == C.FAIL and only.summary == \
        "--driver tests.test_hw_checker:Unreachable: OSError: no such device: can7"
    (named,) = hw_checker.check("nosuch", params(), 0.05)
    assert named.summary.startswith("--driver nosuch: not topic, a registered name")


def test_pmech_check_driver_takes_the_in_process_driver():
    r = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "check-driver", "--config",
                        str(PAPER), "--driver", "tests.test_hw_checker:DegreesDrives"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 3 and "FAIL  units and ranges" in r.stdout, r.stdout + r.stderr
    assert "check-driver: FAIL" in r.stdout
