"""The topic contract of the cell: names (relative to the cell's namespace), types, QoS, who
publishes and who subscribes. ``msg_docs/topics.yaml`` is this table (``as_yaml``); a test
checks both the file and the running nodes' real publishers and subscriptions against it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

QosName = Literal["loop", "view", "job"]

FRAME = "pmech_base"  # the mechanism frame: output_point and markers are in it


@dataclass(frozen=True)
class Topic:
    """One topic of the contract.

    qos: "loop" = reliable, keep last 1000, transient local publishers; subscribers keep last
    100, volatile, reliable in lockstep and best effort in realtime; "view" = reliable, keep
    last 10, volatile; "job" = reliable, keep last 5, transient local (nodes/qos.py,
    msg_docs/README.md); the recorder keeps all.
    """

    type: str
    qos: QosName
    publishers: tuple[str, ...]
    subscribers: tuple[str, ...]
    root_name: str | None = None  # its name in a cell at the root namespace, if not /<name>
    recorded: bool = True
    per_step: bool = False  # published once per loop step, stamped with the step
    covers_steps: bool = False  # each message holds steps k0.. (stamp k0, one point a step)
    # published every few steps, at a fixed stride, stamped with its step (/clock)
    every_few_steps: bool = False
    # the simulated plant's only: a drive driver that stands in for plant_node need not
    # publish it (the recorder waits for it only while it has a publisher)
    sim_only: bool = False
    # what a drive driver in plant_node's place does with it, and at which QoS
    drive_driver: str = ""

    def as_yaml(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.type, "qos": self.qos,
                               "publishers": list(self.publishers),
                               "subscribers": list(self.subscribers)}
        if self.root_name is not None:
            out["root_name"] = self.root_name
        if not self.recorded:
            out["recorded"] = False
        if self.sim_only:
            out["sim_only"] = True
        if self.drive_driver:
            out["drive_driver"] = self.drive_driver
        return out


TOPICS: dict[str, Topic] = {
    # (joint_states: and the supervisor while in FAULT: it answers each with zero torque)
    "joint_states": Topic("sensor_msgs/msg/JointState", "loop", ("plant_node",),
                          ("trajectory_node", "controller_node"), per_step=True,
                          drive_driver="publishes (reliable, transient local, keep last "
                          "1000); the cell's loop process takes it best effort, newest only"),
    # the reference streamed ahead (one point per step); ``reference`` takes one step per
    # message from a generator that sends per step (the project's trajectory node does not)
    "reference_horizon": Topic("trajectory_msgs/msg/JointTrajectory", "loop",
                               ("trajectory_node",), ("controller_node",), covers_steps=True),
    "reference": Topic("sensor_msgs/msg/JointState", "loop", (), ("controller_node",)),
    "torque_request": Topic("sensor_msgs/msg/JointState", "loop", ("controller_node",),
                            ("supervisor_node",), per_step=True),
    "drive_command": Topic("sensor_msgs/msg/JointState", "loop", ("supervisor_node",),
                           ("plant_node",), per_step=True,
                           drive_driver="subscribes best effort, keep last 1 (the newest "
                           "command: a late one is held, an old one never applied)"),
    "supervisor/state": Topic("diagnostic_msgs/msg/DiagnosticArray", "loop",
                              ("supervisor_node",), (), per_step=True),
    # the true point: only a simulation knows it (a drive driver's cell is summarised from
    # the point the controller estimates from the encoders, in torque_request)
    "output_point": Topic("geometry_msgs/msg/PointStamped", "loop", ("plant_node",), (),
                          per_step=True, sim_only=True),
    # a job's beam (trajectory.kind job): one per step, with the drive command; the laser
    # source's driver subscribes (msg_docs/README.md)
    "laser": Topic("sensor_msgs/msg/JointState", "loop", ("supervisor_node",), ()),
    "markers": Topic("visualization_msgs/msg/MarkerArray", "view", ("plant_node",), ()),
    "clock": Topic("rosgraph_msgs/msg/Clock", "loop", ("plant_node",), (),
                   root_name="/clock", sim_only=True, every_few_steps=True),
    "path": Topic("std_msgs/msg/String", "job", (), ("trajectory_node",)),
    "path_status": Topic("std_msgs/msg/String", "job", ("trajectory_node",), ()),
    "rearm": Topic("std_msgs/msg/Empty", "job", (), ("supervisor_node", "plant_node"),
                   drive_driver="subscribes (job QoS), as plant_node"),
    # the recorder's own chatter is not recorded: replayed, it would tell a live plant that a
    # recorder is ready or ahead
    "recorder/ready": Topic("std_msgs/msg/Bool", "job", ("recorder_node",), ("plant_node",),
                            recorded=False),
    "recorder/progress": Topic("std_msgs/msg/Int64", "view", ("recorder_node",),
                               ("plant_node",), recorded=False),
    # rcl's lifecycle state machine (the managed nodes): recorded, so a bag says when the
    # cell was armed and when it was stopped
    "supervisor_node/transition_event": Topic("lifecycle_msgs/msg/TransitionEvent", "view",
                                              ("supervisor_node",), ()),
    "plant_node/transition_event": Topic("lifecycle_msgs/msg/TransitionEvent", "view",
                                         ("plant_node",), ()),
    # each stop's typed record (interfaces/layouts.StopReport), when it begins and at rest:
    # what summary.json's stop and result are made of (nothing reads diagnostic text back)
    "stops": Topic("diagnostic_msgs/msg/DiagnosticArray", "job",
                   ("controller_node", "supervisor_node", "plant_node"), (),
                   drive_driver="publishes its drives' own quick stop the same way (optional; "
                   "the cell's summary then names it)"),
    "/diagnostics": Topic("diagnostic_msgs/msg/DiagnosticArray", "view",
                          ("trajectory_node", "controller_node", "supervisor_node",
                           "plant_node"), ()),
}


# lifecycle (managed) nodes, in activation order (the supervisor arms before the plant starts):
# they offer the standard ~/change_state, ~/get_state services and ~/transition_event
MANAGED_NODES = ("supervisor_node", "plant_node")
# what stands in for plant_node in a real cell (pmech_ros/drivers/): publishes joint_states,
# applies drive_command, takes rearm, as plant_node does; the template's node name
DRIVE_DRIVER = "drive_driver"


# published once per loop step, stamped with the step: the recorder's progress is the newest
# step up to which it has every step of every one of these
PER_STEP = tuple(name for name, t in TOPICS.items() if t.per_step)
# the steps these cover count too, while they have a publisher (the reference horizon: a
# run's last steps are in its last messages, which the record must not end without)
COVERING = tuple(name for name, t in TOPICS.items() if t.covers_steps)
# ... and these the steps up to their next message's (a lost /clock near the end is repaired
# only at the writer's next reliability heartbeat, 3 s later: the record must wait for it)
EVERY_FEW_STEPS = tuple(name for name, t in TOPICS.items() if t.every_few_steps)
SIM_ONLY = tuple(name for name, t in TOPICS.items() if t.sim_only)


def as_yaml() -> dict[str, dict[str, Any]]:
    """The ``topics:`` map of msg_docs/topics.yaml."""
    return {name: t.as_yaml() for name, t in TOPICS.items()}


def resolved(namespace: str) -> dict[str, Topic]:
    """Absolute topic names of a cell in ``namespace`` ('' or '/': the root)."""
    return {full_name(namespace, name): info for name, info in TOPICS.items()}


def namespace_prefix(namespace: str) -> str:
    """'' for the root namespace, else '/ns' (no trailing slash)."""
    return "/" + namespace.strip("/") if namespace.strip("/") else ""


def full_name(namespace: str, name: str) -> str:
    """Absolute name of contract topic ``name`` in a cell in ``namespace``."""
    if name.startswith("/"):
        return name
    ns = namespace_prefix(namespace)
    root_name = TOPICS[name].root_name if name in TOPICS else None
    if not ns and root_name is not None:
        return root_name
    return f"{ns}/{name}"
