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
    clash = [n for n in names if (out / n).exists()]
    if clash and not force:
        raise UsageError(f"{out / clash[0]} exists: use --force to overwrite")
    out.mkdir(parents=True, exist_ok=True)
    return out


class Progress:
    """A one-line progress bar on stderr (silent when not a terminal or --quiet)."""

    def __init__(self, label: str, quiet: bool = False):
        self.label = label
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
    p = load_config(args.config, args.set)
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
    summary, series = sim.simulate(p, Progress("simulate", args.quiet))
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    sim.write_csv(str(out / "timeseries.csv"), series)
    if args.plot:
        from . import plots
        plots.run_figures(series, summary, out)
    print_summary(summary)


def print_summary(s: dict[str, Any]) -> None:
    keys = ("working_mode", "strategy", "rate_hz", "duration_s", "torque_limit_nm",
            "max_tracking_error_m", "rms_tracking_error_m", "peak_main_torque_nm",
            "peak_aux_torque_nm", "peak_requested_main_torque_nm", "handovers",
            "singular_crossings")
    print(json.dumps({k: s[k] for k in keys if k in s}, indent=2))


def analyze(args: argparse.Namespace) -> None:
    from . import plots
    p = load_config(args.config, args.set)
    out = prepare_out(args.out, args.force, ("maps.png",))
    files = plots.workspace_maps(p, out, grid=args.grid, tolerance=args.tolerance)
    print(json.dumps({"figures": [str(f) for f in files]}, indent=2))
