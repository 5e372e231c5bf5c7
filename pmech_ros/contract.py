"""The topic contract of the cell: names (relative to the cell's namespace), types, QoS, who
publishes and who subscribes. ``msg_docs/topics.yaml`` is this table; a test checks both the
file and the running nodes' real publishers and subscriptions against it."""

from __future__ import annotations

from typing import Any

# qos: "loop" = reliable, keep last 1000, transient local publishers; subscribers keep last
# 100, volatile, reliable in lockstep and best effort in realtime; "view" = reliable, keep
# last 10, volatile; "job" = reliable, keep last 5, transient local (nodes/common.py,
# msg_docs/README.md); the recorder keeps all
TOPICS: dict[str, dict[str, Any]] = {
    "joint_states": {"type": "sensor_msgs/msg/JointState", "qos": "loop",
                     "publishers": ["plant_node"],
                     # (and the supervisor while in FAULT: it answers each with zero torque)
                     "subscribers": ["trajectory_node", "controller_node"]},
    "reference": {"type": "sensor_msgs/msg/JointState", "qos": "loop",
                  "publishers": ["trajectory_node"], "subscribers": ["controller_node"]},
    "torque_request": {"type": "sensor_msgs/msg/JointState", "qos": "loop",
                       "publishers": ["controller_node"], "subscribers": ["supervisor_node"]},
    "drive_command": {"type": "sensor_msgs/msg/JointState", "qos": "loop",
                      "publishers": ["supervisor_node"], "subscribers": ["plant_node"]},
    "supervisor/state": {"type": "diagnostic_msgs/msg/DiagnosticArray", "qos": "loop",
                         "publishers": ["supervisor_node"], "subscribers": []},
    "output_point": {"type": "geometry_msgs/msg/PointStamped", "qos": "loop",
                     "publishers": ["plant_node"], "subscribers": []},
    "markers": {"type": "visualization_msgs/msg/MarkerArray", "qos": "view",
                "publishers": ["plant_node"], "subscribers": []},
    "clock": {"type": "rosgraph_msgs/msg/Clock", "qos": "loop", "publishers": ["plant_node"],
              "subscribers": [], "root_name": "/clock"},
    "path": {"type": "std_msgs/msg/String", "qos": "job", "publishers": [],
             "subscribers": ["trajectory_node"]},
    "path_status": {"type": "std_msgs/msg/String", "qos": "job",
                    "publishers": ["trajectory_node"], "subscribers": []},
    "rearm": {"type": "std_msgs/msg/Empty", "qos": "job", "publishers": [],
              "subscribers": ["supervisor_node", "plant_node"]},
    # the recorder's own chatter is not recorded: replayed, it would tell a live plant that a
    # recorder is ready or ahead
    "recorder/ready": {"type": "std_msgs/msg/Bool", "qos": "job", "publishers": ["recorder_node"],
                       "subscribers": ["plant_node"], "recorded": False},
    "recorder/progress": {"type": "std_msgs/msg/Int64", "qos": "view",
                          "publishers": ["recorder_node"], "subscribers": ["plant_node"],
                          "recorded": False},
    "/diagnostics": {"type": "diagnostic_msgs/msg/DiagnosticArray", "qos": "view",
                     "publishers": ["trajectory_node", "controller_node", "supervisor_node",
                                    "plant_node"], "subscribers": []},
}


# published once per loop step, stamped with the step: the recorder's progress is the newest
# step up to which it has every step of every one of these
PER_STEP = ("joint_states", "reference", "torque_request", "drive_command", "output_point",
            "supervisor/state")


def resolved(namespace: str) -> dict[str, dict[str, Any]]:
    """Absolute topic names of a cell in ``namespace`` ('' or '/': the root)."""
    return {full_name(namespace, name): info for name, info in TOPICS.items()}


def full_name(namespace: str, name: str) -> str:
    """Absolute name of contract topic ``name`` in a cell in ``namespace``."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    if name.startswith("/"):
        return name
    if not ns and "root_name" in TOPICS[name]:
        return TOPICS[name]["root_name"]
    return f"{ns}/{name}"
