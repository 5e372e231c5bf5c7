"""`pmech run`: the ROS 2 cell. By default (``--processes composed``) the loop's nodes
(trajectory, controller, supervisor, plant) share one process and one executor
(nodes/loop_container.py, with in-process delivery: nodes/intra.py), and the recorder has
its own; ``--processes separate``: every node its own process; ``single``: all of them in
this one; ``loop``: no messages on the loop's path at all, the drives in the loop's own
thread (cli/loop_run.py, drivers/host.py).

Every child runs with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the environment chose
otherwise. Children are started as ``python -m pmech_ros.nodes.<node> --ros-args ...``, the
same entry points ``ros2 run pmech_ros <node>`` uses, and ended by PID only. A node that dies
is named and makes the run fail. At the end the bag is turned into ``summary.json`` with the
same keys as ``pmech simulate``.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .cell_spec import (LOOP, MANAGED, NodeSpec, cell, common_ros_args, joint_state_listeners,
                        node_specific)
from .common import Interrupted, UsageError, config_paths
from .offline import Progress, prepare_out, sim_params, write_run
from ..core import simulation as sim
from ..core import trajectory as traj
from ..core.kinematics import Geometry
from ..core.cell import StopRecord
from ..core.params import Params
from ..nodes import TEARDOWN_MARK
from ..rt.env import ros_env
from ..rt.affinity import Placement, allowed, cpu_list, pin, placement
from ..rt.fifo_guard import DROPPED, FifoGuard
from ..rt.proc import cpu_s, progress_of, rss_mb



def _die_with_parent() -> None:
    """Child side of Popen: get SIGTERM if the launcher dies, even by SIGKILL (Linux)."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def ros_args(args: argparse.Namespace, params: Params) -> list[str]:
    """--ros-args for every node (cell_spec: the same as the launch file's)."""
    return ["--ros-args", *common_ros_args(config_paths(args.config), params,
                                           getattr(args, "set", []) or [],
                                           args.namespace or "")]


def cell_spec_of(args: argparse.Namespace, params: Params, out: Path, priority: int
                 ) -> list[NodeSpec]:
    """The cell's processes for these command-line arguments (cell_spec.cell)."""
    return cell(config_paths(args.config), params, out, getattr(args, "set", []) or [],
                args.namespace or "", priority, layout_of(args), driver_of(args))


def driver_of(args: argparse.Namespace) -> str:
    """sim, topic (the DDS drive driver; ``external``, its former name, is the same) or a
    hosted DriveHardware's spec."""
    spec = getattr(args, "driver", None) or "sim"
    return "topic" if spec == "external" else spec


# a drive driver's cell: no step of the record for this long means the driver has stopped
# (or never ran its loop); the run ends, said as its result. At least as long as the record
# takes to pass a step whose command was missed (the recorder's Frontier: its history of
# steps later, 1 s at 1 kHz; a 400 Hz cell was ended so, 2.5 s after its first miss)
DRIVER_STALL_S = 2.0
STALL_MARGIN_S = 1.0


def driver_stall_s(rate_hz: float) -> float:
    from ..nodes.qos import LOOP_QOS  # (the recorder's Frontier history: the publishers')
    return max(DRIVER_STALL_S, LOOP_QOS.depth / rate_hz + STALL_MARGIN_S)


def layout_of(args: argparse.Namespace) -> str:
    """composed (default), separate, single (--single-process is --processes single) or
    loop (also implied by in-process drives: --driver NAME or pkg.module:Class)."""
    if driver_of(args) not in ("sim", "topic"):
        return "loop"
    return "single" if getattr(args, "single_process", False) else \
        getattr(args, "processes", None) or "composed"


def loop_priority(args: argparse.Namespace) -> int:
    """SCHED_FIFO priority for the loop nodes: 0 (normal scheduling) unless asked. FIFO makes
    the loop fast (lockstep ~1430 steps/s, realtime 1 kHz p99 0.9 ms) but on 2 cores the
    simulated cell holds both at ~90 %, and the kernel's fair server then stalls every FIFO
    task for up to 50 ms a second to run the starved normal ones: 600 s soaks faulted after
    112-459 s. Against a drive driver on normal scheduling a FIFO cell starves the driver
    instead (p99 1.2-2.1 ms, 1-4 % of the steps missed). Opt-in (docs/cell.md, Scheduling)."""
    chosen = getattr(args, "realtime_priority", None)
    if chosen is None:
        return 0
    if not 0 <= chosen <= 98:
        raise SystemExit(f"pmech run: --realtime-priority {chosen}: not 0 to 98")
    return chosen


def placement_of(args: argparse.Namespace) -> Placement | None:
    """Where the cell's processes run (rt/affinity.py): ``--loop-cpus``, by default the last
    CPU for the loop process of a drive driver's composed cell on SCHED_FIFO, and no pinning
    otherwise. A simulated cell's loop and plant, or three separate loop processes, need
    more than one core of 2; and at normal scheduling a pinned loop shares its one CPU with
    whatever else runs there: beside a CPU hog per core it misses more steps pinned than
    free, and may not even stop under control (docs/cell.md, Where the processes run)."""
    by_default = driver_of(args) == "topic" and layout_of(args) == "composed" and \
        loop_priority(args) > 0
    try:
        return placement(getattr(args, "loop_cpus", None), by_default)
    except ValueError as e:
        raise UsageError(f"--loop-cpus {e}") from None


def _child_start(cpus: frozenset[int] | None) -> None:
    """Child side of Popen, before exec: its CPUs (every thread it starts inherits them)."""
    _die_with_parent()
    pin(cpus)


def run_params(args: argparse.Namespace) -> Params:
    p = sim_params(args)
    if getattr(args, "plant", None):  # the nodes get the plant as the launcher resolved it
        from ..core.plant_file import overrides
        args.plant = None
        args.set = [*args.set, *overrides(p)]
    if args.mode:
        from ..core import params as P
        p = P.override(p, **{"simulation.timing": args.mode})
    return p


class Cell:
    """The child processes of one run, started and ended by PID."""

    def __init__(self, args: argparse.Namespace, params: Params, out: Path):
        self.out = out
        self.logs = out / "logs"
        self.logs.mkdir(exist_ok=True)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.holds: dict[str, tuple[str, ...]] = {}  # process -> the nodes in it
        self.cpu: dict[str, float] = {}
        self.rss: dict[str, tuple[float, float]] = {}
        self.killed: list[str] = []  # did not end within the timeout after SIGINT
        env = ros_env()
        self.priority = loop_priority(args)
        self.placement = placement_of(args)
        self.launcher_cpus = allowed()
        if self.placement is not None:
            pin(self.placement.rest)  # the launcher (its manager node's threads follow)
        for spec in cell_spec_of(args, params, out, self.priority):  # the recorder first
            log = open(self.logs / f"{spec.executable}.log", "wb")
            cpus = None if self.placement is None else self.placement.of(set(spec.holds), LOOP)
            # `python -m pmech_ros.nodes.<node>`: the module its console script runs
            self.procs[spec.executable] = subprocess.Popen(
                [sys.executable, "-m", f"pmech_ros.nodes.{spec.executable}", *spec.arguments,
                 "--ros-args", *spec.ros_args], stdout=log, stderr=subprocess.STDOUT, env=env,
                stdin=subprocess.DEVNULL, start_new_session=True,
                preexec_fn=functools.partial(_child_start, cpus))
            self.holds[spec.executable] = spec.holds
        # the process of the plant: the run ends when it does (a drive driver's cell: when
        # the record has the job's last step)
        self.plant = next((n for n, h in self.holds.items() if "plant_node" in h), None)
        (out / "pids.json").write_text(json.dumps({n: p.pid for n, p in self.procs.items()}))

    def sample_cpu(self) -> None:
        """CPU seconds (user + system) and RSS (first, last) of each child, from /proc."""
        for n, p in self.procs.items():
            try:
                self.cpu[n] = cpu_s(p.pid)
                rss = rss_mb(p.pid)
                first = self.rss.get(n, (rss, rss))[0]
                self.rss[n] = (first, rss)
            except (OSError, IndexError, ValueError):
                pass

    def drives_in(self, name: str) -> bool:
        """Does process ``name`` hold the side nearest the drives that is ours: the plant,
        or in a drive driver's cell the supervisor (its death leaves the driver's own
        watchdog, not a stop this cell can wait for)?"""
        return name == self.plant or (self.plant is None and
                                      "supervisor_node" in self.holds[name])

    def dead(self) -> list[tuple[str, int]]:
        return [(n, p.returncode) for n, p in self.procs.items()
                if p.poll() is not None and n != self.plant]

    def stop(self, names: list[str], timeout: float = 10.0) -> None:
        for n in names:
            p = self.procs[n]
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for n in names:
            p = self.procs[n]
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
                self.killed.append(n)

    def work_done(self, name: str) -> bool:
        return work_done(self.logs, name, self.holds[name])

    def tail(self, name: str, lines: int = 8) -> str:
        text = (self.logs / f"{name}.log").read_text(errors="replace").splitlines()
        return "\n".join(text[-lines:])


# a peer's death: the launcher sees it within its 0.1 s poll, the drive side within its
# watchdog; a stop at rest reported from this long before the launcher saw it counts
DEATH_SEEN_S = 0.5
# and waits this long for the stop to reach rest (the policy's bound is 0.4 s from the
# paper's speed; the rest is for a loaded host, whose realtime plant falls behind the wall)
REST_WAIT_S = 10.0


def run_multi(args: argparse.Namespace, params: Params, out: Path, n_steps: int
              ) -> tuple[dict[str, float], dict[str, tuple[float, float]], str | None, list[str],
                         str | None]:
    """Run the cell as separate processes; return CPU s and RSS MB (first, last) per node,
    why the launcher's FifoGuard dropped SCHED_FIFO (None: it did not), the nodes killed
    in their ROS teardown after their work was done, and why a drive driver's run ended
    before its last step (None: it did not)."""
    cell = Cell(args, params, out)
    if cell.priority or cell.placement:
        how = f"SCHED_FIFO {cell.priority}" if cell.priority else "normal scheduling"
        where = f", {cell.placement.describe()}" if cell.placement else ""
        if cell.placement and cell.plant is None:
            # the driver is not ours to place; on the loop's CPU, two FIFO processes take
            # turns there: p99 1.8-2.9 ms, and a deadline stop in one of two runs
            where += (f"; a drive driver on this host belongs on CPU "
                      f"{cpu_list(cell.placement.rest)} (its cpu_affinity parameter)")
        print(f"pmech run: {how}{where}", file=sys.stderr, flush=True)
    guard = None
    if cell.priority:
        # the nodes' own guards need their GIL, which a thread stuck in a blocked publish
        # holds: this one has its own (FIFO, above the loop) and guards every child
        guard = FifoGuard(lambda reason: print(f"pmech run: {DROPPED} in every node: "
                                               f"{reason}", file=sys.stderr),
                          pids=[p.pid for p in cell.procs.values()],
                          labels={p.pid: n for n, p in cell.procs.items()})
        guard.start()
    started = time.monotonic()
    bar = Progress("run", args.quiet)
    plant = cell.procs[cell.plant] if cell.plant else None
    manager = None
    stalled = None  # why a drive driver's run ended early
    died: tuple[str, int, float] | None = None  # a peer that died: name, exit code, when
    dead_note = None
    driver = args.driver_node if cell.plant is None else None
    try:
        manager = bring_up(cell, params, args.namespace or "", driver,
                           getattr(args, "driver_timeout", 30.0))
        stall_s = driver_stall_s(float(params.simulation.rate_hz))
        while plant.poll() is None if plant else not driver_done(manager, n_steps, stall_s):
            dead = cell.dead()
            if dead and died is None:
                name, code = dead[0]
                if name == "recorder_node" or cell.drives_in(name):
                    # nothing left records, or the drive side itself is gone: nothing to wait for
                    cell.stop(list(cell.procs))
                    raise RuntimeError(f"{name} died (exit code {code}):\n{cell.tail(name)}")
                died = (name, code, time.monotonic())
                if params.realtime:
                    print(f"pmech run: {name} died (exit code {code}): the drive side stops "
                          "the mechanism (docs/cell.md#safety); waiting for it to be at rest",
                          file=sys.stderr, flush=True)
            if died is not None and not params.realtime:
                # a lockstep plant steps only on its command: nothing moves from here on
                dead_note = (f"{died[0]} died (exit code {died[1]}); lockstep: the simulated "
                             "plant waits for its commands, the mechanism stands where it was")
                print(f"pmech run: {dead_note}", file=sys.stderr, flush=True)
                break
            if died is not None:
                rest = manager.at_rest_since(died[2] - DEATH_SEEN_S)
                if rest is not None or time.monotonic() - died[2] > REST_WAIT_S:
                    dead_note = (f"{died[0]} died (exit code {died[1]}); " + (
                        f"at rest by {rest.node}'s {rest.stop} ({rest.cause})" if rest else
                        f"not reported at rest within {REST_WAIT_S:g} s"))
                    print(f"pmech run: {dead_note}", file=sys.stderr, flush=True)
                    break
            if plant:
                bar(progress_of(cell.logs / f"{cell.plant}.log"), n_steps)
            else:
                bar(max(manager.progress, 0), n_steps)
            manager.executor.spin_once(timeout_sec=0.1)
            cell.sample_cpu()
            if time.monotonic() - started < 1.5:  # the first RSS is taken once started up
                cell.rss.clear()
        if driver is not None and died is None:  # done; the driver is not the cell's to end
            stalled = driver_stall(manager, n_steps, stall_s)
            if stalled:
                print(f"pmech run: {stalled}", file=sys.stderr, flush=True)
            print(f"pmech run: {manager.controlled_stop()}; "
                  f"{manager.release_driver(driver)}", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        print("pmech run: interrupted: stopping the cell", file=sys.stderr, flush=True)
        if manager is not None:  # the drives stop under control before the cell ends
            print(f"pmech run: {manager.controlled_stop()}", file=sys.stderr, flush=True)
            if driver is not None:
                print(f"pmech run: {manager.release_driver(driver)}", file=sys.stderr)
        cell.stop([n for n in cell.procs if n != "recorder_node"])
        cell.stop(["recorder_node"])
        raise
    finally:
        if manager is not None:
            manager.close()
        if guard is not None:
            guard.stop()
        pin(cell.launcher_cpus)
    bar(n_steps, n_steps)
    if died is not None:  # the drive side was up until at rest: the record is complete to it
        stalled = dead_note
    if died is not None and cell.plant:
        # it was not done: ended once the stop was at rest, first (its peers ended first, it
        # would see its command stream stop and make a stop of its own in the record)
        cell.stop([cell.plant])
    cell.stop([n for n in cell.procs if n not in ("recorder_node", cell.plant)])
    code = plant.returncode if plant else 0
    cell.stop(["recorder_node"])
    if code != 0 and cell.plant and not cell.work_done(cell.plant) and died is None:
        raise RuntimeError(f"{cell.plant} failed (exit code {code}):\n{cell.tail(cell.plant)}")
    # Destroying the DDS entities at exit hung now and then (rmw destroy_participant), and a
    # composed process once aborted there ("malloc_consolidate(): unaligned fastbin chunk",
    # 1 in ~10 runs beside a CPU hog, in rclpy/Fast DDS teardown): after every node of it
    # logged that its work was done, that loses nothing, and is reported, not failed
    hung = [n for n, p in cell.procs.items()
            if (n in cell.killed or p.returncode not in (0, -2)) and cell.work_done(n)]
    failed = [(n, p.returncode) for n, p in cell.procs.items()
              if p.returncode not in (0, -2) and n not in hung
              and (died is None or n != died[0])]
    if failed:
        raise RuntimeError(f"{failed[0][0]} exited with {failed[0][1]}:\n{cell.tail(failed[0][0])}")
    if hung:
        print(f"pmech run: warning: {', '.join(hung)} hung or crashed in the ROS teardown after "
              "its work was done (nothing lost; the log has the stack or the error)",
              file=sys.stderr)
    cpu = {n: cell.cpu.get(n, 0.0) for n in cell.procs}  # every process, even one not sampled
    return cpu, cell.rss, guard.demoted if guard else None, hung, stalled


def driver_done(manager: Any, n_steps: int, stall_s: float) -> bool:
    """A drive driver's cell: the record has the job's last step, or has stood still for
    ``stall_s`` (driver_stall_s: the driver stopped; the run ends, and says so,
    ``driver_stall``)."""
    return manager.progress >= n_steps or manager.progress_stood_s() > stall_s


def driver_stall(manager: Any, n_steps: int, stall_s: float) -> str | None:
    """Why a drive driver's run ended before the job's last step (None: it did not)."""
    if manager.progress >= n_steps:
        return None
    return (f"the drive driver's joint_states stopped: the record stood at step "
            f"{manager.progress} for {stall_s:g} s")


def bring_up(cell: Cell, params: Params, namespace: str, driver: str | None = None,
             driver_timeout: float = 30.0) -> Any:
    """Configure and activate the cell's lifecycle nodes (they start unconfigured); a drive
    driver's cell also brings up the driver (Manager.bring_up_driver)."""
    from ..nodes.manager import LifecycleError, Manager
    names = tuple(n for n in MANAGED if driver is None or n != "plant_node")
    manager = Manager(namespace, float(params.simulation.rate_hz), names)
    try:
        if driver is None:
            manager.bring_up(timeout=60.0, alive=lambda: not cell.dead())
        else:
            manager.bring_up_with_driver(driver, joint_state_listeners(cell.holds.values()),
                                         driver_timeout, alive=lambda: not cell.dead())
    except LifecycleError as e:
        manager.close()
        cell.stop(list(cell.procs))
        dead = cell.dead()
        why = f"\n{cell.tail(dead[0][0])}" if dead else ""
        raise RuntimeError(f"lifecycle: {e}{why}") from None
    return manager


def logged(names: Sequence[str], logs: Path, mark: str) -> list[str]:
    """The nodes of ``names`` whose log holds ``mark``."""
    return [n for n in names if mark in (logs / f"{n}.log").read_text(errors="replace")]


def work_done(logs: Path, process: str, nodes: Sequence[str]) -> bool:
    """Did every node of ``process`` log that only its ROS teardown was left? Then a hang or
    a crash destroying its DDS entities loses nothing (the recorder closes its bag first)."""
    text = (logs / f"{process}.log").read_text(errors="replace")
    return all(f"[{node}]: {TEARDOWN_MARK}" in text for node in nodes)


def run_single(args: argparse.Namespace, params: Params, out: Path) -> None:
    """All nodes in this process on one executor."""
    for k, v in ros_env().items():
        os.environ.setdefault(k, v)
    import rclpy

    from ..nodes.common import spin
    from ..nodes.controller_node import ControllerNode
    from ..nodes.plant_node import PlantNode
    from ..nodes.recorder_node import RecorderNode
    from ..nodes.supervisor_node import SupervisorNode
    from ..nodes.trajectory_node import TrajectoryNode
    common = ros_args(args, params)
    rclpy.init(args=[])
    nodes: list[Any] = []
    try:
        for cls, name in ((RecorderNode, "recorder_node"), (ControllerNode, "controller_node"),
                          (SupervisorNode, "supervisor_node"),
                          (TrajectoryNode, "trajectory_node"), (PlantNode, "plant_node")):
            # (lockstep=False: no nice for the recorder, it would nice the whole process)
            nodes.append(cls(cli_args=common + node_specific(
                name, out, False, loop_priority(args)),
                             use_global_arguments=False))
        plant, recorder = nodes[-1], nodes[0]
        by_name = {n.get_name(): n for n in nodes}
        for transition in ("configure", "activate"):  # the in-process lifecycle manager
            for name in MANAGED:
                if getattr(by_name[name], f"trigger_{transition}")().name != "SUCCESS":
                    raise RuntimeError(f"lifecycle: {name}: '{transition}' refused (its log)")
        spin(nodes, plant.done, drain_s=0.3)
        recorder.finish()
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.shutdown()


def _sigterm(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt  # stop the cell cleanly, as on Ctrl-C


def cmd_run(args: argparse.Namespace) -> None:
    signal.signal(signal.SIGTERM, _sigterm)
    # started in the background of a script, a process inherits SIGINT ignored (and Python
    # then keeps it so): `kill -INT` did nothing, the cell ran its whole job (a 30 s run took
    # 37 s to end; beside a CPU hog past a test's 60 s). The cell must stop on it anyway
    signal.signal(signal.SIGINT, signal.default_int_handler)
    params = run_params(args)
    if driver_of(args) == "topic":
        if params.simulation.timing != "realtime":
            raise UsageError("--driver topic: a drive driver runs on its own clock; add "
                             "--mode realtime")
        if layout_of(args) == "single":
            raise UsageError("--driver topic: the driver is another process; use "
                             "--processes composed or separate")
        if loop_priority(args) == 0:  # (a warning: also with --quiet, which is the bar)
            # docs/drivers.md: at normal scheduling on 2 cores the round trip's p99 is
            # 1.4-2.7 ms, and the deadline monitor may stop the job
            print("pmech run: --driver topic at normal scheduling: commands may come late "
                  "often enough for the deadline monitor to stop the job; --realtime-priority "
                  "50, and the driver's realtime_priority, hold 1 kHz on 2 cores "
                  "(docs/drivers.md)", file=sys.stderr, flush=True)
    if driver_of(args) not in ("sim", "topic"):
        from ..drivers.registry import is_hardware_spec
        if not is_hardware_spec(driver_of(args)):
            raise UsageError(f"--driver {driver_of(args)}: not sim, topic, a name "
                             "registered under pmech_ros.drives or pkg.module:Class")
    if layout_of(args) == "loop" and driver_of(args) == "topic":
        raise UsageError("--processes loop hosts the drives in the loop's thread: --driver "
                         "sim (an external driver is another process: composed or separate)")
    placement_of(args)  # a bad --loop-cpus fails before anything starts
    out = prepare_out(args.out, args.force, ("summary.json", "bag"))
    if (out / "bag").exists():
        shutil.rmtree(out / "bag")  # --force was given
    if layout_of(args) == "loop":
        from .loop_run import run_loop
        run_loop(args, params, out, loop_priority(args), driver_of(args))
        return
    loop_law = traj.from_params(params)
    n_steps, dt = sim.steps_for(params, loop_law)
    geom = Geometry.from_params(params)
    path_report = traj.check_path(geom, params.control.working_mode, loop_law, n_steps * dt,
                                  float(params.simulation.rate_hz))
    t0 = time.monotonic()
    try:
        if layout_of(args) == "single":
            t_cpu = time.process_time()
            run_single(args, params, out)
            cpu = {"all nodes": time.process_time() - t_cpu}
            import resource
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3
            rss = {"all nodes (peak)": (peak, peak)}
            ended = None
        else:
            cpu, rss, launcher_dropped, hung, ended = run_multi(args, params, out, n_steps)
    except RuntimeError as e:
        raise UsageError(f"the cell failed: {e}") from None
    except KeyboardInterrupt:
        raise Interrupted(f"the cell was stopped (every node ended by SIGINT, the recorder "
                          f"last); the bag so far is in {out / 'bag'}: `pmech bag info` reads "
                          "it, `pmech bag recover` rebuilds it if it was cut") from None
    wall = time.monotonic() - t0
    if layout_of(args) == "single":
        from ..nodes.common import fifo_dropped
        dropped = ["all nodes"] if fifo_dropped() else []
        hung = []
    else:
        dropped = logged([n for n in cpu if n != "recorder_node"], out / "logs", DROPPED) + (
            ["launcher (all nodes)"] if launcher_dropped else [])
    if dropped:
        print(f"pmech run: warning: SCHED_FIFO dropped (normal threads starved) in "
              f"{', '.join(dropped)}; see the logs", file=sys.stderr)
    from ..bag.reader import (BagError, faults_from_bag, node_values_from_bag, series_from_bag,
                              stops_from_bag)
    try:
        series, counts = series_from_bag(out / "bag", params, args.namespace,
                                         until_step=n_steps)
    except BagError as e:
        raise UsageError(f"the run's bag cannot be summarised: {e}") from None
    if len(series) == 0:
        raise UsageError(f"the bag {out / 'bag'} holds no complete step ({counts})")
    summary = sim.summarize(params, series, path_report["singular_crossings"])
    summary["cell"] = {"processes": len(cpu), "layout": layout_of(args), "wall_s": wall,
                       "rss_mb": rss,
                       "steps_recorded": len(series), "steps_expected": n_steps + 1,
                       "namespace": args.namespace or "/", "timing": params.simulation.timing,
                       "cpu_s": cpu, "fifo_dropped": dropped, "killed_in_teardown": hung,
                       "supervisor_faults": faults_from_bag(out / "bag", args.namespace)}
    if driver_of(args) == "topic":
        # what the drives' effort echo said of each step's command (the supervisor's count);
        # the output point is the controller's estimate from the encoders (no true point)
        echo = node_values_from_bag(out / "bag", "supervisor_node", args.namespace, "echo ")
        summary["cell"]["driver"] = {
            "node": args.driver_node, "output_point": "estimated from the encoders"
            if counts.get("output_point", 0) == 0 else "published by the driver",
            "echo": {k[5:]: int(float(v)) for k, v in echo.items()}}
    faults = summary["cell"]["supervisor_faults"]
    if faults:
        print(f"pmech run: warning: the supervisor went to FAULT {len(faults)} time(s) (drives "
              f"torque-free), first {faults[0]['t_s']:.2f} s in: {faults[0]['reason']}",
              file=sys.stderr)
    stats = out / "plant_stats.json"
    if stats.exists():
        summary["cell"]["plant"] = json.loads(stats.read_text())
    stops = stops_from_bag(out / "bag", float(params.simulation.rate_hz), args.namespace)
    plant_stop = summary["cell"].get("plant", {}).get("stop")
    if plant_stop:
        # the drives' own quick stop: its figures from the stats file, which, unlike a last
        # report on the wire, the end of the run cannot lose
        final = StopRecord.from_dict({k: v for k, v in plant_stop.items() if k != "rest_x"})
        stops = sorted([s for s in stops if (s.node, s.decided_step) != (
            final.node, final.decided_step)] + [final], key=lambda r: (r.step, r.node))
    summary["cell"]["stops"] = [s.as_dict() for s in stops]
    summary["stop"] = sim.stop_summary(stops)
    # loss of control is never a normal result: its cause, in summary.json and the exit code
    cause = sim.first_cause(stops)
    summary["cell"]["ended"] = ended  # why the run ended before its last step (None: it did not)
    if cause is not None:
        summary["result"] = sim.stopped(cause)
    elif faults:
        summary["result"] = faults[0]["reason"]  # "FAULT: why"
    elif ended:
        summary["result"] = f"stopped: {ended}"
    write_run(args, summary, series, "run", out)
