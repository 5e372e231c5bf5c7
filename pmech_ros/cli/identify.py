"""`pmech identify`: payload, J and friction from a bag's joint states
(core/identification.py); `pmech excite`: a trajectory that makes them identifiable
(core/excitation.py)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .common import UsageError, load_config


def cmd_identify(args: argparse.Namespace) -> None:
    from ..bag.reader import BagError, joint_states_from_bag
    from ..core import identification as idf
    p = load_config(args.config, args.set)
    try:
        arrays = joint_states_from_bag(args.bag, args.namespace or "")
        result = idf.identify(p, idf.Samples(**arrays), args.validation, args.smooth)
    except (BagError, idf.IdentificationError) as e:
        raise UsageError(str(e)) from None
    if args.output:
        Path(args.output).write_text(idf.overlay_yaml(result))
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
        return
    d = result.as_dict()

    def pm(name: str, unit: str) -> str:
        v, s = d[name], d[f"{name}_std"]
        if isinstance(v, list):
            return ", ".join(f"{a:.5g} ± {b:.2g}" for a, b in zip(v, s, strict=True)) + f" {unit}"
        return f"{v:.5g} ± {s:.2g} {unit}"
    lines = [f"identify: {result.samples_fit} samples fitted, {result.samples_validation} "
             f"held back; condition number {result.condition_number:.3g}",
             f"  payload mass        {pm('mass_kg', 'kg')}",
             f"  J (per drive)       {pm('rotor_inertia_kg_m2', 'kg m^2')}",
             f"  viscous friction    {pm('viscous_friction_nms', 'N m s/rad')}",
             f"  Coulomb friction    {pm('coulomb_friction_nm', 'N m')}",
             f"  validation          main-drive torque RMS {result.validation_rms_before_nm:.4g}"
             f" (config's model) -> {result.validation_rms_nm:.4g} N m (identified)"]
    if result.condition_number > 100:
        lines.append("  warning: poorly conditioned (the run does not excite every parameter): "
                     "record `pmech excite`'s trajectory")
    if args.output:
        lines.append(f"  overlay             {args.output} (--config <yours> --config "
                     f"{args.output})")
    print("\n".join(lines))


def cmd_excite(args: argparse.Namespace) -> None:
    from ..core import excitation as ex
    from .offline import prepare_out
    p = load_config(args.config, args.set)
    out = prepare_out(args.out, args.force, ("excite.yaml",))
    limits = ex.Limits(torque_fraction=args.torque_fraction, speed_m_s=args.speed,
                       period_s=args.period)
    try:
        law, figures = ex.design(p, limits, seed=args.seed)
    except ValueError as e:
        raise UsageError(f"excite: {e}") from None
    (out / "excite.yaml").write_text(ex.overlay_yaml(law, args.duration, figures))
    figures["file"] = str(out / "excite.yaml")
    if args.json:
        print(json.dumps(figures, indent=2))
        return
    print(f"excite: {out / 'excite.yaml'}: condition number {figures['condition_number']:.3g}, "
          f"peak main torque {figures['peak_torque_nm']:.3g} N m, speed up to "
          f"{figures['speed_max_m_s']:.3g} m/s, singular measures >= "
          f"{min(figures['min_type1_measure'], figures['min_type2_measure']):.2f}\n"
          f"  run it:  pmech run --config <yours> --config {out / 'excite.yaml'} --out DIR\n"
          f"  then:    pmech identify DIR/bag --config <yours> -o identified.yaml",
          file=sys.stdout)


def add_parsers(sub: Any, common_config: Any, positive: Any, fraction: Any,
                count: Any) -> None:
    sp = sub.add_parser("identify", help="payload, J and friction from a bag",
                        description="Dynamic identification from the joint states (positions, "
                        "rates, efforts of all four drives) of any bag that follows msg_docs/: "
                        "linear least squares in task space with physical bounds, judged on a "
                        "held-back part.")
    common_config(sp)
    sp.add_argument("bag", help="bag directory (or .mcap file)")
    sp.add_argument("--namespace", default="", help="the cell's namespace in the bag")
    sp.add_argument("--validation", type=fraction, default=0.25,
                    help="fraction held back at the end to judge the fit (default 0.25)")
    sp.add_argument("--smooth", type=positive, default=0.04,
                    help="filter width of the regression, s (default 0.04)")
    sp.add_argument("-o", "--output", help="write the identified dynamics as a params overlay")
    sp.add_argument("--json", action="store_true", help="print the result as one JSON document")
    sp.set_defaults(func=cmd_identify)

    sp = sub.add_parser("excite", help="a trajectory that makes identification well posed",
                        description="Designs an excitation trajectory (three harmonics per "
                        "axis) within the torque, speed and workspace limits and away from "
                        "singular positions; writes it as a params overlay that `pmech run` "
                        "runs.")
    common_config(sp)
    sp.add_argument("--out", required=True, help="output folder (excite.yaml)")
    sp.add_argument("--force", action="store_true", help="overwrite excite.yaml")
    sp.add_argument("--duration", type=positive, default=10.0, help="run length, s (default 10)")
    sp.add_argument("--period", type=positive, default=2.0,
                    help="period of the base harmonic, s (default 2)")
    sp.add_argument("--speed", type=positive, default=1.5, help="speed limit, m/s (default 1.5)")
    sp.add_argument("--torque-fraction", type=fraction, default=0.6,
                    help="of supervisor.torque_limit_nm (default 0.6)")
    sp.add_argument("--seed", type=count, default=1, help="design seed (default 1)")
    sp.add_argument("--json", action="store_true", help="print the design as one JSON document")
    sp.set_defaults(func=cmd_excite)
