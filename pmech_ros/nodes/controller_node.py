"""controller_node: the computed-torque law; reference + joint states in, torque requests out.

The reference comes streamed ahead on ``reference_horizon`` (the trajectory node keeps
50-100 ms in hand here) or per step on ``reference``; both fill one buffer keyed on step.
Lockstep: the request of step k is computed when the reference and the joint state stamped
with step k have both arrived (keyed on header.stamp, never on the node clock). Realtime:
on each joint state, with step k's reference from the buffer; per step only, a late one is
stood in for by the newest at or before it (counted). A duplicate state (the plant's
start-up heartbeat) gets the same request again.

If the reference goes stale (trajectory node gone, or, streamed, the horizon ran dry: in
realtime, a state with no reference in hand), the controller stops in a controlled way:
from the last reference's position and velocity it brakes along the path at
``supervisor.stop_deceleration_m_s2`` until at rest, then holds there (core.trajectory.
BrakeLaw); no run-away, no extrapolation; diagnostics say so. A reference outside the
workspace, or whose joint values do not belong to its point, is rejected. Without joint
states it computes nothing (and reports the plant stale).

Loss of control: when |A - A_p| leaves ``supervisor.following_error_m`` (core/monitors.py),
every later request carries the ``lost_control`` flag (the supervisor then stops the
mechanism with every drive and obeys no request), and /diagnostics says ERROR
``STOP: following error ...`` with the figures.
"""

from __future__ import annotations

import math
import time
from typing import Any

from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ..core import simulation as sim
from ..core import trajectory as traj
from ..core import cell
from ..core.cell import REANCHOR_M, PathStop, StopRecord, record_of
from ..core.stop import REST_RATE, StopTrack
from ..core.control import Controller, Reference, measured_from_joints
from ..core.kinematics import UnreachableError
from ..core.monitors import FollowingErrorWindow
from ..core.params import Params
from ..interfaces.cdr import JointStateData
from ..interfaces.layouts import (ERROR, OK, WARN, BadMessage, JointStates, ReferenceHorizon,
                                  ReferenceSample, TorqueRequest)
from .common import PmechNode, peer_gone, run_node, stale_after
from .qos import LOOP_SUB_QOS, LOOP_SUB_QOS_NEWEST

MAX_PENDING = 200  # bounded buffers: a flood or a stuck peer cannot grow memory


class ControllerNode(PmechNode):
    def __init__(self, **kw: Any):
        super().__init__("controller_node", **kw)
        self.core = Controller(self.params)
        self.refs: dict[int, Reference] = {}
        self.unchecked: set[int] = set()  # streamed steps not yet checked (at their use)
        self.streamed = False  # a horizon has come: a missing step means it ran dry
        # room for two horizons (trajectory.horizon_s): a longer one would be cut short
        self.max_refs = max(MAX_PENDING, 2 * int(self.params.trajectory.horizon_s
                                                 * self.rate_hz) + 10)
        self.states: dict[int, JointStates] = {}
        self.previous_x: tuple[float, float] | None = None
        self.last_k = -1
        self.last_step_wall: float | None = None  # when last_k was computed
        self.last_msg: bytes | None = None
        self.missing_reference = 0
        self.holding: Reference | None = None
        self.aborted = False  # ~/stop: the job was stopped; references are no longer taken
        self.path_stop: PathStop | None = None  # from ``holding``
        self.path_track: tuple[str, StopTrack] | None = None  # its cause and figures
        self.last_ref: Reference | None = None
        self.stale_s = stale_after(self.params)
        self.last_ref_wall = self.last_state_wall = None
        self.state_wait: dict[int, float] = {}
        self.stand_ins: set[int] = set()  # realtime: steps run on an older step's reference
        # the job's last step: past it (a drive driver goes on; the supervisor then stops and
        # holds) the reference is no job's, and no following error is judged
        self.final_step, _ = sim.steps_for(self.params, traj.from_params(self.params))
        self.window = FollowingErrorWindow(float(self.params.supervisor.following_error_m),
                                           arm_steps=int(round(0.5 * self.rate_hz)))
        self.pub = self.loop_publisher(JointState, "torque_request")
        self.ref_topic = self.subscribe_joints("reference", self.on_reference).topic_name
        # reliable even in realtime: a horizon is sent ahead, its repair delays nobody
        self.horizon_topic = self.subscribe_loop(JointTrajectory, "reference_horizon",
                                                 self.on_horizon, LOOP_SUB_QOS).topic_name
        # realtime: the newest state only (a node that fell behind answers the present step)
        self.subscribe_joints("joint_states", self.on_state,
                              LOOP_SUB_QOS_NEWEST if self.realtime else None)
        self.create_service(Trigger, "~/stop", self.on_stop)
        self.offer_stop_reports()
        self.create_timer(0.5, self.diagnose)
        self.create_timer(0.005, self.watchdog)

    def on_params(self, params: Params) -> None:
        self.core.retune(params)  # new gains; the observer and the delay line keep their state

    def bad_reference(self, ref: Reference) -> str | None:
        """Why a reference cannot be tracked (None: it can)."""
        try:
            m = self.core.model.maps(*ref.x, 0.0, 0.0)
        except UnreachableError as e:
            return f"outside the workspace: {e}"
        if max(abs(m.q1 - ref.q[0]), abs(m.q2 - ref.q[1]), abs(m.phi1 - ref.phi[0]),
               abs(m.phi2 - ref.phi[1])) > 1e-6:
            return (f"joint values do not belong to the point ({ref.x[0]:.4g}, "
                    f"{ref.x[1]:.4g}) in mode {self.params.control.working_mode}")
        return None

    def on_horizon(self, data: bytes) -> None:
        """A horizon: its steps go to the buffer unchecked (checking 100 points here would
        hold the loop's thread ~1 ms); each is checked when its step uses it."""
        try:
            horizon = ReferenceHorizon.decode(data, self.rate_hz)
        except BadMessage as e:
            self.reject("reference_horizon", str(e))
            return
        last = horizon.k0 + len(horizon.refs) - 1
        if self.too_far_ahead(horizon.k0, self.last_k, self.last_step_wall):
            self.reject("reference_horizon", f"stamp of step {horizon.k0} is far ahead of "
                        f"step {self.last_k}")
            return
        if last <= self.last_k:
            return  # all done already (a repeat after a heartbeat)
        if self.aborted:
            return  # the job was stopped (~/stop): the rest of its path is not ours
        if self.holding is not None and self.streamed:
            # stopped because the horizon ran dry: the stop is latched. The stream's later
            # steps are where the path went on without us; tracking them would pull the
            # mechanism there at once
            self.reject("reference_horizon", "controlled stop after the horizon ran dry: "
                        "not tracking again")
            return
        for i, ref in enumerate(horizon.refs):
            k = horizon.k0 + i
            if k > self.last_k and k not in self.refs:
                self.refs[k] = ref
                self.unchecked.add(k)
        if self.realtime and not self.streamed:
            # the first horizon starts where the plant is now: the states before it wait for
            # a reference that never comes (realtime moves on)
            for old in [k for k in self.states if k < horizon.k0]:
                del self.states[old]
                self.state_wait.pop(old, None)
        self.streamed = True
        self._fresh_reference()
        self._trim(self.refs, self.max_refs)
        ready = sorted(k for k in self.states if k in self.refs)
        if self.realtime and ready:
            ready = ready[-1:]  # came late (its first match): the present step, not a backlog
        for k in ready:
            self.try_step(k)

    def on_reference(self, msg: JointStateData) -> None:
        try:
            sample = ReferenceSample.decode(msg, self.rate_hz)
        except BadMessage as e:
            self.reject("reference", str(e))
            return
        k, ref = sample.k, sample.ref
        if self.aborted:
            return  # the job was stopped (~/stop)
        if k <= self.last_k and not self.realtime:
            return  # an old or repeated reference: that step is done
        if self.too_far_ahead(k, self.last_k, self.last_step_wall):
            self.reject("reference", f"stamp of step {k} is far ahead of step {self.last_k}")
            return
        why = self.bad_reference(ref)
        if why is not None:
            self.reject("reference", why)
            return
        self._fresh_reference()
        self.refs[k] = ref
        self._trim(self.refs, self.max_refs)
        self.try_step(k)

    def on_stop(self, _request: Any, response: Any) -> Any:
        """``~/stop`` (std_srvs/Trigger): the job is aborted. From the last reference on,
        brake along the direction of motion at supervisor.stop_deceleration_m_s2 (the
        trajectory-loss stop), then hold; the rest of the job is dropped and the stop is
        latched. The answer says how long the braking takes."""
        h = self.last_ref
        if h is None:
            response.success, response.message = False, "nothing is tracked yet"
            return response
        self.aborted = True
        if self.holding is None:
            self.holding = h
            self.note_path_stop(cell.JOB_STOPPED, "job stopped (~/stop)")
        for k in [r for r in self.refs if r > self.last_k]:
            del self.refs[k]
            self.unchecked.discard(k)
        speed = math.hypot(*self.holding.x_dot)
        t_stop = speed / float(self.params.supervisor.stop_deceleration_m_s2)
        self.get_logger().warn(f"job stopped (~/stop): braking along the path from "
                               f"{speed:.3g} m/s, then holding")
        response.success = True
        response.message = (f"braking along the path from {speed:.6g} m/s at t = "
                            f"{self.holding.t:.6g} s: {t_stop:.6g} s")
        return response

    def _fresh_reference(self) -> None:
        self.last_ref_wall = time.monotonic()
        if self.holding is not None and not self.aborted:
            self.get_logger().info("reference back: tracking again")
            self.holding = self.path_track = None

    def on_state(self, msg: JointStateData) -> None:
        try:
            f = JointStates.decode(msg, self.rate_hz)
        except BadMessage as e:
            self.reject("joint_states", str(e))
            return
        k = f.k
        self.last_state_wall = time.monotonic()
        if self.too_far_ahead(k, self.last_k, self.last_step_wall):
            self.reject("joint_states", f"stamp of step {k} is far ahead of step {self.last_k}")
            return
        if k == self.last_k and self.last_msg is not None:
            self.pub.publish(self.last_msg)  # start-up heartbeat: same step, same answer
            return
        if k < self.last_k:
            self.reject("joint_states", f"stamp of step {k} is older than step {self.last_k}")
            return
        self.states[k] = f
        self.state_wait.setdefault(k, time.monotonic())
        self._trim(self.states)
        if self.holding is not None and k not in self.refs:
            self.refs[k] = self.hold_at(k)
        if self.realtime and self.streamed and k not in self.refs:
            # the horizon ran dry (the trajectory node is 50 ms or more behind, or gone)
            self.missing_reference += 1
            if self.holding is None:
                self.holding = self.last_ref
                if self.holding is not None:
                    self.note_path_stop(cell.TRAJECTORY_LOST,
                                        f"reference horizon ran dry at step {k}")
                    self.get_logger().warn("reference horizon ran dry: braking to a stop, "
                                           "then holding")
            if self.holding is not None:
                self.refs[k] = self.hold_at(k)
        elif self.realtime and k not in self.refs and self.refs:
            self.missing_reference += 1
            newest = max(r for r in self.refs if r <= k) if min(self.refs) <= k else None
            if newest is not None:
                age = time.monotonic() - (self.last_ref_wall or 0.0)
                if age > self.stale_s:  # the trajectory is gone: hold, do not extrapolate
                    if self.holding is None:
                        self.holding = self.refs[newest]
                        self.note_path_stop(cell.TRAJECTORY_LOST, f"reference stale for "
                                            f"{age * 1e3:.0f} ms")
                        self.get_logger().warn("reference stale: braking to a stop, then "
                                               "holding")
                    self.refs[k] = self.hold_at(k)
                else:
                    self.refs[k] = self.refs[newest]  # one late sample: the newest one
                    self.stand_ins.add(k)
        self.try_step(k)

    def hold_at(self, k: int) -> Reference:
        """Step k of the path stop from ``holding`` (the last reference; core/cell.py)."""
        h = self.holding
        assert h is not None
        if self.path_stop is None or self.path_stop.holding is not h:
            self.path_stop = PathStop(h, float(self.params.supervisor.stop_deceleration_m_s2),
                                      self.dt)
            self.path_stop.begin_at(k)
        return self.path_stop.reference(self.core.model, k)

    def note_path_stop(self, cause: str, reason: str) -> None:
        """A path stop began (``holding`` was just set): its typed record."""
        x = self.previous_x or (self.holding.x if self.holding else (0.0, 0.0))
        track = StopTrack(reason, cell.POLICY[cause].lost_control, self.last_k + 1, x)
        self.path_track = (cause, track)
        self.report_stop(record_of(track, "controller_node", cause, self.dt))

    def path_stop_step(self, k: int, js: JointStates, x: tuple[float, float]) -> None:
        """The path stop's figures: at rest once every joint rate is below REST_RATE."""
        assert self.path_track is not None
        cause, track = self.path_track
        rates = (*js.q_dot, *js.phi_dot)
        torques = (*js.effort_main, *js.effort_aux) if js.effort_main and js.effort_aux \
            else (0.0,)
        if track.step(k, torques, max(map(abs, rates)) < REST_RATE, lambda: x):
            self.report_stop(record_of(track, "controller_node", cause, self.dt))

    def watchdog(self) -> None:
        """A state waiting for its reference longer than the stale time, with no reference
        meanwhile: hold position. (A reference that came counts: the trajectory node lives.
        A late first horizon, its writer's first match repaired 120 ms on, comes in a burst
        of several messages, and this timer can run between two of them.)"""
        now = time.monotonic()
        waiting = [k for k in self.states if k not in self.refs]
        if not waiting:
            return
        since = max(self.state_wait.get(min(waiting), now), self.last_ref_wall or 0.0)
        topic = self.horizon_topic if self.streamed else self.ref_topic
        if not peer_gone(self, topic, self.params, now - since):
            return
        if self.holding is None:
            # the stop starts from the last reference tracked: never from one in the buffer,
            # a point the mechanism has not reached (the newest, a horizon ahead, was
            # ~100 mm from it, and the stop was latched before the run had begun)
            if self.last_ref is None:
                return  # nothing tracked yet: nothing to stop from (no command goes out)
            self.holding = self.last_ref
            self.note_path_stop(cell.TRAJECTORY_LOST,
                                f"reference stale for {(now - since) * 1e3:.0f} ms")
            self.get_logger().warn("reference stale: braking to a stop, then holding")
        for k in sorted(waiting):
            self.refs[k] = self.hold_at(k)
            self.try_step(k)

    def _trim(self, buf: dict[int, Any], most: int = MAX_PENDING) -> None:
        while len(buf) > most:
            del buf[min(buf)]

    def try_step(self, k: int) -> None:
        if k not in self.refs or k not in self.states:
            return
        if k in self.unchecked:
            self.unchecked.discard(k)
            why = self.bad_reference(self.refs[k])
            if why is not None:  # a streamed step that cannot be tracked: stop, never track it
                self.reject("reference_horizon", f"step {k}: {why}")
                if self.holding is None:
                    self.holding = self.last_ref
                    if self.holding is not None:
                        self.note_path_stop(cell.TRAJECTORY_LOST,
                                            f"reference of step {k} rejected: {why}")
                    self.get_logger().warn("reference rejected: braking to a stop, then "
                                           "holding")
                if self.holding is None:
                    del self.refs[k]  # nothing tracked yet: nothing to stop from
                    return
                self.refs[k] = self.hold_at(k)
        if self.previous_x is None:
            self.previous_x = self.refs[k].x
        ref, js = self.refs[k], self.states.pop(k)
        self.state_wait.pop(k, None)
        self.last_ref = ref if self.holding is None else self.last_ref
        effort = (None if js.effort_main is None or js.effort_aux is None
                  else (*js.effort_main, *js.effort_aux))
        meas = measured_from_joints(self.core.model, k * self.dt, js.q, js.q_dot, js.phi,
                                    js.phi_dot, self.previous_x, effort, self.core.fusion)
        self.previous_x = meas.x
        if self.holding is not None and self.path_stop is not None and math.dist(
                meas.x, ref.x) > REANCHOR_M:
            # far from the stop's path (the drives were torque-free in a FAULT and the
            # mechanism coasted): stop from where it is now, never pull it back
            self.path_stop.reanchor(k, meas.x, meas.x_dot)
            self.get_logger().warn(f"controlled stop re-anchored at ({meas.x[0]:.4f}, "
                                   f"{meas.x[1]:.4f}) m: {math.dist(meas.x, ref.x) * 1e3:.1f}"
                                   " mm from the stop's path")
            ref = self.hold_at(k)
        if self.path_track is not None and self.path_track[1].rest_k is None:
            self.path_stop_step(k, js, meas.x)
        stand_in = k in self.stand_ins
        self.stand_ins.discard(k)
        # judged against step k's own reference: a stand-in from an earlier step is behind by
        # the speed times its age (0.7 mm a period at the paper's peak), which is no tracking
        # error; the controller's own stop is judged by its re-anchoring
        req = self.core.step(ref, meas, self.ahead_of(k))
        if self.holding is None and not stand_in and k <= self.final_step:
            # a reading control.measurement_delay_steps old is judged against the reference
            # of its own step (the controller's delay match), not against step k's
            why = self.window.check(k, math.dist(meas.x, self.core.reading_reference.x))
            if why is not None:
                # seen here, carried by the supervisor (the request's flag)
                self.report_stop(StopRecord.seen("controller_node", cell.FOLLOWING_ERROR, why,
                                                 k, self.dt, meas.x))
                self.get_logger().error(f"STOP: {why}: loss of control, the supervisor stops "
                                        "the mechanism")
                self.diagnose()
        # with the measurement it was computed for: the supervisor then listens to nothing else
        self.last_msg = TorqueRequest(k, req, meas, self.window.reason is not None).encode(
            self.rate_hz)
        self.pub.publish(self.last_msg)
        self.last_k, self.last_step_wall = k, time.monotonic()
        for old in [r for r in self.refs if r < k]:
            del self.refs[old]
            self.unchecked.discard(old)
        # states older than this one are never answered (realtime has moved on): left, they
        # waited for good and the watchdog took them for a reference gone stale
        for old in [s for s in self.states if s < k]:
            del self.states[old]
            self.state_wait.pop(old, None)
        self.stand_ins = {s for s in self.stand_ins if s > k}

    def ahead_of(self, k: int) -> Reference | None:
        """The reference supervisor.handover_lead_s after step k, from the horizon (as
        offline: none past the job's last step; none while stopping or holding)."""
        lead = self.core.lead_steps
        j = k + lead
        if lead == 0 or j > self.final_step or self.holding is not None:
            return None
        return self.refs.get(j)

    def diagnose(self) -> None:
        now = time.monotonic()
        values: dict[str, Any] = {"step": self.last_k, "gamma0": self.core.gamma0,
                                  "gamma1": self.core.gamma1,
                                  "missing reference": self.missing_reference,
                                  "reference": "controlled stop: braking, then holding"
                                  if self.holding else "tracking"}
        level = WARN if self.holding else OK
        message = values["reference"]
        values["following error max m"] = self.window.max_m
        obs = self.core.observer
        if obs.active:
            values["disturbance estimate n"] = list(obs.estimate)
            if obs.updates == 0 and self.last_k > 10:
                level = max(level, WARN)
                message = (f"{message}; disturbance observer idle: joint_states carry no "
                           "effort (the applied torques)")
        if self.core.fusion is not None:
            a = self.core.agreement
            values.update({"encoder q residual max m": a.residual_q_max_m,
                           "encoder phi residual max m": a.residual_phi_max_m,
                           "encoder q down-weighted steps": a.downweighted_q,
                           "encoder phi down-weighted steps": a.downweighted_phi})
            if a.downweighted_q or a.downweighted_phi:
                level = max(level, WARN)
                message = (f"{message}; an encoder set disagrees (down-weighted: q "
                           f"{a.downweighted_q}, phi {a.downweighted_phi} steps)")
        if self.last_state_wall is not None and now - self.last_state_wall > self.stale_s:
            values["plant"] = "stale (plant or drive driver gone?): not commanding"
            level = ERROR
        if self.window.reason is not None:
            level, message = ERROR, f"STOP: {self.window.reason}"
        self.publish_diagnostics(level, message, values)


def main() -> int:
    return run_node(ControllerNode)


if __name__ == "__main__":
    raise SystemExit(main())
