"""markers_node: the linkage as visualization_msgs/MarkerArray from any ``joint_states``
(a live drive driver's, or a replayed bag's), for RViz and Foxglove.

The output point is solved from the encoders of both drive sets (``core.scalar``), which is
unambiguous through the main drives' type II; at most ``rate_hz`` marker arrays a second.
"""

from __future__ import annotations

import time
from typing import Any

from visualization_msgs.msg import MarkerArray

from ..core.kinematics import Geometry
from ..core.params import MarkersNodeParams
from ..core.scalar import Model
from ..interfaces.cdr import JointStateData
from ..interfaces.layouts import BadMessage, JointStates
from .common import PmechNode, run_node, stamp_of
from .qos import LOOP_SUB_QOS, VIEW_QOS
from .visual import linkage_markers


class MarkersNode(PmechNode):
    def __init__(self, **kw: Any):
        super().__init__("markers_node", **kw)
        assert isinstance(self.node_params, MarkersNodeParams)
        self.model = Model(self.params)
        self.geom = Geometry.from_params(self.params)
        self.period = 1.0 / self.node_params.rate_hz
        self.last = 0.0
        self.previous = tuple(0.5 * (a + b) for a, b in zip(self.params.geometry.base_left,
                                                            self.params.geometry.base_right,
                                                            strict=True))
        self.pub = self.create_publisher(MarkerArray, "markers", VIEW_QOS)
        self.subscribe_joints("joint_states", self.on_state, LOOP_SUB_QOS)

    def on_state(self, msg: JointStateData) -> None:
        now = time.monotonic()
        if now - self.last < self.period:
            return
        try:
            js = JointStates.decode(msg, self.rate_hz)
            x = self.model.estimate_point(*self.model.true_angles(js.q), *js.phi,
                                          *self.previous)
        except (BadMessage, ValueError) as e:
            self.reject("joint_states", str(e))
            return
        self.previous, self.last = x, now
        self.pub.publish(linkage_markers(self.geom, js.q, x, stamp_of(msg.stamp_ns)))


def main() -> int:
    return run_node(MarkersNode)


if __name__ == "__main__":
    raise SystemExit(main())
