"""`pmech simulate` and `pmech analyze`: the pure core, no ROS."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..core import simulation as sim
from ..core.params import Params
from .common import UsageError, load_config


def prepare_out(path: str, force: bool, names: tuple[str, ...]) -> Path:
    """Create the output directory; refuse to overwrite results without --force."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {path}: is a file, not a folder")
    clash = [n for n in names if (out / n).exists()]
    if clash and not force:
        raise UsageError(f"{out / clash[0]} exists: use --force to overwrite")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:  # a file on the way (a/b where a is a file), no permission
        raise UsageError(f"--out {path}: cannot create it ({e.strerror})") from None
    return out


class Progress:
    """A one-line progress bar on stderr (silent when not a terminal or --quiet)."""

    def __init__(self, label: str, quiet: bool = False, total: int = 0):
        self.label = label
        self.total = total
        self.on = not quiet and sys.stderr.isatty()
        self.last = -1

    def __call__(self, k: int, n: int) -> None:
        pct = 100 * k // max(n, 1)
        if self.on and pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\r{self.label} [{bar:<25}] {pct:3d}%")
            if k >= n:
                sys.stderr.write("\n")
            sys.stderr.flush()


def sim_params(args: argparse.Namespace) -> Params:
    from .common import with_plant_file
    p = with_plant_file(load_config(args.config, args.set), getattr(args, "plant", None))
    changes: dict[str, Any] = {}
    if getattr(args, "strategy", None):
        changes["supervisor.strategy"] = args.strategy
    if getattr(args, "duration", None):
        changes["simulation.duration_s"] = args.duration
    if getattr(args, "rate", None):
        changes["simulation.rate_hz"] = args.rate
    from ..core import params as P
    return P.override(p, **changes) if changes else p


def simulate(args: argparse.Namespace) -> None:
    p = sim_params(args)
    out = prepare_out(args.out, args.force, ("summary.json", "timeseries.csv"))
    writer = None
    if getattr(args, "bag", False):
        from ..bag.writer import JointStatesBag
        writer = JointStatesBag(out / "bag", p)
    faults = getattr(args, "fault", None) or []
    try:
        if faults:  # the realtime cell's rules on a virtual clock (core/faults.py)
            from ..core import faults as F
            summary, series = F.simulate(p, faults, Progress("simulate", args.quiet),
                                         on_sample=writer.sample if writer else None)
        else:
            summary, series = sim.simulate(p, Progress("simulate", args.quiet),
                                           writer.sample if writer else None)
    finally:
        if writer is not None:
            writer.close()
    # with a fault, as `pmech run`: a stop is no normal result (exit 3)
    write_run(args, summary, series, "simulate", out, fail=bool(faults))


SUMMARY_KEYS = ("working_mode", "strategy", "rate_hz", "duration_s", "steps",
                "torque_limit_nm", "max_tracking_error_m", "rms_tracking_error_m",
                "peak_main_torque_nm", "peak_aux_torque_nm", "peak_requested_main_torque_nm",
                "handovers", "singular_crossings")


def summary_text(s: dict[str, Any], what: str, out: Path) -> str:
    """The human summary of a run (simulate or cell): a few lines, SI units."""
    def peak(v: list[float]) -> str:
        return " / ".join(f"{x:.3g}" for x in v)
    hand = ", ".join(f"{h['t_on']:.3f}-{h['t_off']:.3f} s" for h in s["handovers"]) or "none"
    cross = ", ".join(f"{c['kind']} at {c['t']:.3f} s" for c in s["singular_crossings"])
    lines = [f"{what}: {s['working_mode']}, {s['strategy']}, {s['rate_hz']:g} Hz, "
             f"{s['duration_s']:.3f} s ({s['steps']} steps) -> {out}",
             f"  tracking error   max {s['max_tracking_error_m'] * 1e6:.3g} um, "
             f"rms {s['rms_tracking_error_m'] * 1e6:.3g} um",
             f"  main torque      peak {peak(s['peak_main_torque_nm'])} N m (limit "
             f"{s['torque_limit_nm']:g}), requested up to "
             f"{max(s['peak_requested_main_torque_nm']):.3g}",
             f"  aux torque       peak {peak(s['peak_aux_torque_nm'])} N m",
             f"  handovers        {hand}",
             f"  singular         {cross or 'no crossing'}"]
    cell = s.get("cell")
    loop = (cell or {}).get("loop")
    if loop:  # drives in the loop's own thread (pmech run --processes loop)
        lines.append(f"  loop             {loop['rate_hz']:g} Hz, {loop['periods']} periods, "
                     f"{loop['overruns']} overruns ({loop['skipped_periods']} skipped), "
                     f"wake-up p99 {loop['jitter_p99_ms']:.3f} ms, compute p99 "
                     f"{loop['compute_p99_ms']:.3f} ms")
    if cell and "processes" in cell:
        lines.append(f"  cell             {cell['processes']} process(es), {cell['timing']}, "
                     f"{cell['steps_recorded']} of {cell['steps_expected']} steps recorded, "
                     f"{cell['wall_s']:.2f} s wall")
        plant = cell.get("plant")
        if plant:
            lat = plant["latency_ms"]
            lines.append(f"  loop             latency p50 {lat['p50']:.2f} / p99 {lat['p99']:.2f}"
                         f" / max {lat['max']:.2f} ms, late {plant['late_fraction']:.1%}, "
                         f"missed {plant['missed_fraction']:.1%}")
        faults = cell.get("supervisor_faults") or []
        lines.append(f"  faults           {len(faults)}" + (
            f", first {faults[0]['t_s']:.2f} s in: {faults[0]['reason']}" if faults else ""))
    stop = s.get("stop")
    if stop:
        rest = (f"at rest in {stop['time_s']:.3f} s, {stop['distance_m'] * 1e3:.1f} mm, peak "
                f"{stop['peak_torque_nm']:.2f} N m" if stop["at_rest"] else "not at rest")
        lines.append(f"  stop             {stop['node']}: {stop['reason']}: {rest}")
    if s.get("result", "ok") != "ok":
        lines.append(f"  RESULT           {s['result']}")
    lines.append(f"  files            {out / 'summary.json'}, {out / 'timeseries.csv'}")
    return "\n".join(lines)


def write_run(args: argparse.Namespace, summary: dict[str, Any], series: Any, what: str,
              out: Path, fail: bool = True) -> None:
    """A run's files (summary.json, timeseries.csv, with --plot the figures) and its report;
    then, with ``fail``, exit 3 unless it ended ok (after the summary: it says what was
    measured)."""
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    sim.write_csv(str(out / "timeseries.csv"), series)
    if args.plot:
        from . import plots
        plots.run_figures(series, summary, out)
    report(args, summary, what, out)
    if fail and summary["result"] != "ok":
        from .common import LostControl
        raise LostControl(f"the run did not end as planned: {summary['result']}")


def report(args: argparse.Namespace, summary: dict[str, Any], what: str, out: Path) -> None:
    """--json: the summary as one document; else the human summary."""
    if getattr(args, "json", False):
        print(json.dumps(summary, indent=2))
    else:
        print(summary_text(summary, what, out))


def analyze(args: argparse.Namespace) -> None:
    from . import plots
    p = load_config(args.config, args.set)
    out = prepare_out(args.out, args.force, ("maps.png",))
    files = plots.workspace_maps(p, out, grid=args.grid, tolerance=args.tolerance,
                                 progress=Progress("analyze", args.quiet))
    if args.json:
        print(json.dumps({"figures": [str(f) for f in files]}, indent=2))
    else:
        print("analyze: wrote " + ", ".join(str(f) for f in files))
