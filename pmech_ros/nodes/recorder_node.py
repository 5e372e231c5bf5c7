"""recorder_node: records every pmech topic, ``clock`` and ``/diagnostics`` to a bag directory.

Messages are taken raw (serialized CDR) from the subscription and written as they are. A topic
is registered in the bag at its first message, with the offered QoS and type hash of its
publishers from the ROS graph, as rosbag2 does. The open chunk is flushed every 0.1 s, so a
SIGKILL loses at most that; SIGINT/SIGTERM drain what is in flight and finalise the bag.
"""

from __future__ import annotations

import json
import time
from typing import Any

from std_msgs.msg import Bool

from ..bag.writer import BagWriter, qos_dicts
from ..contract import resolved
from .common import JOB_QOS, LOOP_QOS, VIEW_QOS, PmechNode, message_class, run_node

# the recorder asks loop publishers for their transient-local history
QOS = {"loop": LOOP_QOS, "view": VIEW_QOS, "job": JOB_QOS}


class RecorderNode(PmechNode):
    def __init__(self, **kw: Any):
        super().__init__("recorder_node", extra=(
            ("output", "bag", "bag directory to create"),
            ("flush_period_s", 0.1, "chunk flush period: bounds what a crash can lose")), **kw)
        self.bag = BagWriter(self.get_parameter("output").value)
        self.received = 0
        self.topics = resolved(self.get_namespace())
        for name, info in self.topics.items():
            msgtype = message_class(info["type"])
            self.create_subscription(msgtype, name, self._callback(name, info["type"]),
                                     QOS[info["qos"]], raw=True)
        self.create_timer(float(self.get_parameter("flush_period_s").value), self.bag.flush)
        # tell the plant when every loop topic has a publisher in the graph (with the
        # publishers' transient-local history, nothing of step 0 on is then missed)
        self.loop_topics = [n for n, i in self.topics.items()
                            if i["qos"] == "loop" and i["publishers"]]
        self.ready_pub = self.create_publisher(Bool, "recorder/ready", JOB_QOS)
        self.ready_timer = self.create_timer(0.02, self.check_ready)
        self.get_logger().info(f"recording {len(self.topics)} topics to {self.bag.directory}")

    def check_ready(self) -> None:
        if all(self.count_publishers(t) >= 1 for t in self.loop_topics):
            self.ready_pub.publish(Bool(data=True))
            self.ready_timer.cancel()

    def _callback(self, name: str, msgtype: str) -> Any:
        def on_message(data: bytes) -> None:
            if name not in self.bag.topics:
                infos = self.get_publishers_info_by_topic(name)
                self.bag.add_topic(name, msgtype, qos_dicts([i.qos_profile for i in infos]),
                                   str(infos[0].topic_type_hash) if infos else "")
            self.bag.write(name, data, time.time_ns())
            self.received += 1
        return on_message

    def finish(self) -> None:
        # the run's parameters travel with the bag: plots and summaries need rate and geometry
        self.bag.close({"pmech_params": json.dumps(self.params)})
        self.get_logger().info(f"bag closed: {self.received} messages in {self.bag.directory}")


def main() -> int:
    return run_node(RecorderNode, drain_s=0.3)


if __name__ == "__main__":
    raise SystemExit(main())
