"""`pmech run --processes loop` (or `--driver NAME|pkg.module:Class`): drives in the loop's
own thread of this process (drivers/host.py, drivers/registry.py), on the wall clock at the
configured rate; the record (the joint states and the output point, as the cell's recorder
writes them) is written by a thread of its own. The same summary.json keys as every
`pmech run`, plus ``cell.loop`` (rate, periods, overruns, wake-up lateness and compute time,
read to write)."""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
from pathlib import Path

from ..core.params import Params

MCL_CURRENT, MCL_FUTURE = 1, 2


def lock_memory() -> str | None:
    """mlockall where permitted (no page fault in a period); why not, otherwise."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            return os.strerror(ctypes.get_errno())
    except (OSError, AttributeError) as e:
        return str(e)
    return None


def realtime(priority: int) -> str | None:
    """SCHED_FIFO for this process's threads from now on (the loop's), if asked and allowed;
    why not, otherwise."""
    if priority <= 0:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as e:
        return f"SCHED_FIFO {priority} refused ({e.strerror or e})"
    return None


def run_loop(args: argparse.Namespace, params: Params, out: Path, priority: int,
             driver: str = "sim") -> None:
    from ..drivers import registry
    from ..drivers.host import LoopHost, RecordWriter
    from ..rt.env import LOOP_YOUNG_THRESHOLD, tame_gc
    from ..rt.periodic import PeriodClock
    from .common import UsageError
    from ..bag.writer import JointStatesBag
    from .offline import Progress, write_run
    try:
        drives, params, note = registry.build(driver, params,
                                              getattr(args, "rate", None) is not None)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if note is not None:
        print(f"pmech run: {note}", file=sys.stderr, flush=True)
    rate = float(params.simulation.rate_hz)
    # the true point where the hardware knows it (a simulation), else the encoders' estimate
    point = getattr(drives, "point", None)
    bag = JointStatesBag(out / "bag", params)
    writer = RecordWriter(bag.sample)
    notes = [n for n in (realtime(priority), lock_memory()) if n]
    for note in notes:
        print(f"pmech run: {note}", file=sys.stderr, flush=True)
    tame_gc(LOOP_YOUNG_THRESHOLD)  # no full collection in a period, small young ones
    # the record's writer thread holds the GIL for up to the switch interval (5 ms by
    # default: 13 overruns in 3 s at 1 kHz); 0.1 ms hands it back to the loop in time
    sys.setswitchinterval(1e-4)
    host = LoopHost(params, drives, PeriodClock(round(1e9 / rate)), writer.put, point)
    try:
        summary, series = host.run(Progress("run", args.quiet))
    finally:
        drives.close()
        writer.close()
        bag.close()
    summary["cell"].update({"timing": "realtime (the loop's own clock)", "driver": driver,
                            "priority": priority, "notes": notes})
    write_run(args, summary, series, "run", out)
