"""The one ``pmech`` command. Subcommands import what they need lazily, so ``pmech ik`` does
not pay for rclpy or matplotlib. Any user error ends in one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from typing import Any

from ..core import params as P
from .common import UsageError, load_config


def _common_config(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--config", default="config/paper.yaml", help="ROS params YAML file")
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a parameter, e.g. --set dynamics.mass=5 (repeatable)")


def _emit(args: argparse.Namespace, data: dict[str, Any], text: str) -> None:
    print(json.dumps(data, indent=2) if getattr(args, "json", False) else text)


def cmd_ik(args: argparse.Namespace) -> None:
    from ..core import kinematics as kin
    p = load_config(args.config, args.set)
    geom = kin.Geometry.from_params(p)
    mode = args.mode or p.control.working_mode
    q = kin.ik(geom, args.point, mode)
    da, db = float(kin.det_a(geom, q, args.point)), float(kin.det_b(geom, q, args.point))
    data = {"point": list(args.point), "mode": mode, "q": q.tolist(), "det_a": da, "det_b": db,
            "phi": kin.phi(geom, args.point).tolist(),
            "type2_measure": float(kin.type2_measure(geom, q, args.point)),
            "assembly": int(kin.assembly_of(geom, q, args.point))}
    _emit(args, data, f"mode {mode}: q1 = {q[0]:.9f} rad, q2 = {q[1]:.9f} rad\n"
                      f"det A = {da:.6g}, det B = {db:.6g}, phi = {data['phi']}")


def cmd_fk(args: argparse.Namespace) -> None:
    from ..core import kinematics as kin
    p = load_config(args.config, args.set)
    geom = kin.Geometry.from_params(p)
    pt = kin.fk(geom, args.q, float(args.assembly))
    da = float(kin.det_a(geom, args.q, pt))
    data = {"q": list(args.q), "assembly": args.assembly, "point": pt.tolist(), "det_a": da,
            "det_b": float(kin.det_b(geom, args.q, pt))}
    _emit(args, data, f"assembly {args.assembly:+d}: x = {pt[0]:.9f} m, y = {pt[1]:.9f} m, "
                      f"det A = {da:.6g}")


def cmd_accuracy(args: argparse.Namespace) -> None:
    from ..core import accuracy as acc
    from ..core import kinematics as kin
    p = load_config(args.config, args.set)
    geom = kin.Geometry.from_params(p)
    mode = args.mode or p.control.working_mode
    r = acc.analyse(geom, mode, args.point, args.tolerance, samples=args.samples)
    lines = [f"point ({args.point[0]:g}, {args.point[1]:g}) m, mode {mode}, "
             f"tolerance {args.tolerance:g} on every parameter (m, rad)",
             f"{'parameter':<16}{'dx/dp':>11}{'dy/dp':>11}{'dx lin um':>11}{'dy lin um':>11}"
             f"{'dx exact':>11}{'dy exact':>11}{'|lin-ex| nm':>12}"]
    for row in r["parameters"]:
        lines.append(f"{row['parameter']:<16}{row['dx_dp'][0]:>11.4f}{row['dx_dp'][1]:>11.4f}"
                     f"{row['linear'][0] * 1e6:>11.3f}{row['linear'][1] * 1e6:>11.3f}"
                     f"{row['exact'][0] * 1e6:>11.3f}{row['exact'][1] * 1e6:>11.3f}"
                     f"{row['difference'] * 1e9:>12.3f}")
    mc = r["monte_carlo"]
    wx, wy = r["worst_case"]
    lines += [f"worst case   dx {wx * 1e6:.3f} um, dy {wy * 1e6:.3f}"
              f" um (radial {r['worst_case_radial'] * 1e6:.3f} um)",
              f"RSS          dx {r['rss'][0] * 1e6:.3f} um, dy {r['rss'][1] * 1e6:.3f} um",
              f"Monte Carlo  {mc['samples']} samples: std dx {mc['std'][0] * 1e6:.3f} um, dy "
              f"{mc['std'][1] * 1e6:.3f} um, radial p99 {mc['radial_p99'] * 1e6:.3f} um, "
              f"max {mc['radial_max'] * 1e6:.3f} um"]
    _emit(args, r, "\n".join(lines))


def cmd_simulate(args: argparse.Namespace) -> None:
    from . import offline
    offline.simulate(args)


def cmd_analyze(args: argparse.Namespace) -> None:
    from . import offline
    offline.analyze(args)


def _lazy(module: str, func: str) -> Callable[[argparse.Namespace], None]:
    def run(args: argparse.Namespace) -> None:
        import importlib
        getattr(importlib.import_module(f"pmech_ros.{module}"), func)(args)
    return run


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pmech", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)

    sp = sub.add_parser("ik", help="inverse position problem")
    _common_config(sp)
    sp.add_argument("--mode", choices=P.MODES)
    sp.add_argument("--point", nargs=2, type=float, required=True, metavar=("X", "Y"))
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_ik)

    sp = sub.add_parser("fk", help="forward position problem")
    _common_config(sp)
    sp.add_argument("--q", nargs=2, type=float, required=True, metavar=("Q1", "Q2"))
    sp.add_argument("--assembly", type=int, choices=(1, -1), default=1,
                    help="+1: A on the left of B->E (sign of det A)")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_fk)

    sp = sub.add_parser("accuracy", help="output-point error from link errors")
    _common_config(sp)
    sp.add_argument("--mode", choices=P.MODES)
    sp.add_argument("--point", nargs=2, type=float, required=True, metavar=("X", "Y"))
    sp.add_argument("--tolerance", type=float, default=1e-4)
    sp.add_argument("--samples", type=int, default=100_000)
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_accuracy)

    sp = sub.add_parser("simulate", help="offline closed loop (no ROS)")
    _common_config(sp)
    sp.add_argument("--out", required=True)
    sp.add_argument("--strategy", choices=P.STRATEGIES)
    sp.add_argument("--duration", type=float)
    sp.add_argument("--rate", type=float)
    sp.add_argument("--plot", action="store_true")
    sp.add_argument("--force", action="store_true", help="overwrite an existing output")
    sp.add_argument("--quiet", action="store_true")
    sp.set_defaults(func=cmd_simulate)

    sp = sub.add_parser("analyze", help="workspace maps of singularity and accuracy")
    _common_config(sp)
    sp.add_argument("--out", required=True)
    sp.add_argument("--grid", type=int, default=300)
    sp.add_argument("--tolerance", type=float, default=1e-4)
    sp.add_argument("--force", action="store_true")
    sp.set_defaults(func=cmd_analyze)

    sp = sub.add_parser("run", help="the ROS 2 cell: four nodes + recorder")
    _common_config(sp)
    sp.add_argument("--out", required=True)
    sp.add_argument("--mode", choices=("lockstep", "realtime"))
    sp.add_argument("--duration", type=float)
    sp.add_argument("--rate", type=float, help="loop rate, Hz")
    sp.add_argument("--strategy", choices=P.STRATEGIES)
    sp.add_argument("--namespace", default="")
    sp.add_argument("--single-process", action="store_true")
    sp.add_argument("--realtime-priority", type=int, metavar="N",
                    help="SCHED_FIFO priority of the loop nodes (trajectory N-5), 0 = normal "
                    "scheduling (the default; see README, Scheduling)")
    sp.add_argument("--plot", action="store_true")
    sp.add_argument("--force", action="store_true")
    sp.add_argument("--quiet", action="store_true")
    sp.set_defaults(func=_lazy("cli.run", "cmd_run"))

    sp = sub.add_parser("replay", help="publish a recorded bag")
    sp.add_argument("bag")
    sp.add_argument("--rate", type=float, default=1.0)
    sp.add_argument("--loop", action="store_true")
    sp.add_argument("--topics", nargs="+")
    sp.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO")
    sp.add_argument("--clock", nargs="?", type=float, const=100.0, default=None, metavar="HZ")
    sp.add_argument("--start-offset", type=float, default=0.0)
    sp.add_argument("--qos-from-bag", action="store_true")
    sp.add_argument("--wait-for-all-acked", type=float, default=5000.0, metavar="MS",
                    help="at the end, wait up to MS ms for every subscriber to acknowledge "
                         "what it was sent (as ros2 bag play; 0: for ever, < 0: not at all; "
                         "default 5000, longer than Fast DDS's 3 s repair period)")
    sp.set_defaults(func=_lazy("cli.bag_tools", "cmd_replay"))

    sp = sub.add_parser("plot", help="Fig. 3 / Fig. 4 from a bag")
    sp.add_argument("bag")
    sp.add_argument("-o", "--output", required=True)
    sp.add_argument("--force", action="store_true")
    sp.add_argument("--json", action="store_true", help="also print the panels' axis ranges")
    sp.set_defaults(func=_lazy("cli.bag_tools", "cmd_plot"))

    sp = sub.add_parser("bag", help="bag tools: info, recover, export")
    bsub = sp.add_subparsers(dest="bag_command", required=True)
    b = bsub.add_parser("info")
    b.add_argument("bag")
    b.set_defaults(func=_lazy("cli.bag_tools", "cmd_info"))
    b = bsub.add_parser("recover")
    b.add_argument("bag")
    b.add_argument("-o", "--output")
    b.add_argument("--force", action="store_true")
    b.set_defaults(func=_lazy("cli.bag_tools", "cmd_recover"))
    b = bsub.add_parser("export")
    b.add_argument("bag")
    b.add_argument("--csv", required=True, metavar="DIR")
    b.add_argument("--force", action="store_true")
    b.set_defaults(func=_lazy("cli.bag_tools", "cmd_export"))

    sp = sub.add_parser("bench", help="benchmarks that print figures")
    sp.add_argument("what", choices=("kinematics", "simulate", "cell", "bag", "soak", "all"))
    sp.add_argument("--out", help="write a markdown report")
    sp.add_argument("--duration", type=float, default=600.0, help="soak length, s")
    sp.add_argument("--points", type=int, default=1_000_000)
    sp.set_defaults(func=_lazy("bench.micro", "cmd_bench"))
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from ..core.kinematics import UnreachableError
    from ..core.trajectory import PathError
    try:
        args.func(args)
    except BrokenPipeError:  # `pmech ... | head`
        return 0
    except (P.ConfigError, UnreachableError, PathError, UsageError) as e:
        print(f"pmech: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
