"""supervisor_node: decides which drives act (handover / main_only / redundant) and publishes
the drive commands that the plant, or the real drive driver, applies.

Publishes ``drive_command`` (JointState efforts for q1, q2, phi1, phi2, already within the
torque limits), ``supervisor/state`` every step (authority, blend, conditioning) and
``/diagnostics`` twice a second (authority, torque margins, det A, counters, loop timing).

Safety: if torque requests go stale (``supervisor.watchdog_s`` in realtime; in lockstep when
the controller has left the ROS graph, since a slow lockstep peer moves nothing) or a second
publisher appears on ``drive_command``, the supervisor enters the safe state FAULT: it
subscribes to ``joint_states`` (from then on) and commands zero torque (torque-free drives,
never a held torque) for every joint state the plant sends, and stays there until an
explicit re-arm (``rearm``, std_msgs/Empty) arrives while requests are fresh again; then
torque comes back ramped at ``supervisor.max_switch_step_nm`` per step. Outside FAULT it
reads only the requests (they carry the measurement they were computed for).
"""

from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty

from ..core import simulation as sim
from ..core import trajectory as traj
from ..core.control import Measured, Requests
from ..core.supervisor import AUX, FAULT, Command, Supervisor
from ..core.simulation import ns_of_step, step_of_ns
from . import cdr
from .cdr import JointStateData
from .common import (ERROR, JOB_QOS, JOINTS, LOOP_QOS, OK,
                     REQUEST_NAMES, WARN, BadMessage, PmechNode, read_joints, peer_gone,
                     run_node, stale_after)


class SupervisorNode(PmechNode):
    def __init__(self, **kw: Any):
        super().__init__("supervisor_node", **kw)
        self.core = Supervisor(self.params)
        self.model = self.core.model
        self.position = (0.0, 0.0)
        self.last_k = -1
        self.last_msgs: tuple[bytes, bytes] | None = None
        self.last_cmd: Command | None = None
        self.step_times: list[float] = []
        self.stale_s = stale_after(self.params)
        self.fault: str | None = None
        self.rearm_scale = 1.0  # after a re-arm, torque returns ramped
        self.faults: list[dict[str, Any]] = []
        self.last_request_wall: float | None = None
        # the run's last step, as the plant counts it: requests that end there end the run,
        # they are not stale (the plant drains 0.2 s before it exits, beyond the watchdog)
        self.final_step, _ = sim.steps_for(self.params, traj.from_params(self.params))
        self.run_complete = False
        self.last_state_wall: float | None = None
        self.state_sub: Any = None  # joint_states, from the first FAULT on
        self.pub = self.create_publisher(JointState, "drive_command", LOOP_QOS)
        self.state_pub = self.create_publisher(DiagnosticArray, "supervisor/state", LOOP_QOS)
        self.request_topic = self.subscribe_joints("torque_request", self.on_request).topic_name
        self.state_topic = self.resolve_topic_name("joint_states")
        self.create_subscription(Empty, "rearm", self.on_rearm, JOB_QOS)
        self.create_timer(0.005, self.watchdog)
        self.create_timer(0.5, self.diagnose)
        self.get_logger().info(f"strategy {self.core.strategy}, main limit {self.core.limit} N m")

    def on_params(self, params: dict[str, Any]) -> None:
        self.core.configure(params)

    # -- safety ----------------------------------------------------------------------------
    def enter_fault(self, reason: str) -> None:
        if self.fault is None:
            self.fault = reason
            self.faults.append({"t_wall": time.time(), "step": self.last_k, "reason": reason})
            self.get_logger().error(f"FAULT: {reason}: drives torque-free until re-armed")
            # the controller may be gone: the plant's states, stamps only (raw), each get a
            # zero command. Subscribed from the first FAULT on (kept after a re-arm: removing
            # an entity from a spinning executor is not worth the risk); before, not at all:
            # a delivery per step costs ~60 us of CPU, and the request carries the measurement
            if self.state_sub is None:
                self.state_sub = self.create_subscription(JointState, "joint_states",
                                                          self.on_state, self.loop_sub_qos, raw=True)
            self.publish_diagnostics(ERROR, f"FAULT: {reason}", {"step": self.last_k})

    def watchdog(self) -> None:
        now = time.monotonic()
        if self.count_publishers(self.pub.topic_name) > 1:
            self.enter_fault("a second publisher on drive_command")
        # not latched: a drive driver that goes on past the run's end is watched again
        if self.fault is None and self.final_step - 1 <= self.last_k <= self.final_step:
            if not self.run_complete:
                self.run_complete = True
                self.get_logger().info(f"run complete at step {self.last_k}: requests end "
                                       "with the run (simulation.duration_s), not a fault")
            return
        # requests stale while the plant is in the graph: the controller is gone (if the
        # plant has left too, there is nothing to command; diagnostics say so)
        plant_alive = self.count_publishers(self.state_topic) > 0
        if (self.last_request_wall is not None and self.fault is None and plant_alive
                and peer_gone(self, self.request_topic, self.params,
                              now - self.last_request_wall)):
            self.enter_fault(f"torque requests stale for {(now - self.last_request_wall) * 1e3:.0f}"
                             " ms (controller gone?)")

    def on_rearm(self, msg: Empty) -> None:
        now = time.monotonic()
        fresh = self.last_request_wall is not None and now - self.last_request_wall < self.stale_s
        if self.fault is None:
            return
        if not fresh or self.count_publishers(self.pub.topic_name) > 1:
            self.get_logger().warn(f"re-arm refused: {'requests not fresh' if not fresh else 'second publisher on drive_command'}")
            return
        self.get_logger().info(f"re-armed after FAULT ({self.fault})")
        self.fault = None
        self.rearm_scale = 0.0

    def on_state(self, data: bytes) -> None:
        stamp = cdr.stamp_ns(data)
        if stamp is None:
            self.reject("joint_states", f"message of {len(data)} bytes has no header")
            return
        self.last_state_wall = time.monotonic()
        if self.fault is not None:
            k = step_of_ns(stamp, self.rate_hz)
            self.pub.publish(cdr.encode(ns_of_step(k, self.rate_hz), JOINTS, (), (),
                                        (0.0, 0.0, 0.0, 0.0)))
            self.state_pub.publish(self.state_msg(k, FAULT, 0.0, 0.0, 0.0))

    # -- the loop --------------------------------------------------------------------------
    def on_request(self, msg: JointStateData) -> None:
        try:
            f = read_joints(msg, REQUEST_NAMES, ("position", "velocity", "effort"))
        except BadMessage as e:
            self.reject("torque_request", str(e))
            return
        k = step_of_ns(msg.stamp_ns, self.rate_hz)
        if k == self.last_k and self.last_msgs is not None and self.fault is None:
            out, state = self.last_msgs  # a repeat (start-up heartbeat): same answer
            self.pub.publish(out)
            self.state_pub.publish(state)
            return
        if k < self.last_k:
            self.reject("torque_request", f"stamp of step {k} is older than step {self.last_k}")
            return
        if self.too_far_ahead(k, self.last_k, self.last_request_wall):
            self.reject("torque_request", f"stamp of step {k} is far ahead of step {self.last_k}")
            return
        self.last_request_wall = time.monotonic()
        if self.fault is not None:
            self.last_k = k
            return  # FAULT: zero torque goes out per joint state until re-armed
        e, p, v = f["effort"], f["position"], f["velocity"]
        flags = msg.frame_id.split(",")
        req = Requests(k * self.dt, (e[0], e[1]), (e[2], e[3]), (e[4], e[5]),
                       "main_singular" not in flags, "aux_singular" not in flags)
        meas = Measured(k * self.dt, (p[0], p[1]), (v[0], v[1]), (p[2], p[3]), (v[2], v[3]),
                        (p[4], p[5]), (v[4], v[5]))
        self.step(k, req, meas)

    def step(self, k: int, req: Requests, meas: Measured) -> None:
        t0 = time.perf_counter()
        n_events = len(self.core.events)
        cmd = self.core.step(req, meas)
        torques = (*cmd.main, *cmd.aux)
        if self.rearm_scale < 1.0:  # bumpless return from FAULT
            size = max(max(abs(x) for x in torques), 1e-9)
            self.rearm_scale = min(1.0, self.rearm_scale + self.core.max_step / size)
            torques = tuple(self.rearm_scale * x for x in torques)
        self.position = meas.x
        out = cdr.encode(ns_of_step(k, self.rate_hz), JOINTS, (), (), torques)
        self.pub.publish(out)
        # every step, so the record has the authority of each step as surely as its torques
        # (on change only, a state lost in transport came back only at the writer's next
        # reliability heartbeat, 3 s, after a short run had ended)
        state = self.state_msg(k, cmd.authority, cmd.blend, cmd.main_sigma, cmd.aux_sigma)
        self.state_pub.publish(state)
        self.last_msgs = (out, state)
        self.last_k, self.last_cmd = k, cmd
        for ev in self.core.events[n_events:]:
            self.get_logger().info(f"t = {ev.t:.3f} s: authority {ev.source} -> {ev.target} "
                                   f"({ev.reason}); torques {[round(x, 3) for x in ev.torque_before]}"
                                   f" -> {[round(x, 3) for x in ev.torque_after]}")
        self.step_times.append(time.perf_counter() - t0)

    def state_msg(self, k: int, authority: str, blend: float, main_sigma: float,
                  aux_sigma: float) -> bytes:
        level = ERROR if authority == FAULT else (WARN if authority == AUX else OK)
        return cdr.encode_status(ns_of_step(k, self.rate_hz), level, "authority", authority,
                                 "pmech_ros", (("blend", repr(blend)),
                                               ("main_sigma", repr(main_sigma)),
                                               ("aux_sigma", repr(aux_sigma))))

    def diagnose(self) -> None:
        cmd = self.last_cmd
        now = time.monotonic()
        values: dict[str, Any] = {"step": self.last_k, "strategy": self.core.strategy,
                                  "fault": self.fault or "none", "faults": len(self.faults)}
        if self.last_request_wall is not None:
            values["request age ms"] = (now - self.last_request_wall) * 1e3
        if self.fault is not None and self.last_state_wall is not None:
            age = now - self.last_state_wall
            values["joint_states age ms"] = age * 1e3
            if age > self.stale_s:
                values["plant"] = "stale (plant or drive driver gone?)"
        elif self.count_publishers(self.state_topic) == 0:
            values["plant"] = "gone (no joint_states publisher)"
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
        level = ERROR if self.fault else (WARN if "plant" in values else OK)
        self.publish_diagnostics(level, f"FAULT: {self.fault}" if self.fault else
                                 (cmd.authority if cmd else "waiting"), values)


def main() -> int:
    return run_node(SupervisorNode)


if __name__ == "__main__":
    raise SystemExit(main())
