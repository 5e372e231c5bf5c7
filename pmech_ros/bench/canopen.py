"""`pmech bench canopen`: the CANopen drives (drivers/canopen_drives.py) on python-can's
virtual bus against the simulated CiA 402 drives, on the wall clock at the rate the bus
carries (core/canbus.py: 500 Hz at 1 Mbit/s), the paper's law repeated for the duration.
Beside it, in the same run: the same law through ``SimulatedDrives`` in the loop's thread at
that rate (the floor: no bus), and the offline lockstep figure at that rate. Then the
drives' quick stop on a cut master heartbeat: time from the cut to the drives' stop, and
to rest."""

from __future__ import annotations

import sys
import time
from typing import Any

from ..core import params as P
from ..core import simulation as sim
from ..drivers.canopen_drives import CanopenDrives, choose_rate
from ..drivers.host import LoopHost
from ..drivers.simulated import SimulatedDrives
from ..rt.env import LOOP_YOUNG_THRESHOLD, tame_gc
from ..rt.periodic import PeriodClock


def _params(duration_s: float) -> P.Params:
    base = P.override(P.load_file("config/paper.yaml"), **{
        "simulation.duration_s": duration_s, "trajectory.kind": "sine",
        "can.channel": f"pmech-bench-{time.monotonic_ns()}"})
    rate, _ = choose_rate(base, asked=False)
    return P.override(base, **{"simulation.rate_hz": rate})


def _run(params: P.Params, canopen: bool) -> dict[str, Any]:
    hw = CanopenDrives(params) if canopen else SimulatedDrives(params)
    try:
        tame_gc(LOOP_YOUNG_THRESHOLD)
        host = LoopHost(params, hw, PeriodClock(round(1e9 / params.simulation.rate_hz)),
                        None, hw.point)
        summary, _ = host.run()
    finally:
        hw.close()
    missed = getattr(hw, "missed_total", 0)
    return {**summary["cell"]["loop"], "tracking_um": summary["max_tracking_error_m"] * 1e6,
            "missed": missed, "result": summary["result"]}


def _heartbeat_cut(params: P.Params) -> dict[str, Any]:
    hw = CanopenDrives(P.override(params, **{"simulation.duration_s": 1.0}))
    try:
        for _ in range(50):
            hw.write((0.0,) * 4)
            hw.read()
        t_cut = time.monotonic()
        hw.cut_heartbeat()
        stop_s = rest_s = None
        t_end = t_cut + 10.0
        while time.monotonic() < t_end:
            hw.write((0.0,) * 4)
            enc = hw.read()
            now = time.monotonic()
            if stop_s is None and hw.stopping() is not None:
                stop_s = now - t_cut
            if stop_s is not None and max(map(abs, (*enc.q_dot, *enc.phi_dot))) < 1e-3:
                rest_s = now - t_cut
                break
            time.sleep(max(0.0, params.dt - (time.monotonic() - now)))
        return {"consumer_s": hw.hb_limit_s, "stop_s": stop_s, "rest_s": rest_s,
                "why": hw.stopping()}
    finally:
        hw.close()


def bench_canopen(duration_s: float = 30.0) -> list[str]:
    sys.setswitchinterval(1e-4)  # as `pmech run` in the loop's thread (cli/loop_run.py)
    params = _params(duration_s)
    rate = params.simulation.rate_hz
    offline, _ = sim.simulate(P.override(params, **{"simulation.duration_s": duration_s}))
    lock_um = offline["max_tracking_error_m"] * 1e6
    why = choose_rate(P.override(params, **{"simulation.rate_hz": 1000.0}), False)[1]
    lines = [f"## canopen: CiA 402 drives on the virtual CAN bus, {rate:g} Hz, wall clock", "",
             f"{duration_s:g} s per way, normal scheduling; the rate is the one 1 Mbit/s "
             f"carries ({why}); "
             f"the offline lockstep run at {rate:g} Hz tracks {lock_um:.3g} µm", "",
             "| way | periods | overruns (skipped) | missed cycles | compute p99 / max ms "
             "| tracking µm | × lockstep | result |", "|---|---|---|---|---|---|---|---|"]
    for name, canopen in (("floor: SimulatedDrives, no bus", False), ("CANopen", True)):
        r = _run(params, canopen)
        lines.append(f"| {name} | {r['periods']} | {r['overruns']} ({r['skipped_periods']}) | "
                     f"{r['missed']} | {r['compute_p99_ms']:.3f} / {r['compute_max_ms']:.3f} | "
                     f"{r['tracking_um']:.3g} | {r['tracking_um'] / lock_um:.2f} | "
                     f"{r['result']} |")
        print(f"bench canopen: {name}: {r}", file=sys.stderr, flush=True)
    hb = _heartbeat_cut(params)
    fmt = (lambda v: "never" if v is None else f"{v * 1e3:.0f} ms")  # noqa: E731
    lines += ["", f"Master heartbeat cut (consumer time {hb['consumer_s'] * 1e3:.0f} ms): the "
              f"drives' own quick stop after {fmt(hb['stop_s'])}, at rest after "
              f"{fmt(hb['rest_s'])} ({hb['why']})."]
    return lines
