"""`pmech bench loop`: drives in the loop's own thread (drivers/host.py) on the wall clock at
1 kHz, the paper's law repeated for the duration, against the floor measured in the same run:
the same clock with an empty period (nothing read, computed or written). Per way: periods,
overruns and the periods they skipped, wake-up lateness p99 / max, compute (read to write)
p99 / max, tracking. Ways: the record's writer thread on and off, normal scheduling and
SCHED_FIFO 50 where permitted."""

from __future__ import annotations

import gc
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from ..core import params as P
from ..drivers.host import LoopHost, RecordWriter
from ..drivers.simulated import SimulatedDrives
from ..rt.env import LOOP_YOUNG_THRESHOLD, tame_gc
from ..rt.periodic import PeriodClock

RATE_HZ = 1000.0


def _fifo(priority: int) -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO if priority else os.SCHED_OTHER,
                              os.sched_param(priority))
        return True
    except (PermissionError, OSError):
        return False


def floor(duration_s: float) -> dict[str, Any]:
    clock = PeriodClock(round(1e9 / RATE_HZ))
    for _ in range(int(duration_s * RATE_HZ) + 1):
        clock.wait()
    return {"periods": clock.k + 1, "overruns": clock.overruns, "skipped_periods": clock.skipped,
            "jitter_p99_ms": clock.jitter.quantile_ms(0.99), "jitter_max_ms": clock.jitter.max_ms(),
            "compute_p99_ms": 0.0, "compute_max_ms": 0.0, "tracking_um": None}


def one_run(duration_s: float, record: bool) -> dict[str, Any]:
    params = P.override(P.load_file("config/paper.yaml"), **{
        "simulation.duration_s": duration_s, "simulation.rate_hz": RATE_HZ,
        "trajectory.kind": "sine"})
    drives = SimulatedDrives(params)
    with tempfile.TemporaryDirectory() as d:
        writer = bag = None
        if record:
            from ..bag.writer import JointStatesBag
            bag = JointStatesBag(Path(d) / "bag", params)
            writer = RecordWriter(bag.sample)
        tame_gc(LOOP_YOUNG_THRESHOLD)
        host = LoopHost(params, drives, PeriodClock(round(1e9 / RATE_HZ)),
                        writer.put if writer else None, drives.point)
        summary, _ = host.run()
        if writer is not None and bag is not None:
            writer.close()
            bag.close()
    gc.unfreeze()
    return {**summary["cell"]["loop"], "tracking_um": summary["max_tracking_error_m"] * 1e6,
            "result": summary["result"]}


def bench_loop(duration_s: float = 60.0) -> list[str]:
    sys.setswitchinterval(1e-4)  # as `pmech run --processes loop` (cli/loop_run.py)
    lines = ["## loop: drives in the loop's own thread, 1 kHz, wall clock", "",
             f"{duration_s:g} s per way; the floor is the same clock with an empty period", "",
             "| way | periods | overruns (skipped) | wake-up p99 / max ms | compute p99 / max ms "
             "| tracking µm |", "|---|---|---|---|---|---|"]
    ways: list[tuple[str, int, bool | None]] = [
        ("floor, normal scheduling", 0, None), ("no record, normal scheduling", 0, False),
        ("with the record, normal scheduling", 0, True)]
    if _fifo(50):
        _fifo(0)
        ways += [("floor, SCHED_FIFO 50", 50, None), ("with the record, SCHED_FIFO 50", 50,
                                                       True)]
    else:
        lines.insert(3, "SCHED_FIFO is not permitted here: those ways are left out.")
    for name, priority, record in ways:
        _fifo(priority)
        try:
            r = floor(duration_s) if record is None else one_run(duration_s, record)
        finally:
            _fifo(0)
        track = "-" if r["tracking_um"] is None else f"{r['tracking_um']:.3g}"
        lines.append(f"| {name} | {r['periods']} | {r['overruns']} ({r['skipped_periods']}) | "
                     f"{r['jitter_p99_ms']:.3f} / {r['jitter_max_ms']:.3f} | "
                     f"{r['compute_p99_ms']:.3f} / {r['compute_max_ms']:.3f} | {track} |")
        print(f"bench loop: {name}: {r}", file=sys.stderr, flush=True)
    return lines
