"""`pmech calibrate`: the geometry from measured output points (core/calibration.py), and
`--plan N`: where to measure."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .common import UsageError, load_config


def cmd_calibrate(args: argparse.Namespace) -> None:
    from ..core import calibration as cal
    from ..core import kinematics as kin
    p = load_config(args.config, args.set)
    geom = kin.Geometry.from_params(p)
    if args.plan is not None:
        try:
            poses = cal.plan(geom, args.plan, args.mode or p.control.working_mode)
        except cal.CalibrationError as e:
            raise UsageError(str(e)) from None
        text = cal.points_csv(poses)
        if args.output:
            Path(args.output).write_text(text)
            print(f"calibrate: {args.plan} poses in {args.output}: move to each (x, y), "
                  "measure the point, add the encoder readings (q1, q2) and the measured x, y",
                  file=sys.stderr)
        else:
            sys.stdout.write(text)
        return
    if args.points is None:
        raise UsageError("calibrate: give POINTS.csv (or --plan N to choose the poses)")
    path = Path(args.points)
    try:
        text = path.read_text()
    except OSError as e:
        raise UsageError(f"{path}: {e.strerror}") from None
    try:
        result = cal.calibrate(geom, cal.parse_points(text, str(path)), args.holdout)
    except cal.CalibrationError as e:
        raise UsageError(str(e)) from None
    if args.output:
        Path(args.output).write_text(cal.overlay_yaml(result))
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
        return
    lines = [f"calibrate: {result.n_fit} points fitted, {result.n_held_back} held back; "
             f"condition number {result.condition_number:.3g}",
             f"{'parameter':<16}{'value':>14}{'change':>14}{'std':>12}"]
    for name, value in result.parameters.items():
        unit = "rad" if name.startswith("q_offset") else "m"
        lines.append(f"{name:<16}{value:>14.9f}{result.change[name]:>14.3e}"
                     f"{result.std[name]:>12.2e} {unit}")
    lines.append(f"held-back error   RMS {result.rms_before_m * 1e6:.1f} -> "
                 f"{result.rms_after_m * 1e6:.1f} um, max {result.max_before_m * 1e6:.1f} -> "
                 f"{result.max_after_m * 1e6:.1f} um (fit RMS {result.fit_rms_m * 1e6:.1f} um)")
    if result.phi_rms_before_rad is not None and result.phi_rms_after_rad is not None:
        lines.append(f"elbow encoders    phi RMS {result.phi_rms_before_rad:.2e} -> "
                     f"{result.phi_rms_after_rad:.2e} rad (not fitted: a check)")
    lines.append("unidentifiable    " + ("; ".join(result.unidentifiable) or
                                         "none (every parameter is determined by the data)"))
    if args.output:
        lines.append(f"overlay           {args.output} (use: --config <your config> "
                     f"--config {args.output}, or a second --params-file)")
    print("\n".join(lines))


def add_parser(sub: argparse._SubParsersAction, common_config: object, fraction: object,
               count: object, modes: tuple[str, ...]) -> None:
    sp = sub.add_parser("calibrate", help="the geometry from measured output points",
                        description="Kinematic calibration: the ten geometric parameters "
                        "(bases, links, zero offsets) from measured output points and the "
                        "encoder readings at them, by Levenberg-Marquardt; judged on held-back "
                        "points. --plan N suggests N measurement poses instead.")
    common_config(sp)  # type: ignore[operator]
    sp.add_argument("points", nargs="?", metavar="POINTS.csv",
                    help="CSV with a header: q1,q2,x,y (rad, m), optional phi1,phi2,mode")
    sp.add_argument("--holdout", type=fraction, default=0.25,
                    help="fraction of the points held back to judge the fit (default 0.25)")
    sp.add_argument("--plan", type=count, metavar="N",
                    help="suggest N measurement poses (CSV) instead of calibrating")
    sp.add_argument("--mode", choices=modes,
                    help="working mode of the planned poses (default: control.working_mode)")
    sp.add_argument("-o", "--output", help="write the calibrated geometry as a params overlay "
                    "(with --plan: the poses CSV)")
    sp.add_argument("--json", action="store_true", help="print the result as one JSON document")
    sp.set_defaults(func=cmd_calibrate)
