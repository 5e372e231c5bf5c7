"""`pmech check-driver --driver SPEC`: a ``DriveHardware`` the loop's own thread would host
(drivers/host.py), checked as that thread uses it, on the wall clock at the rate it runs at:

* bring-up: the class found and built (a fieldbus brings its drives up here), at the rate
  its bus carries (``loop_rate``), said;
* drive state: no fault and no stop of the drives' own at start;
* units and ranges: what ``read`` gives is SI and one pose of this mechanism (the loop
  closes: core/conformance.py, as for a driver node);
* period budget: ``read`` + ``write`` (the hardware's share of a period) against the period,
  while probing torques of ``probe_torque`` alternate in sign (the mechanism starts at rest);
* stale command: ``write`` stops, ``read`` goes on: the drives must stop by themselves
  (``stopping`` or ``fault``) within the cell's stale limit plus a margin. A loop thread
  that stalls stops its writes exactly so; hardware without a watchdog of its own would
  hold the last torque, which is a warning (the simulated mechanism has none: the loop's
  own rules stop it when the loop runs).
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np

from ..core import conformance as C
from ..core.cell import drive_stale_steps
from ..core.kinematics import Geometry
from ..core.params import Params, override
from ..rt.periodic import PeriodClock
from . import registry

PROBE_S = 0.3  # the probing phase
STALE_MARGIN_S = 0.2  # past the stale limit, for the drives' own stop to be reported


def check(spec: str, params: Params, probe_torque: float) -> list[C.Check]:
    # the loop's own thread's settings (cli/loop_run.py): the GIL handed on within 0.1 ms,
    # not 5 (a fieldbus's receiving threads would otherwise hold the loop's periods)
    sys.setswitchinterval(1e-4)
    params = override(params, **{"simulation.start_at_rest": True})
    t0 = time.monotonic()
    try:
        hw, params, why = registry.build(spec, params, rate_asked=False)
    except Exception as e:  # noqa: BLE001 (whatever a vendor's constructor raises is the finding)
        return [C.Check("bring-up", C.FAIL, str(e) if isinstance(e, ValueError)
                        else f"--driver {spec}: {type(e).__name__}: {e}")]
    rate = float(params.simulation.rate_hz)
    note = f" ({why})" if why else ""
    checks = [C.Check("bring-up", C.PASS, f"{type(hw).__name__} built in "
                      f"{time.monotonic() - t0:.2f} s; {rate:g} Hz{note}", {"rate_hz": rate})]
    try:
        checks += _checks(hw, params, probe_torque)
    finally:
        hw.close()
    return checks


def _checks(hw: Any, params: Params, probe_torque: float) -> list[C.Check]:
    dt = params.dt
    out = []
    why = hw.fault() or hw.stopping()
    out.append(C.Check("drive state", C.FAIL if why else C.PASS,
                       f"at start: {why}" if why else "no fault, no stop of their own"))
    clock = PeriodClock(round(dt * 1e9))
    positions, velocities, spent = [], [], []
    n = max(int(PROBE_S / dt), 20)
    early = None  # the drives' own stop while probed: this host stalled past the stale limit
    for k in range(n):
        clock.wait()
        t = time.monotonic()
        enc = hw.read()
        sign = 1.0 if (k // 20) % 2 == 0 else -1.0
        hw.write((sign * probe_torque,) * 4)
        spent.append(time.monotonic() - t)
        positions.append((*enc.q, *enc.phi))
        velocities.append((*enc.q_dot, *enc.phi_dot))
        early = hw.stopping() or hw.fault()
        if early is not None:
            break
    out.append(C.units_and_ranges(Geometry.from_params(params), positions, velocities))
    p99 = float(np.quantile(spent, 0.99))
    budget = {"read + write p99 ms": p99 * 1e3, "period ms": dt * 1e3,
              "overruns": clock.overruns}
    status = C.PASS if p99 < 0.5 * dt else C.WARN
    out.append(C.Check("period budget", status, f"read + write p99 {p99 * 1e3:.3f} ms of the "
                       f"{dt * 1e3:.3g} ms period" + ("" if status == C.PASS else
                                                     ": little left for the controller on "
                                                     "this host at this scheduling"), budget))
    if early is not None:
        out.append(C.Check("stale command", C.WARN, f"not judged: the drives stopped by "
                           f"themselves while probed ({early}): this host stalled the "
                           "probing for longer than the stale limit"))
    else:
        out.append(_stale(hw, params, clock))
    return out


def _stale(hw: Any, params: Params, clock: PeriodClock) -> C.Check:
    limit_s = drive_stale_steps(params) * params.dt
    t_last = time.monotonic()
    end = t_last + limit_s + STALE_MARGIN_S
    why = None
    while time.monotonic() < end:
        clock.wait()
        enc = hw.read()
        why = hw.stopping() or hw.fault()
        if why is not None or not all(map(math.isfinite, (*enc.q, *enc.phi))):
            break
    after = time.monotonic() - t_last
    figures = {"stale limit ms": limit_s * 1e3, "stopped after ms": after * 1e3 if why else None}
    if why is not None:
        return C.Check("stale command", C.PASS, f"no command for {after * 1e3:.0f} ms: the "
                       f"drives stopped by themselves ({why})", figures)
    return C.Check("stale command", C.WARN, f"no stop of the drives' own {after * 1e3:.0f} ms "
                   "after the last write: a stalled loop thread would leave the last torque "
                   "applied (a drive needs its own watchdog on the fieldbus: docs/drivers.md)",
                   figures)
