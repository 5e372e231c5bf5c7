"""markers_node: the linkage as visualization_msgs/MarkerArray from any ``joint_states``
(a live drive driver's, or a replayed bag's), for RViz and Foxglove.

The output point is solved from the encoders of both drive sets (``core.scalar``), which is
unambiguous through the main drives' type II; at most ``rate_hz`` marker arrays a second.
"""

from __future__ import annotations

import time
from typing import Any

from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray

from ..core.kinematics import Geometry
from ..core.scalar import Model
from .common import JOINTS, LOOP_SUB_QOS, VIEW_QOS, BadMessage, PmechNode, read_joints, run_node
from .plant_node import linkage_markers


class MarkersNode(PmechNode):
    def __init__(self, **kw: Any):
        super().__init__("markers_node", extra=(("rate_hz", 30.0, "marker arrays per second"),),
                         **kw)
        self.model = Model(self.params)
        self.geom = Geometry.from_params(self.params)
        self.period = 1.0 / float(self.get_parameter("rate_hz").value)
        self.last = 0.0
        self.previous = tuple(0.5 * (a + b) for a, b in zip(self.params["geometry.base_left"],
                                                            self.params["geometry.base_right"]))
        self.pub = self.create_publisher(MarkerArray, "markers", VIEW_QOS)
        self.create_subscription(JointState, "joint_states", self.on_state, LOOP_SUB_QOS)

    def on_state(self, msg: JointState) -> None:
        now = time.monotonic()
        if now - self.last < self.period:
            return
        try:
            p = read_joints(msg, JOINTS, ("position",))["position"]
            x = self.model.estimate_point(p[0], p[1], p[2], p[3], *self.previous)
        except (BadMessage, ValueError) as e:
            self.reject("joint_states", str(e))
            return
        self.previous, self.last = x, now
        self.pub.publish(linkage_markers(self.geom, (p[0], p[1]), x, msg.header.stamp))


def main() -> int:
    return run_node(MarkersNode)


if __name__ == "__main__":
    raise SystemExit(main())
