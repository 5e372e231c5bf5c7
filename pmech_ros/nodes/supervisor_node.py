"""supervisor_node: decides which drives act (handover / main_only / redundant) and publishes
the drive commands that the plant, or the real drive driver, applies.

Publishes ``drive_command`` (JointState efforts for q1, q2, phi1, phi2, already within the
torque limits), ``supervisor/state`` per step (authority, blend, conditioning) and
``/diagnostics`` twice a second (authority, torque margins, det A, counters, loop timing).
"""

from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from ..core.control import Measured, Requests
from ..core.supervisor import AUX, Supervisor
from .common import (LOOP_SUB_QOS, JOINTS, LOOP_QOS, REQUEST_NAMES, WARN, BadMessage, PmechNode, OK,
                     joint_state, read_joints, run_node, stamp_for_step, step_of)


class SupervisorNode(PmechNode):
    def __init__(self, **kw: Any):
        super().__init__("supervisor_node", **kw)
        self.core = Supervisor(self.params)
        self.model = self.core.model
        self.position = (0.0, 0.0)
        self.last_k = -1
        self.last_msgs: tuple[JointState, DiagnosticArray | None] | None = None
        self.last_state_key: tuple[str, float] | None = None
        self.last_cmd: Any = None
        self.step_times: list[float] = []
        self.pub = self.create_publisher(JointState, "drive_command", LOOP_QOS)
        self.state_pub = self.create_publisher(DiagnosticArray, "supervisor/state", LOOP_QOS)
        self.create_subscription(JointState, "torque_request", self.on_request, LOOP_SUB_QOS)
        self.create_timer(0.5, self.diagnose)
        self.get_logger().info(f"strategy {self.core.strategy}, main limit {self.core.limit} N m")

    def on_params(self, params: dict[str, Any]) -> None:
        self.core.configure(params)

    def on_request(self, msg: JointState) -> None:
        try:
            f = read_joints(msg, REQUEST_NAMES, ("position", "velocity", "effort"))
        except BadMessage as e:
            self.reject("torque_request", str(e))
            return
        k = step_of(msg.header.stamp, self.rate_hz)
        if k == self.last_k and self.last_msgs is not None:
            out, state = self.last_msgs  # a repeat (start-up heartbeat): same answer
            self.pub.publish(out)
            if state is not None:
                self.state_pub.publish(state)
            return
        if k < self.last_k:
            self.reject("torque_request", f"stamp of step {k} is older than step {self.last_k}")
            return
        e, p, v = f["effort"], f["position"], f["velocity"]
        flags = msg.header.frame_id.split(",")
        req = Requests(k * self.dt, (e[0], e[1]), (e[2], e[3]), (e[4], e[5]),
                       "main_singular" not in flags, "aux_singular" not in flags)
        meas = Measured(k * self.dt, (p[0], p[1]), (v[0], v[1]), (p[2], p[3]), (v[2], v[3]),
                        (p[4], p[5]), (v[4], v[5]))
        self.step(k, req, meas)

    def step(self, k: int, req: Requests, meas: Measured) -> None:
        t0 = time.perf_counter()
        n_events = len(self.core.events)
        cmd = self.core.step(req, meas)
        self.position = meas.x
        stamp = stamp_for_step(k, self.rate_hz)
        out = joint_state(JOINTS, stamp, (), (), (*cmd.main, *cmd.aux))
        self.pub.publish(out)
        state = None
        key = (cmd.authority, cmd.blend)
        if key != self.last_state_key:
            # on change only (a publish per step costs as much as the loop itself): the
            # authority of step k is that of the newest state stamped <= k
            state = self.state_msg(stamp, cmd)
            self.state_pub.publish(state)
            self.last_state_key = key
        self.last_msgs = (out, state)
        self.last_k, self.last_cmd = k, cmd
        for ev in self.core.events[n_events:]:
            self.get_logger().info(f"t = {ev.t:.3f} s: authority {ev.source} -> {ev.target} "
                                   f"({ev.reason}); torques {[round(x, 3) for x in ev.torque_before]}"
                                   f" -> {[round(x, 3) for x in ev.torque_after]}")
        self.step_times.append(time.perf_counter() - t0)

    @staticmethod
    def state_msg(stamp: Any, cmd: Any) -> DiagnosticArray:
        state = DiagnosticArray()
        state.header.stamp = stamp
        state.status = [DiagnosticStatus(
            level=bytes([WARN if cmd.authority == AUX else OK]), name="authority",
            message=cmd.authority, hardware_id="pmech_ros",
            values=[KeyValue(key="blend", value=repr(cmd.blend)),
                    KeyValue(key="main_sigma", value=repr(cmd.main_sigma)),
                    KeyValue(key="aux_sigma", value=repr(cmd.aux_sigma))])]
        return state

    def diagnose(self) -> None:
        cmd = self.last_cmd
        values: dict[str, Any] = {"step": self.last_k, "strategy": self.core.strategy}
        if cmd is not None:
            values.update({
                "authority": cmd.authority, "blend": cmd.blend,
                "main torque margin N m": self.core.limit - max(map(abs, cmd.main)),
                "aux torque margin N m": self.core.aux_limit - max(map(abs, cmd.aux)),
                "det A": self.model.det_a(*self.position),
                "main sigma": cmd.main_sigma, "aux sigma": cmd.aux_sigma,
                "authority changes": len(self.core.events)})
        if self.step_times:
            ts = sorted(self.step_times)
            values["step time p99 us"] = ts[int(0.99 * (len(ts) - 1))] * 1e6
            self.step_times.clear()
        self.publish_diagnostics(OK, cmd.authority if cmd else "waiting", values)


def main() -> int:
    return run_node(SupervisorNode)


if __name__ == "__main__":
    raise SystemExit(main())
