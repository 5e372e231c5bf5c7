"""The one ``pmech`` command. Subcommands import what they need lazily, so ``pmech ik`` does
not pay for rclpy or matplotlib. Any user error ends in one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable
from typing import Any, NoReturn

from ..core import params as P
from .common import Interrupted, LostControl, UsageError, load_config


class Parser(argparse.ArgumentParser):
    """argparse with its errors as one line: `pmech: error: ...` and exit code 2."""

    def error(self, message: str) -> NoReturn:
        sub = self.prog.split(" ", 1)[1] + ": " if " " in self.prog else ""
        self.exit(2, f"pmech: error: {sub}{message} (see {self.prog} --help)\n")


def _number(kind: type, low: float | None = None, low_open: bool = False,
            high: float | None = None) -> Callable[[str], Any]:
    """An argparse type: a finite number (int or float) within bounds, or a clear error."""
    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number")
        if low is not None and (v <= low if low_open else v < low):
            raise argparse.ArgumentTypeError(f"{text}: must be {'>' if low_open else '>='} "
                                             f"{low:g}")
        if high is not None and v > high:
            raise argparse.ArgumentTypeError(f"{text}: must be <= {high:g}")
        return v
    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


FINITE = _number(float)
POSITIVE = _number(float, 0.0, low_open=True)
NONNEGATIVE = _number(float, 0.0)
COUNT = _number(int, 1)
PRIORITY = _number(int, 0, high=98)


def _common_config(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--config", action="append", default=None,
                    help="ROS params YAML file: a path, or a name in the installed "
                    "share/pmech_ros/config (default paper.yaml); repeatable, each file "
                    "overlays the ones before it (e.g. --config paper.yaml --config "
                    "calibrated.yaml)")
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a parameter, e.g. --set dynamics.mass=5 (repeatable)")


def _json(sp: argparse.ArgumentParser, what: str = "the result") -> None:
    sp.add_argument("--json", action="store_true", help=f"print {what} as one JSON document")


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
    # the assembly mode is what fk needs to find this point again from q
    _emit(args, data, f"mode {mode}: q1 = {q[0]:.9f} rad, q2 = {q[1]:.9f} rad, assembly "
                      f"{data['assembly']:+d} (pmech fk --q {q[0]:.9f} {q[1]:.9f} --assembly "
                      f"{data['assembly']:+d})\n"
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
    if mc["unassembled_fraction"] > 0:
        lines.append(f"             {mc['unassembled_fraction']:.1%} of the sampled mechanisms "
                     "do not assemble here (next to a type-II position: det A = "
                     f"{r['det_a']:.3g}); the figures are of the rest")
    _emit(args, r, "\n".join(lines))


def _fault(text: str) -> Any:
    """``--fault KIND@T[+SPAN]`` (argparse type; the core says what is wrong)."""
    from ..core.faults import Fault
    try:
        return Fault.parse(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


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


DESCRIPTION = """Simulation and control of the five-bar laser-beam steering mechanism.

Position problems (ik, fk), accuracy, the offline closed loop (simulate, analyze), the ROS 2
cell (run), bags (replay, plot, bag), laser jobs from G-code or DXF (job), the real
mechanism's geometry and dynamics (calibrate, excite, identify), the parameter reference
(params), many runs from one spec (sweep), benchmarks (bench).
`pmech <command> --help` for each.
Errors are one line on stderr and exit code 2; Ctrl-C says what was kept (exit code 130); a
cell run that lost control (stopped) or went to FAULT prints its summary, then one line why,
and exits with code 3."""


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="pmech", description=DESCRIPTION,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND",
                            parser_class=Parser, help="what to do")
    mode_help = "working mode, left arm first (default: control.working_mode)"

    sp = sub.add_parser("ik", help="inverse position problem: q for a point",
                        description="Drive angles q for an output point in a working mode.")
    _common_config(sp)
    sp.add_argument("--mode", choices=P.MODES, help=mode_help)
    sp.add_argument("--point", nargs=2, type=FINITE, required=True, metavar=("X", "Y"),
                    help="output point A, m")
    _json(sp)
    sp.set_defaults(func=cmd_ik)

    sp = sub.add_parser("fk", help="forward position problem: the point for q",
                        description="Output point A for drive angles q in an assembly mode.")
    _common_config(sp)
    sp.add_argument("--q", nargs=2, type=FINITE, required=True, metavar=("Q1", "Q2"),
                    help="drive angles, rad, counter-clockwise from +x")
    sp.add_argument("--assembly", type=int, choices=(1, -1), default=1,
                    help="+1: A on the left of B->E (sign of det A)")
    _json(sp)
    sp.set_defaults(func=cmd_fk)

    sp = sub.add_parser("accuracy", help="output-point error from link errors",
                        description="How manufacturing errors of the links move A: linear, "
                        "exact, worst case, RSS and Monte Carlo.")
    _common_config(sp)
    sp.add_argument("--mode", choices=P.MODES, help=mode_help)
    sp.add_argument("--point", nargs=2, type=FINITE, required=True, metavar=("X", "Y"),
                    help="output point A, m")
    sp.add_argument("--tolerance", type=POSITIVE, default=1e-4,
                    help="tolerance of every parameter, m or rad (default 1e-4)")
    sp.add_argument("--samples", type=COUNT, default=100_000,
                    help="Monte Carlo samples (default 100000)")
    _json(sp)
    sp.set_defaults(func=cmd_accuracy)

    from .calibrate import add_parser as add_calibrate
    add_calibrate(sub, _common_config, _number(float, 0.0, high=0.9), COUNT, P.MODES)
    from .job import add_parser as add_job
    add_job(sub, _common_config)
    from .identify import add_parsers as add_identify
    add_identify(sub, _common_config, POSITIVE, _number(float, 0.0, low_open=True, high=0.9),
                 COUNT)

    sp = sub.add_parser("simulate", help="offline closed loop (no ROS)",
                        description="The paper's closed loop offline: summary.json, "
                        "timeseries.csv and, with --plot, the figures.")
    _common_config(sp)
    sp.add_argument("--out", required=True, help="output folder")
    sp.add_argument("--plant", metavar="FILE",
                    help="the simulated mechanism as its own description (absolute geometry, "
                    "dynamics and sensor effects: config/plants/realistic.yaml); without it "
                    "the mechanism is the configs' own model")
    sp.add_argument("--strategy", choices=P.STRATEGIES,
                    help="drive allocation (default: supervisor.strategy)")
    sp.add_argument("--duration", type=POSITIVE, help="run length, s")
    sp.add_argument("--rate", type=POSITIVE, help="loop rate, Hz")
    sp.add_argument("--plot", action="store_true", help="also draw the figures")
    sp.add_argument("--fault", action="append", type=_fault,
                    metavar="KIND@T[+SPAN]",
                    help="inject a fault at T s: trajectory, controller or supervisor lost; "
                    "late@T+SPAN (commands a period late), stall@T+SPAN (the loop computes "
                    "nothing); the realtime cell's stop follows (docs/cell.md); repeatable")
    sp.add_argument("--bag", action="store_true", help="also write joint_states and "
                    "output_point as a bag (out/bag), as the cell's recorder does")
    sp.add_argument("--force", action="store_true", help="overwrite an existing output")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    _json(sp, "the summary")
    sp.set_defaults(func=cmd_simulate)

    sp = sub.add_parser("analyze", help="workspace maps of singularity and accuracy",
                        description="Maps over the workspace: det A, det B, det A*, accuracy.")
    _common_config(sp)
    sp.add_argument("--out", required=True, help="output folder")
    sp.add_argument("--grid", type=_number(int, 2), default=300,
                    help="grid points per axis, at least 2 (default 300)")
    sp.add_argument("--tolerance", type=POSITIVE, default=1e-4,
                    help="link tolerance for the accuracy map, m or rad (default 1e-4)")
    sp.add_argument("--force", action="store_true", help="overwrite an existing output")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    _json(sp, "the figures written")
    sp.set_defaults(func=cmd_analyze)

    sp = sub.add_parser("run", help="the ROS 2 cell: four nodes + recorder",
                        description="The cell over Fast DDS (loopback unless "
                        "ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise): bag, summary.json.")
    _common_config(sp)
    sp.add_argument("--out", required=True, help="output folder (bag, summary, logs)")
    sp.add_argument("--plant", metavar="FILE",
                    help="--driver sim: the simulated mechanism as its own description "
                    "(absolute geometry, dynamics and sensor effects: "
                    "config/plants/realistic.yaml); without it the configs' own model")
    sp.add_argument("--mode", choices=("lockstep", "realtime"),
                    help="lockstep (deterministic, default) or realtime (wall clock)")
    sp.add_argument("--duration", type=POSITIVE, help="run length, s")
    sp.add_argument("--rate", type=POSITIVE, help="loop rate, Hz")
    sp.add_argument("--strategy", choices=P.STRATEGIES,
                    help="drive allocation (default: supervisor.strategy)")
    sp.add_argument("--namespace", default="", help="namespace of the cell (default: root)")
    sp.add_argument("--processes", choices=("composed", "separate", "single", "loop"),
                    default="composed",
                    help="composed (default): trajectory, controller, supervisor and plant in "
                    "one process (one executor), the recorder in its own; separate: every "
                    "node its own process; single: all nodes in this one; loop: the "
                    "simulated drives in the loop's own thread, read -> control -> write "
                    "each period on the wall clock (as ros2_control hosts hardware)")
    sp.add_argument("--single-process", action="store_true",
                    help="the same as --processes single")
    sp.add_argument("--driver", default="sim", metavar="SPEC",
                    help="sim (default): the simulated drives; topic: no plant, wait for a "
                    "drive driver node over DDS (realtime; docs/drivers.md; 'external' is "
                    "the same); canopen: CiA 402 drives over CANopen (can.*); a name "
                    "registered under pmech_ros.drives or pkg.module:Class: that "
                    "DriveHardware in the loop's own thread (implies --processes loop)")
    sp.add_argument("--driver-node", default="drive_driver", metavar="NAME",
                    help="--driver topic: the driver's node name (a lifecycle node, "
                    "started unconfigured; default drive_driver)")
    sp.add_argument("--driver-timeout", type=POSITIVE, default=30.0, metavar="S",
                    help="--driver topic: how long to wait for it (default 30 s)")
    sp.add_argument("--realtime-priority", type=PRIORITY, metavar="N",
                    help="SCHED_FIFO priority of the loop nodes, 0 to 98 (trajectory N-5); 0 "
                    "= normal scheduling (the default; see docs/cell.md, Scheduling)")
    sp.add_argument("--loop-cpus", metavar="LIST",
                    help="CPUs for the loop's process(es), as taskset writes them (1, 0,2, "
                    "2-3); the recorder and the launcher run on the others. 'none': no "
                    "pinning; default 'auto': the last CPU for --driver topic with "
                    "--realtime-priority, none otherwise")
    sp.add_argument("--plot", action="store_true", help="also draw the figures")
    sp.add_argument("--force", action="store_true", help="overwrite an existing output")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    _json(sp, "the summary (with the cell's figures)")
    sp.set_defaults(func=_lazy("cli.run", "cmd_run"))

    sp = sub.add_parser("replay", help="publish a recorded bag",
                        description="Publish a bag's messages with their recorded timing, as "
                        "`ros2 bag play`. Services on the player node: ~/pause, ~/resume, "
                        "~/toggle_paused (std_srvs); parameter ~rate changes the rate.")
    sp.add_argument("bag", help="bag directory or .mcap file")
    sp.add_argument("--rate", type=POSITIVE, default=1.0, help="playback rate (default 1)")
    sp.add_argument("--loop", action="store_true", help="play again and again (Ctrl-C stops)")
    sp.add_argument("--topics", nargs="+", help="only these topics")
    sp.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO",
                    help="publish a topic under another name")
    sp.add_argument("--clock", nargs="?", type=POSITIVE, const=100.0, default=None,
                    metavar="HZ", help="publish /clock with the bag's time at HZ (default "
                    "100); a recorded /clock is then not played")
    sp.add_argument("--start-offset", type=NONNEGATIVE, default=0.0,
                    help="start this many s into the bag")
    sp.add_argument("--duration", type=POSITIVE, help="play only this many s of the bag")
    sp.add_argument("--start-paused", action="store_true", help="wait for ~/resume")
    sp.add_argument("--qos-from-bag", action="store_true",
                    help="offer exactly the recorded QoS (default: reliable, transient local)")
    sp.add_argument("--wait-for-all-acked", type=FINITE, default=5000.0, metavar="MS",
                    help="at the end, wait up to MS ms for every subscriber to acknowledge "
                         "what it was sent (as ros2 bag play; 0: for ever, < 0: not at all; "
                         "default 5000, longer than Fast DDS's 3 s repair period)")
    sp.add_argument("--quiet", action="store_true", help="no progress bar")
    _json(sp, "what was played (messages, topics, time, lateness)")
    sp.set_defaults(func=_lazy("cli.bag_tools", "cmd_replay"))

    sp = sub.add_parser("plot", help="Fig. 3 / Fig. 4 from a bag",
                        description="The run's figure from a pmech bag.")
    sp.add_argument("bag", help="bag directory or .mcap file")
    sp.add_argument("-o", "--output", required=True,
                    help="image file to write: .png (added when it has no suffix), .pdf, "
                    ".svg, .jpg or another format matplotlib writes; its folder must exist")
    sp.add_argument("--force", action="store_true", help="overwrite an existing output")
    _json(sp, "the file written, its steps and the panels' axis ranges")
    sp.set_defaults(func=_lazy("cli.bag_tools", "cmd_plot"))

    sp = sub.add_parser("bag", help="bag tools: info, recover, export",
                        description="Inspect, repair and export bags.")
    bsub = sp.add_subparsers(dest="bag_command", required=True, metavar="TOOL",
                             parser_class=Parser, help="which tool")
    b = bsub.add_parser("info", help="topics, counts, rates, checks",
                        description="Topics, types, counts and rates of a bag, and checks.")
    b.add_argument("bag", help="bag directory or .mcap file")
    _json(b, "the topics, times (ISO 8601, UTC) and checks")
    b.set_defaults(func=_lazy("cli.bag_tools", "cmd_info"))
    b = bsub.add_parser("recover", help="rebuild a damaged bag",
                        description="Rebuild a bag cut by a crash or with damaged bytes: "
                        "every intact chunk is kept.")
    b.add_argument("bag", help="bag directory or .mcap file")
    b.add_argument("-o", "--output", help="new bag directory (default: <bag>_recovered)")
    b.add_argument("--force", action="store_true", help="overwrite an existing output")
    _json(b, "what was recovered")
    b.set_defaults(func=_lazy("cli.bag_tools", "cmd_recover"))
    b = bsub.add_parser("export", help="one CSV per topic",
                        description="Every message as CSV rows, one file per topic.")
    b.add_argument("bag", help="bag directory or .mcap file")
    b.add_argument("--csv", required=True, metavar="DIR", help="folder to write")
    b.add_argument("--force", action="store_true", help="overwrite an existing output")
    _json(b, "the files written, with their rows and columns")
    b.set_defaults(func=_lazy("cli.bag_tools", "cmd_export"))

    sp = sub.add_parser("check-driver", help="is a drive driver conformant to msg_docs/?",
                        description="The controller side of the cell against a drive driver "
                        "that is running (realtime): joint names, units, stamps, QoS, effort "
                        "echo, zero and stale commands, round trip, re-arm; pass or fail per "
                        "check with its figures (exit code 3 if one fails). It commands small "
                        "torques (--probe-torque) for about 3 s.")
    _common_config(sp)
    sp.add_argument("--namespace", default="", help="the cell's namespace (default: root)")
    sp.add_argument("--driver-node", default="drive_driver", metavar="NAME",
                    help="a lifecycle driver that is not active is brought up for the check "
                    "and put back after it (default drive_driver)")
    sp.add_argument("--driver", metavar="SPEC",
                    help="check an in-process DriveHardware instead (canopen, a name "
                    "registered under pmech_ros.drives, pkg.module:Class): bring-up, state, "
                    "units, period budget, the drives' own stop on a stale command")
    sp.add_argument("--probe-torque", type=POSITIVE, default=0.05, metavar="NM",
                    help="amplitude of the probing torques, N m (default 0.05)")
    _json(sp, "the checks")
    sp.set_defaults(func=_lazy("cli.check_driver", "cmd_check_driver"))

    from .params_cmd import add_parser as add_params
    add_params(sub)
    from .sweep_cmd import add_parser as add_sweep
    add_sweep(sub)

    sp = sub.add_parser("bench", help="benchmarks that print figures",
                        description="Speed figures with baselines measured in the same run.")
    sp.add_argument("what", choices=("kinematics", "simulate", "planner", "cell", "layouts",
                                     "driver", "loop", "canopen", "kill", "bag", "soak",
                                     "logging",
                                     "all"),
                    help="which benchmark")
    sp.add_argument("--out", help="write a markdown report")
    sp.add_argument("--duration", type=POSITIVE, default=600.0,
                    help="soak length, s (loop: each way's, 60 s in all; canopen: each "
                    "way's, 30 s in all)")
    sp.add_argument("--points", type=COUNT, default=1_000_000,
                    help="points of the kinematics benchmark")
    sp.add_argument("--runs", type=COUNT, default=10,
                    help="runs of each layout (layouts), way (driver) or kill (kill)")
    sp.set_defaults(func=_lazy("bench.micro", "cmd_bench"))
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import faulthandler
    import signal
    if hasattr(signal, "SIGUSR1"):
        # `kill -USR1 <pid>` prints every thread's Python stack (a hung run says where)
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    from ..core.kinematics import UnreachableError
    from ..core.trajectory import PathError
    try:
        args.func(args)
    except BrokenPipeError:  # `pmech ... | head`
        return 0
    except (P.ConfigError, UnreachableError, PathError, UsageError) as e:
        print(f"pmech: error: {e}", file=sys.stderr)
        return 2
    except Interrupted as e:
        print(f"pmech: interrupted: {e}", file=sys.stderr)
        return 130
    except LostControl as e:
        print(f"pmech: error: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        what = {"simulate": "nothing was written (summary and figures come at the end)",
                "analyze": "nothing was written", "bench": "no report was written"}
        print(f"pmech: interrupted: {what.get(args.command, 'stopped')}", file=sys.stderr)
        return 130
    except OSError as e:  # a file or folder the user named: missing, no permission, full disk
        where = f": {e.filename}" if e.filename else ""
        print(f"pmech: error: {e.strerror or e}{where}", file=sys.stderr)
        return 2
    except Exception as e:  # a defect, not a user error: one line, the stack on request
        if os.environ.get("PMECH_DEBUG"):
            raise
        print(f"pmech: internal error: {type(e).__name__}: {e} (PMECH_DEBUG=1 prints the "
              "stack; please report it)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
