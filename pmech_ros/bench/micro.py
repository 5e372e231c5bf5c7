"""`pmech bench`: benchmarks that print figures, each against a baseline measured in the same run.

Not a test: nothing here asserts a speed. ``--out FILE`` also writes the figures as markdown.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..core import kinematics as kin
from ..core import params as P
from ..core import simulation as sim
from ..core.scalar import Model
from ..rt.proc import cpu_model


def machine() -> str:
    model = cpu_model()
    return (f"{os.cpu_count()} cores, {model}, Python {platform.python_version()}, "
            f"numpy {np.__version__}")


def best_of(fn: Callable[[], Any], repeat: int = 5) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_kinematics(n: int) -> list[str]:
    p = P.resolve({})
    geom, mode = kin.Geometry.from_params(p), "out-out"
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.5, 0.05], [0.5, 0.8], (n, 2))
    q, d = kin.ik_with_det_a(geom, pts, mode, strict=False)
    ok = np.isfinite(d)
    pts, q, asm = pts[ok], q[ok], np.sign(d[ok])
    m = len(pts)
    t_ik = best_of(lambda: kin.ik_with_det_a(geom, pts, mode))
    t_fk = best_of(lambda: kin.fk(geom, q, asm))
    t_all = best_of(lambda: kin.fk(geom, kin.ik_with_det_a(geom, pts, mode)[0], asm))
    # baseline: a plain per-point Python loop (scalar floats, no numpy per point)
    model = Model(p)
    k = min(m, 20_000)

    def loop() -> None:
        for x, y in pts[:k].tolist():
            bx, by = model.elbow(model.dx, model.dy, x, y, model.l1l, model.l2l, model.sl)
            ex, ey = model.elbow(model.cx, model.cy, x, y, model.l1r, model.l2r, model.sr)
            q1 = np.arctan2(by - model.dy, bx - model.dx)
            del q1
            _ = 4.0 * ((x - bx) * (y - ey) - (y - by) * (x - ex))

    t_loop = best_of(loop, 3) * m / k
    grid = 1000
    xs = np.linspace(-1.4, 1.4, grid)
    ys = np.linspace(-1.0, 1.0, grid)
    g = np.stack(np.meshgrid(xs, ys), -1)

    def smap() -> None:
        with np.errstate(all="ignore"):
            qq, dd = kin.ik_with_det_a(geom, g, mode, strict=False)
            kin.det_b(geom, qq, g)
            kin.det_a_aux(geom, g)

    t_map = best_of(smap, 3)
    return [
        "## kinematics (vectorised numpy, one core)",
        f"- points: {m} reachable of {n}",
        f"- IK + det A: {m / t_ik / 1e6:.1f} M points/s ({t_ik * 1e3:.1f} ms); target >= 10 M/s",
        f"- FK (given assembly): {m / t_fk / 1e6:.1f} M points/s",
        f"- IK + det A + FK: {m / t_all / 1e6:.1f} M points/s",
        f"- baseline per-point Python loop (IK + det A): {m / t_loop / 1e6:.3f} M points/s; "
        f"ratio {t_loop / t_ik:.0f}x",
        f"- 1000 x 1000 singularity map (det A, det B, det A*): {t_map * 1e3:.0f} ms",
    ]


def bench_simulate() -> list[str]:
    p = P.load_file("config/paper.yaml") if os.path.exists("config/paper.yaml") else P.resolve({})
    gc.collect()
    t0 = time.perf_counter()
    summary, _ = sim.simulate(p)
    total = time.perf_counter() - t0
    steps = summary["steps"] + 1
    # per-stage breakdown (instrumented loop, one more run)
    loop = sim.Loop(p)
    stages = dict.fromkeys(("reference", "measure", "controller", "supervisor", "plant RK4",
                            "recording"), 0.0)
    from ..core.control import measured_from_joints
    pc = time.perf_counter
    for k in range(loop.n_steps + 1):
        a = pc()
        ref = loop.reference(k)
        b = pc()
        js = loop.plant.measure()
        meas = measured_from_joints(loop.model, js.t, js.q, js.q_dot, js.phi, js.phi_dot,
                                    loop.previous_x)
        loop.previous_x = meas.x
        c = pc()
        req = loop.controller.step(ref, meas)
        d = pc()
        cmd = loop.supervisor.step(req, meas)
        e = pc()
        loop.plant.step(cmd.main, cmd.aux, loop.dt)
        f = pc()
        sim.row(ref, js, req, cmd, loop.model)
        g = pc()
        for name, dt in zip(stages, (b - a, c - b, d - c, e - d, f - e, g - f), strict=False):
            stages[name] += dt
    per = {k: v / steps * 1e6 for k, v in stages.items()}
    worst = max(per, key=per.get)
    loop_us = sum(v for k, v in per.items() if k != "recording")
    return [
        "## simulate (paper scenario, 1 kHz, handover)",
        f"- {summary['duration_s']:.3f} simulated s in {total:.3f} wall s: "
        f"{summary['duration_s'] / total:.1f}x real time ({total / steps * 1e6:.1f} us/step "
        "including recording); target >= 20x",
        f"- closed-loop step without recording: {loop_us:.1f} us "
        f"({1e6 / loop_us / 1000:.1f}x real time at 1 kHz)",
        "- per stage (us/step): " + ", ".join(f"{k} {v:.1f}" for k, v in per.items()),
        f"- limit: {worst} (pure-Python float arithmetic; the plant makes 4 forward-dynamics "
        "calls per RK4 step)",
    ]


def bench_planner() -> list[str]:
    """The job planner on 1000 segments (a zigzag of 1 mm lines: a blend at every corner),
    against the G-code reading alone as the baseline of the same run."""
    from ..core import gcode
    from ..core.planner import JobPlan, pieces_of
    lines = ["G21 G90 G1 X0 Y0 F6000"] + [f"G1 X{10 * (i % 2)} Y{i}" for i in range(1, 1001)]
    text = "\n".join(lines)
    t_parse = best_of(lambda: gcode.parse(text), 3)
    moves = gcode.parse(text)
    t_geom = best_of(lambda: pieces_of(moves, 1e-5, 0.2), 3)
    pieces = pieces_of(moves, 1e-5, 0.2)
    t_plan = best_of(lambda: JobPlan(pieces, 2.0), 3)
    plan = JobPlan(pieces, 2.0)
    t_jerk = best_of(lambda: JobPlan(pieces, 2.0, max_jerk=200.0), 3)
    jerk_plan = JobPlan(pieces, 2.0, max_jerk=200.0)
    return [
        "## job planner (1000 segments, 10 mm each, a blend at every corner)",
        f"- G-code reading: {t_parse * 1e3:.1f} ms (baseline)",
        f"- blends: {t_geom * 1e3:.1f} ms; timing (0.1 mm grid, "
        f"{len(plan.s)} points): {t_plan * 1e3:.0f} ms; ratio to reading "
        f"{(t_geom + t_plan) / t_parse:.0f}x",
        f"- per 1000 segments: {(t_parse + t_geom + t_plan) * 1e3:.0f} ms for "
        f"{plan.duration:.1f} s of motion",
        f"- with the jerk limit (200 m/s^3): timing {t_jerk * 1e3:.0f} ms "
        f"({t_jerk / t_plan:.2f}x the plain timing), {jerk_plan.duration:.1f} s of motion",
    ]


def bench_logging(calls: int = 200) -> list[str]:
    """A node's log line: rclpy's logger (the baseline) against the nodes' (nodes/log.py),
    each written to a file, as a launched node's output is."""
    import tempfile

    import rclpy
    import rclpy.logging

    from ..nodes import loop_container
    from ..nodes.log import NodeLogger
    loop_container.node_classes()  # a loop process's modules, loaded
    context = rclpy.Context()
    rclpy.init(context=context)
    plain = rclpy.logging.get_logger("pmech_bench_logging")
    fast = NodeLogger(plain)
    first: dict[str, float] = {}
    per_call: dict[str, float] = {}
    try:
        with tempfile.TemporaryFile("w") as sink:
            err = os.dup(2)
            os.dup2(sink.fileno(), 2)  # rcutils writes to fd 2
            try:
                for name, logger in (("nodes", fast), ("rclpy", plain)):
                    t0 = time.perf_counter()
                    logger.info("first")
                    first[name] = time.perf_counter() - t0

                    def burst(logger: Any = logger) -> None:
                        for _ in range(calls):
                            logger.info("a handover")
                    per_call[name] = best_of(burst) / calls
            finally:
                os.dup2(err, 2)
                os.close(err)
    finally:
        rclpy.shutdown(context=context)
    return [
        "## logging (one line to a file, the process's modules loaded)",
        f"- rclpy's logger (baseline): {per_call['rclpy'] * 1e6:.0f} us a line, "
        f"the process's first {first['rclpy'] * 1e3:.1f} ms",
        f"- the nodes' logger (nodes/log.py): {per_call['nodes'] * 1e6:.0f} us a line "
        f"({per_call['rclpy'] / per_call['nodes']:.0f}x faster), its first "
        f"{first['nodes'] * 1e3:.2f} ms (measured before rclpy's)",
    ]


def cmd_bench(args: argparse.Namespace) -> None:
    sections: list[list[str]] = []
    if args.what in ("kinematics", "all"):
        sections.append(bench_kinematics(args.points))
    if args.what in ("simulate", "all"):
        sections.append(bench_simulate())
    if args.what in ("planner", "all"):
        sections.append(bench_planner())
    if args.what in ("cell", "all"):
        from .cell import bench_cell
        sections.append(bench_cell())
    if args.what in ("layouts", "all"):
        from .cell import bench_layouts
        sections.append(bench_layouts(args.runs))
    if args.what in ("driver", "all"):
        from .driver import bench_driver
        sections.append(bench_driver(args.runs))
    if args.what in ("loop", "all"):
        from .loop import bench_loop
        sections.append(bench_loop(args.duration if args.what == "loop" else 60.0))
    if args.what in ("canopen", "all"):
        from .canopen import bench_canopen
        sections.append(bench_canopen(args.duration if args.what == "canopen" else 30.0))
    if args.what in ("kill", "all"):
        from .kill import bench_kill
        sections.append(bench_kill(args.runs))
    if args.what in ("bag", "all"):
        from .cell import bench_bag
        sections.append(bench_bag())
    if args.what in ("logging", "all"):
        sections.append(bench_logging())
    if args.what in ("soak", "all"):
        from .cell import bench_soak
        sections.append(bench_soak(args.duration if args.what == "soak" else 30.0))
    text = "\n".join(["# pmech benchmarks", "", f"Machine: {machine()}", ""]
                     + ["\n".join(s) + "\n" for s in sections])
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
