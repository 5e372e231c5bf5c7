"""`ros2 launch pmech_ros cell.launch.py [config:=paper.yaml] [namespace:=cell_a]
[timing:=lockstep|realtime] [out:=out/launch] [set:="dynamics.mass=5 ..."]
[processes:=composed|separate] [driver:=sim|topic|canopen|NAME|pkg.module:Class]
[driver_node:=drive_driver]
[loop_cpus:=auto|none|LIST] [markers:=false|true] [job_queue:=false|true]`

The same cell as `pmech run`: the same processes, executables, parameters, namespace and
remaps (both read pmech_ros/cli/cell_spec.py; tests/test_launch.py checks it). By default
(``composed``) trajectory, controller, supervisor and plant share one loop_container
process and the recorder has its own; ``separate``: every node its own process.
`pmech run` also turns the bag into summary.json; here the bag is written to ``out``/bag and
`pmech plot` / `pmech bag info` read it.

The supervisor and the plant are lifecycle nodes started unconfigured (as `pmech run` starts
them). Composed, the lifecycle_manager process brings them up through their services, as
`pmech run`'s own manager does (launch_ros's lifecycle events address one node per
process); separate, launch_ros's lifecycle events do the same: configure the supervisor,
activate it, then configure and activate the plant (which starts the run).
`ros2 lifecycle set /supervisor_node deactivate` is then the controlled stop.

``driver:=topic`` (realtime; ``external`` is its former name): no plant; a drive driver
(``driver_node``, a lifecycle node started unconfigured by its vendor's launch) stands in for
it, and the lifecycle_manager brings it up after the cell, in either layout (as `pmech run
--driver topic`). ``driver:=canopen``, a name registered under ``pmech_ros.drives`` or
``pkg.module:Class``: the drives in the loop's own thread, one process (as `pmech run
--driver canopen`: read -> control -> write each period, the record written to ``out``).

``markers:=true`` adds the RViz markers node (markers_node) to the cell. ``job_queue:=true``
starts the job queue (`pmech job --serve`, the console script job_queue_node) instead of
one run: it takes jobs on ``job_queue/submit`` and brings the cell up for each, with this
launch's config, overrides, timing and namespace, each job's record under ``out``.
"""

from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, ExecuteProcess, OpaqueFunction,
                            RegisterEventHandler)
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition

ARGUMENTS = {
    "config": ("paper.yaml", "ROS params file (a path, or a name in share/pmech_ros/config)"),
    "namespace": ("", "namespace of the cell (several cells share a domain)"),
    "timing": ("lockstep", "lockstep (deterministic) or realtime (wall clock, 1 kHz)"),
    "out": ("out/launch", "folder for the bag and the plant's statistics"),
    "set": ("", "parameter overrides KEY=VALUE, space separated (as pmech --set)"),
    "processes": ("composed", "composed (the loop's nodes in one process) or separate"),
    "driver": ("sim", "sim (plant_node), topic (a drive driver node stands in for it), or "
               "in-process drives: canopen, a registered name, pkg.module:Class"),
    "driver_node": ("drive_driver", "driver:=topic: the driver's node name"),
    "loop_cpus": ("auto", "CPUs of the loop's process(es) (taskset -c list; the others get "
                  "the rest); none or auto: not pinned (pmech run pins a FIFO loop)"),
    "markers": ("false", "true: also the RViz markers node (visualization_msgs)"),
    "job_queue": ("false", "true: the job queue (job_queue_node) instead of one run; each "
                  "submitted job brings the cell up"),
}


def _flag(name, text):
    if text not in ("true", "false"):
        raise ValueError(f"launch argument {name}:={text}: expected true or false")
    return text == "true"


def nodes(context, *args, **kwargs):
    from pathlib import Path

    from pmech_ros.cli.cell_spec import LOOP, MANAGED, cell, find_config, joint_state_listeners
    from pmech_ros.core import params as P
    from pmech_ros.rt.affinity import cpu_list, placement

    def arg(name):
        return LaunchConfiguration(name).perform(context)
    config = find_config(arg("config"))
    sets = arg("set").split()
    if _flag("job_queue", arg("job_queue")):  # the queue brings a cell up for each job
        queue = ["--config", str(config), *(a for item in sets for a in ("--set", item)),
                 "--mode", arg("timing"), "--out", str(Path(arg("out")).resolve()),
                 *(["--namespace", arg("namespace")] if arg("namespace") else [])]
        return [Node(package="pmech_ros", executable="job_queue_node", output="screen",
                     arguments=queue)]
    from pmech_ros.drivers.registry import TOPIC_ALIASES, is_hardware_spec
    # drives in the loop's thread: one process, no nodes
    if arg("driver") != "sim" and is_hardware_spec(arg("driver")):
        return [ExecuteProcess(output="screen", cmd=[
            "pmech", "run", "--config", str(config), "--driver", arg("driver"), "--out",
            str(Path(arg("out")).resolve()), "--force", "--quiet",
            *(a for item in sets for a in ("--set", item))])]
    params = P.override(P.load_file(config), **{"simulation.timing": arg("timing")})
    out = Path(arg("out")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    actions, managed = [], {}
    layout = arg("processes")
    external = arg("driver") in TOPIC_ALIASES
    specs = cell(config, params, out, sets, arg("namespace"), layout=layout,
                 driver=arg("driver"))
    # as pmech run places them (pmech_ros/rt/affinity.py), with taskset as each one's prefix
    where = placement(arg("loop_cpus"), False)  # (auto pins a FIFO loop: none here)

    def on(nodes):
        return {} if where is None else {"prefix": f"taskset -c {cpu_list(where.of(nodes, LOOP))}"}
    for spec in specs:
        if spec.nodes:  # a container of several nodes (nodes/loop_container.py)
            node = Node(package="pmech_ros", executable=spec.executable, output="screen",
                        arguments=list(spec.arguments), ros_arguments=list(spec.ros_args),
                        **on(spec.holds))
        elif spec.executable in MANAGED:
            node = LifecycleNode(package="pmech_ros", executable=spec.executable,
                                 name=spec.executable, namespace=arg("namespace"),
                                 output="screen", ros_arguments=list(spec.ros_args),
                                 **on(spec.holds))
            managed[spec.executable] = node
        else:
            node = Node(package="pmech_ros", executable=spec.executable, output="screen",
                        ros_arguments=list(spec.ros_args), **on(spec.holds))
        actions.append(node)
    if _flag("markers", arg("markers")):
        from pmech_ros.cli.cell_spec import common_ros_args
        actions.append(Node(package="pmech_ros", executable="markers_node", output="screen",
                            ros_arguments=common_ros_args(config, params, sets,
                                                          arg("namespace"))))
    if layout == "composed" or external:
        listeners = joint_state_listeners(spec.holds for spec in specs)
        driver = ["--driver", arg("driver_node"), "--listeners", str(listeners)] \
            if external else []
        return actions + [Node(package="pmech_ros", executable="lifecycle_manager",
                               output="screen", **on(()), arguments=[
                                   "--namespace", arg("namespace"),
                                   "--rate", repr(float(params.simulation.rate_hz)), *driver])]
    return actions + bring_up([managed[name] for name in MANAGED])


def change(node, transition_id):
    return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                       transition_id=transition_id))


def bring_up(order):
    """configure, activate each lifecycle node in turn: the next one's configure waits for the
    previous one to be active. Only the first configure and activate chain on: a later
    deactivate (the controlled stop: deactivating -> inactive) must not re-activate."""
    out = [change(order[0], Transition.TRANSITION_CONFIGURE)]
    for i, node in enumerate(order):
        out.append(RegisterEventHandler(OnStateTransition(
            target_lifecycle_node=node, start_state="configuring", goal_state="inactive",
            entities=[change(node, Transition.TRANSITION_ACTIVATE)])))
        if i + 1 < len(order):
            out.append(RegisterEventHandler(OnStateTransition(
                target_lifecycle_node=node, start_state="activating", goal_state="active",
                entities=[change(order[i + 1], Transition.TRANSITION_CONFIGURE)])))
    return out


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in ARGUMENTS.items()] + [OpaqueFunction(function=nodes)])
