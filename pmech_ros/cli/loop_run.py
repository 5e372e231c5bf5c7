"""`pmech run --processes loop`: the simulated drives in the loop's own thread of this
process (drivers/host.py), on the wall clock at the configured rate; the record (the joint
states and the output point, as the cell's recorder writes them) is written by a thread of
its own. The same summary.json keys as every `pmech run`, plus ``cell.loop`` (rate, periods,
overruns, wake-up lateness and compute time, read to write)."""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import sys
from pathlib import Path

from ..core import simulation as sim
from ..core.params import Params
from .common import LostControl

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


def run_loop(args: argparse.Namespace, params: Params, out: Path, priority: int) -> None:
    from ..drivers.host import LoopHost, RecordWriter
    from ..drivers.simulated import SimulatedDrives
    from ..rt.env import tame_gc
    from ..rt.periodic import PeriodClock
    from .offline import Progress, joint_states_bag, report
    rate = float(params.simulation.rate_hz)
    drives = SimulatedDrives(params)
    bag = joint_states_bag(out / "bag", params)
    writer = RecordWriter(bag.sample)
    notes = [n for n in (realtime(priority), lock_memory()) if n]
    for note in notes:
        print(f"pmech run: {note}", file=sys.stderr, flush=True)
    tame_gc()  # no full collection in a period (10-25 ms stalls otherwise)
    # the record's writer thread holds the GIL for up to the switch interval (5 ms by
    # default: 13 overruns in 3 s at 1 kHz); 0.1 ms hands it back to the loop in time
    sys.setswitchinterval(1e-4)
    host = LoopHost(params, drives, PeriodClock(round(1e9 / rate)), writer.put, drives.point)
    try:
        summary, series = host.run(Progress("run", args.quiet))
    finally:
        writer.close()
        bag.close()
    summary["cell"].update({"timing": "realtime (the loop's own clock)",
                            "priority": priority, "notes": notes})
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    sim.write_csv(str(out / "timeseries.csv"), series)
    if args.plot:
        from . import plots
        plots.run_figures(series, summary, out)
    report(args, summary, "run", out)
    if summary["result"] != "ok":  # after the summary: it says what was measured
        raise LostControl(f"the run did not end as planned: {summary['result']}")
