"""What a cell is made of: which executables, with which ``--ros-args``. The one place both
`pmech run` (cli/run.py) and `ros2 launch pmech_ros cell.launch.py` (launch/) read, so
the two start the same nodes with the same parameters, namespace and remaps (a test checks
the launch file against this). Pure: no rclpy, no launch import.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..core.params import Params
from ..interfaces.contract import MANAGED_NODES

NODES = ("controller_node", "supervisor_node", "trajectory_node", "plant_node")
RECORDER = "recorder_node"
CONTAINER = "loop_container"  # nodes/loop_container.py
# the loop's nodes in one process, the recorder in its own (docs/cell.md, Layouts). The trajectory
# streams its reference ahead either way, but alone beside a CPU hog its process stalled for
# 50-700 ms now and then, past a 100 ms horizon; composed, it tops the horizon up after each
# step's command
LOOP = ("trajectory_node", "controller_node", "supervisor_node", "plant_node")
# a drive vendor's driver in place of the plant (pmech_ros/drivers/): the cell's side of the
# loop in one process, the driver the only other process on the per-step path. The
# controller first: on a joint state from another process the subscriptions of this one are
# served in the order they were made, and the trajectory's top-up is not on the loop's path
EXTERNAL_LOOP = ("controller_node", "supervisor_node", "trajectory_node")
DRIVERS = ("sim", "topic")  # plant_node, or a drive driver node the cell waits for
# composed (the default), every node its own process, or all of them in the launcher's
LAYOUTS = ("composed", "separate", "single")
# lifecycle nodes (nodes/common.py ManagedNode), in activation order: started unconfigured
# (autostart:=false) and driven by the launcher's manager (nodes/manager.py) or by the launch
# file's lifecycle events, so nothing drives before the supervisor is armed
MANAGED = MANAGED_NODES
RECORDER_BELOW_LOOP = 10  # realtime FIFO: the recorder's priority under the loop's


@dataclass(frozen=True)
class NodeSpec:
    """One process of the cell: ``<executable> <arguments> --ros-args <ros_args>``, holding
    ``nodes`` (one node, or the container's)."""

    executable: str
    ros_args: tuple[str, ...]
    arguments: tuple[str, ...] = ()
    nodes: tuple[str, ...] = ()

    @property
    def holds(self) -> tuple[str, ...]:
        return self.nodes or (self.executable,)


def process_of(node: str, layout: str = "composed") -> str:
    """The process (and log file name, ``logs/<process>.log``) that holds ``node``."""
    return CONTAINER if layout == "composed" and node in LOOP else node


def common_ros_args(config: Path | Sequence[Path], params: Params, sets: list[str],
                    namespace: str) -> list[str]:
    """For every node: the params file(s), then the command line's overrides, the
    namespace."""
    out = [a for c in ([config] if isinstance(config, Path) else config)
           for a in ("--params-file", str(c))]
    # what the command line may change besides --set (cli/offline.sim_params): the nodes run
    # with the same values the launcher reads the bag with (--rate was not passed on once: the
    # nodes ran at 1 kHz, the summary read their stamps at the rate asked for)
    overrides = [f"simulation.duration_s:={params.simulation.duration_s!r}",
                 f"simulation.rate_hz:={params.simulation.rate_hz!r}",
                 f"simulation.timing:={params.simulation.timing}",
                 f"supervisor.strategy:={params.supervisor.strategy}"]
    for item in sets:
        key, _, value = item.partition("=")
        overrides.append(f"{key.strip()}:={value}")
    for o in overrides:
        out += ["-p", o]
    if namespace.strip("/"):
        out += ["-r", f"__ns:=/{namespace.strip('/')}"]
    return out


def node_specific(name: str, out: Path, lockstep: bool, priority: int = 0) -> list[str]:
    """A node's own parameters in a `pmech run` cell."""
    fifo = ["-p", f"realtime_priority:={max(priority - 5, 1) if priority else 0}"] \
        if name == "trajectory_node" else ["-p", f"realtime_priority:={priority}"]
    if name in MANAGED:
        fifo += ["-p", "autostart:=false"]
    if name == "plant_node":
        # wait for the joint_states subscribers: trajectory, controller, recorder (the
        # supervisor subscribes only in FAULT or its controlled stop)
        return ["-p", "start_subscribers:=3", "-p", "wait_for_recorder:=true", "-p",
                f"stats_file:={out / 'plant_stats.json'}", *fifo]
    if name == RECORDER:
        # lockstep with a FIFO loop: the recorder yields the cores to the loop (the plant's
        # back-pressure keeps it from falling behind). Realtime: it must keep up, so it goes
        # on FIFO too, below the loop. On normal scheduling under a FIFO loop it starved:
        # 150 s soaks recorded 3 % (UDP) and 53 % (SHM) of the steps, and a 50 ms stall
        # faulted the loop within 30-60 s (the kernel's fair server lends starved normal
        # tasks 50 ms a second); on FIFO 40: every step recorded, no stall.
        if not priority:
            return ["-p", f"output:={out / 'bag'}"]
        own = ["-p", "nice:=10"] if lockstep else \
            ["-p", f"realtime_priority:={max(priority - RECORDER_BELOW_LOOP, 1)}"]
        return ["-p", f"output:={out / 'bag'}", *own]
    return fifo


def cell(config: Path | Sequence[Path], params: Params, out: Path, sets: list[str] | None = None,
         namespace: str = "", priority: int = 0, layout: str = "composed", driver: str = "sim"
         ) -> list[NodeSpec]:
    """The processes of a cell, the recorder first (it must miss nothing). ``composed``: the
    loop's nodes (LOOP) in one loop_container; ``separate``: every node its own process.
    ``driver="topic"`` (or ``external``, its former name): no plant (a drive driver stands in
    for it, started by someone else), the supervisor watches the drives' effort echo. The
    managed nodes start unconfigured either way (a lifecycle manager brings them up)."""
    if layout not in ("composed", "separate"):
        raise ValueError(f"layout {layout!r}: not one of composed, separate")
    driver = "topic" if driver == "external" else driver
    if driver not in DRIVERS:
        raise ValueError(f"driver {driver!r}: not one of {', '.join(DRIVERS)}")
    external = driver == "topic"
    common = common_ros_args(config, params, [*(sets or []), *(
        ["supervisor.watch_drive_echo=true"] if external else [])], namespace)
    lockstep = params.simulation.timing == "lockstep"
    nodes = tuple(n for n in NODES if not (external and n == "plant_node"))
    loop = EXTERNAL_LOOP if external else LOOP
    alone = (RECORDER, *nodes) if layout == "separate" else \
        (RECORDER, *(n for n in nodes if n not in loop))
    specs = [NodeSpec(name, (*common, *node_specific(name, out, lockstep, priority)))
             for name in alone]
    if layout == "composed":
        arguments: list[str] = []
        for name in loop:
            own = node_specific(name, out, lockstep, priority)
            arguments += [name, *(a for a in own if a != "-p")]
        specs.append(NodeSpec(CONTAINER, tuple(common), tuple(arguments), loop))
    return specs


def joint_state_listeners(processes: Iterable[Sequence[str]]) -> int:
    """Of these processes (the nodes each holds), those that take ``joint_states`` besides a
    plant: trajectory, controller, supervisor (a drive driver's echo), recorder. One DDS
    subscription each (realtime: a process's nodes share one, nodes/intra.py), what a drive
    driver's manager waits for before it activates the driver."""
    return sum(1 for nodes in processes if set(nodes) & {"trajectory_node", "controller_node",
                                                         "supervisor_node", RECORDER})


def find_config(path: str) -> Path:
    """A config file as given, else by its name in the installed share directory
    (``share/pmech_ros/config``, found through the ament index) or in the source tree's
    ``config/``: so `pmech run` works from any folder and after `colcon build`."""
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p.resolve() if p.exists() else p
    candidates = []
    try:
        from ament_index_python.packages import (PackageNotFoundError,
                                                 get_package_share_directory)
        try:
            candidates.append(Path(get_package_share_directory("pmech_ros")) / "config")
        except (PackageNotFoundError, OSError):  # not installed, or no AMENT_PREFIX_PATH
            pass
    except ImportError:  # no ament index here: the source tree only
        pass
    candidates.append(Path(__file__).resolve().parents[2] / "config")
    for d in candidates:
        for name in (p, Path(p.name)):
            f = d / name if not str(name).startswith("config/") else d / Path(name).name
            if f.exists():
                return f.resolve()
    return p
