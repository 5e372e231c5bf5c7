"""supervisor_node: decides which drives act (handover / main_only / redundant) and publishes
the drive commands that the plant, or the real drive driver, applies.

Publishes ``drive_command`` (JointState efforts for q1, q2, phi1, phi2, already within the
torque limits), ``supervisor/state`` every step (authority, blend, conditioning) and
``/diagnostics`` twice a second (authority, torque margins, det A, counters, loop timing).

Safety, by core/cell.py's stop policy (docs/cell.md has the table): torque requests stale
(``supervisor.watchdog_s`` in realtime; in lockstep when the controller has left the ROS
graph, since a slow lockstep peer moves nothing) mean a lost controller: the supervisor
subscribes to ``joint_states`` (from then on) and brakes every joint from them (authority
``stop``), then holds the rest pose (``hold``), until an explicit re-arm (``rearm``,
std_msgs/Empty, or the service ``~/rearm``, std_srvs/Trigger, which answers why a re-arm is
refused) arrives while requests are fresh again. A second publisher on ``drive_command`` is
FAULT: zero torque for every joint state (a mix of two commanders' torques cannot be
trusted), until a re-arm with one commander. After either, torque comes back ramped at
``supervisor.max_switch_step_nm`` per step. Otherwise it reads only the requests (they
carry the measurement they were computed for).

A lifecycle (managed) node (nodes/common.py ManagedNode): configure checks the parameters and
builds the supervisor; activate arms it (requests obeyed); deactivate is the controlled stop
(IEC 60204-1 category 2, core/stop.py): the requests are no longer obeyed, every drive damps
its own joint until the mechanism is at rest (authority ``stop``), then holds that pose
(authority ``hold``), commanded for each joint state; an error in a transition is FAULT.
With ``autostart`` (the default) it configures and activates itself at start.
"""

from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState

from ..core import simulation as sim
from ..core import trajectory as traj
from ..core.monitors import (LATE, MISSING, ON_TIME, TORQUE_FREE, UNMATCHED, DeadlineMonitor,
                             EchoMonitor)
from ..core.params import Params
from ..core.safety import GraphView
from ..core.control import Vec2
from ..core import cell
from ..core.cell import BrakeStop
from ..core.supervisor import AUX, FAULT, HOLD, STOP, Command, Supervisor
from ..interfaces import cdr
from ..interfaces.cdr import JointStateData
from ..interfaces.layouts import (ERROR, OK, WARN, BadMessage, DriveCommand, JointStates,
                                  LaserCommand,
                                  SupervisorState, TorqueRequest)
from ..interfaces.stamps import step_of_ns
from .common import STEP_END, ManagedNode, TransitionRefused, run_node, stale_after, take_joints
from .intra import INTRA
from .qos import LOOP_QOS, LOOP_SUB_QOS_NEWEST


DRIVES_MATCH_S = 5.0  # activation waits this long for the drive driver's joint_states


class SupervisorNode(ManagedNode):
    def __init__(self, **kw: Any):
        super().__init__("supervisor_node", **kw)
        self.configure_node()
        self.position = (0.0, 0.0)
        self.last_k = -1
        self.last_msgs: tuple[bytes, bytes] | None = None
        self.last_cmd: Command | None = None
        self.step_times: list[float] = []
        self.stale_s = stale_after(self.params)
        self.last_request_wall: float | None = None
        self.run_complete = False
        self.last_state_wall: float | None = None
        self.state_sub: Any = None  # joint_states, from the first FAULT on
        self.pub = self.loop_publisher(JointState, "drive_command")
        self.state_pub = self.create_publisher(DiagnosticArray, "supervisor/state", LOOP_QOS)
        self.laser_pub = self.create_publisher(JointState, "laser", LOOP_QOS)
        self.request_topic = self.subscribe_joints("torque_request", self.on_request).topic_name
        self.state_topic = self.resolve_topic_name("joint_states")
        self.offer_rearm(lambda: self.core.rearm(self.graph(), self.request_age()),
                         lambda: self.core.awaits_rearm)
        self.offer_stop_reports()
        self.create_timer(0.005, self.watchdog)
        self.create_timer(0.5, self.diagnose)
        self.get_logger().info(f"strategy {self.core.strategy}, main limit {self.core.limit} N m")
        if self.echo is not None:
            self.listen_to_states()
            self.get_logger().info("watching the drives' effort echo (deadline monitor)")
            if STEP_END.owner is None:
                # no plant here: a drive driver's cell. What waits for the step's end (the
                # record's copies, the trajectory's top-up) goes out after the drive command
                STEP_END.owner = self
                STEP_END.at_chain_end = False
        self.autostart()

    # -- lifecycle (common.ManagedNode) ------------------------------------------------------
    def configure_node(self) -> None:
        # the run's last step, as the plant counts it: requests that end there end the run,
        # they are not stale (the plant drains 0.2 s before it exits, beyond the watchdog)
        law = traj.from_params(self.params)
        final_step, _ = sim.steps_for(self.params, law)
        self.final_step = final_step
        # a job's laser, commanded here with each drive command: so the interlock (off
        # unless the authority follows the path) acts within the very step
        self.job_law = law if self.params.trajectory.kind == "job" else None
        self.core = Supervisor(self.params, final_step)
        self.model = self.core.model
        s = self.params.supervisor
        # the drives' deadline as their effort echo shows it (realtime, when asked for): armed
        # as the plant's is, once a window is within the limit or after 2 s
        self.echo = EchoMonitor() if self.realtime and s.watch_drive_echo else None
        self.echo_deadline = DeadlineMonitor(int(round(s.deadline_window_s * self.rate_hz)),
                                             float(s.max_late_fraction),
                                             arm_steps=int(round(2.0 * self.rate_hz)))

    @property
    def stop(self) -> BrakeStop | None:
        """The joint brake in progress or holding (the core's)."""
        return self.core.stop

    @property
    def stop_from_states(self) -> bool:
        """Is the stop answered from the plant's joint states? Realtime, or the controller
        lost: yes (one hop, no controller needed). Lockstep otherwise: from the requests'
        measurement, so the plant still waits for the controller and the run stays
        deterministic (answering the states directly let the plant run ahead of the
        controller, whose dropped steps then held the recorder's progress: a deadlock)."""
        return self.realtime or (self.stop is not None and
                                 self.stop.cause == cell.CONTROLLER_LOST)

    def activate_node(self) -> None:
        if self.echo is not None:
            self.wait_for_drives()
        self.core.stop = None

    def wait_for_drives(self) -> None:
        """A drive driver's cell: armed only once every joint_states subscription of this
        process (controller, trajectory, this one's) has matched the driver's publisher, so
        the driver, activated next, is heard from its step 0. The recorder's history hides
        a late match, the loop's volatile readers do not: a loop process that matches
        seconds after the driver started would take up the job seconds in."""
        end = time.monotonic() + DRIVES_MATCH_S
        while not INTRA.matched(self.state_topic):
            if time.monotonic() > end:
                raise TransitionRefused(f"no drive driver's joint_states matched within "
                                        f"{DRIVES_MATCH_S:g} s (is one running?)")
            time.sleep(0.01)

    def deactivate_node(self) -> None:
        if self.stop is not None:
            self.get_logger().info(f"deactivated in the controlled stop ({self.stop.reason}): "
                                   "it goes on")
            return
        self.begin_stop(cell.DEACTIVATE, "deactivated (lifecycle)")

    def begin_stop(self, cause: str, reason: str, in_step: bool = False) -> None:
        """The joint brake (core/cell.py's policy for ``cause``): from the next joint state
        on, every drive brakes its joint. ``in_step``: begun by a step's request, which is
        answered first (the announcement waits for that command)."""
        stop = self.core.begin_stop(cause, reason, self.last_k, self.position)
        k = self.last_k

        def announce() -> None:  # in a step, after its command: the log and the report
            # took ~1 ms before it, and the job's end went without the next step's command
            self.get_logger().warn(f"controlled stop from step {k} ({reason}): requests not "
                                   "obeyed, every drive damps its joint until at rest, then "
                                   "holds")
            self.report_stop(stop.record())
            self.diagnose()
        if self.stop_from_states:
            self.listen_to_states()
        if in_step:
            STEP_END.defer(announce)
        else:
            announce()

    def error_node(self, reason: str) -> None:
        if self.core.latch.trip(reason, self.last_k, time.time()):
            self.listen_to_states()
            self.publish_diagnostics(ERROR, f"FAULT: {reason}", {"step": self.last_k})

    def listen_to_states(self) -> None:
        """Take the plant's joint states (raw): for the zero torque of FAULT or the stop's.
        Subscribed from the first need on (kept after: removing an entity from a spinning
        executor is not worth the risk); before, not at all: a delivery per step costs ~60 us
        of CPU, and the request carries the measurement."""
        if self.state_sub is None:
            self.state_sub = self.subscribe_loop(JointState, "joint_states", self.on_state,
                                                 LOOP_SUB_QOS_NEWEST if self.realtime else None)

    def on_params(self, params: Params) -> None:
        self.core.configure(params)

    # -- safety: the core decides (core/safety.py); this node feeds it what it sees ----------
    def graph(self) -> GraphView:
        return GraphView(self.count_publishers(self.pub.topic_name),
                         self.count_publishers(self.request_topic),
                         self.count_publishers(self.state_topic))

    def request_age(self) -> float | None:
        if self.last_request_wall is None:
            return None
        return time.monotonic() - self.last_request_wall

    def watchdog(self) -> None:
        if STEP_END.owner is self:  # (a plant composed after takes it over)
            STEP_END.flush()  # no command for 5 ms (inactive, FAULT): nothing waits longer
        if self.stop is None and not self.active:
            return  # before activation nothing is expected
        if self.stop is not None and self.stop_from_states:
            return  # a stop from the states needs no requests (lockstep's does: watched)
        # not latched: a drive driver that goes on past the run's end is watched again
        complete = self.core.watchdog.run_complete(self.last_k)
        if complete and not self.run_complete and self.core.fault is None:
            self.get_logger().info(f"run complete at step {self.last_k}: requests end "
                                   "with the run (simulation.duration_s), not a fault")
        self.run_complete = complete
        trip = self.core.watch(self.graph(), self.last_k, self.request_age(), time.time())
        if trip is None:
            return
        if cell.POLICY[trip.cause].stop == cell.TORQUE_FREE:
            self.get_logger().error(f"FAULT: {trip.reason}: drives torque-free until re-armed")
            # the controller may be gone: the plant's states each get a zero command
            self.listen_to_states()
            self.publish_diagnostics(ERROR, f"FAULT: {trip.reason}", {"step": self.last_k})
        else:  # the controller is lost: the joint brake, answered from the joint states
            self.begin_stop(trip.cause, trip.reason)

    def on_state(self, data: bytes) -> None:
        stamp = cdr.stamp_ns(data)
        if stamp is None:
            self.reject("joint_states", f"message of {len(data)} bytes has no header")
            return
        self.last_state_wall = time.monotonic()
        k = step_of_ns(stamp, self.rate_hz)
        if self.core.fault is not None:
            self.publish(k, self.core.fault_command(k * self.dt))
            return
        if self.stop is None and self.echo is None:
            return
        if self.stop is None:  # the echo only: judged once this step's command is out
            STEP_END.defer(lambda: self.judge_echo(data))
            return
        if not self.stop_from_states:
            return  # lockstep's stop is answered from the requests
        js = self.decode_state(data)
        if js is not None:
            self.publish(k, self.stop_command(k, js.q, js.q_dot, js.phi, js.phi_dot))

    def decode_state(self, data: bytes) -> JointStates | None:
        try:
            return JointStates.decode(take_joints(data), self.rate_hz)
        except BadMessage as e:
            self.reject("joint_states", str(e))
            return None

    def judge_echo(self, data: bytes) -> None:
        if self.echo is None or not self.active or self.stop is not None:
            return
        js = self.decode_state(data)
        if js is not None:
            self.watch_echo(js)

    def watch_echo(self, js: JointStates) -> None:
        """The torque state k says was applied, against what was sent: a step whose command
        was late, missing or dropped counts against the deadline; its trip is a stop."""
        assert self.echo is not None
        if js.effort_main is None or js.effort_aux is None:
            return  # no echo: nothing to judge (counted by check-driver, not here)
        why = None
        for j, c in self.echo.states(js.k, (*js.effort_main, *js.effort_aux)):
            if c != UNMATCHED:
                why = why or self.echo_deadline.step(j, c == ON_TIME)
        if why is not None:
            self.begin_stop(cell.DEADLINE, f"{why} (the drives' effort echo)")

    def stop_command(self, k: int, q: Vec2, q_dot: Vec2, phi: Vec2, phi_dot: Vec2) -> Command:
        cmd, news = self.core.stop_command(k, q, q_dot, phi, phi_dot)
        stop = self.core.stop
        assert stop is not None
        if news:  # its first step, or at rest: the typed report
            self.report_stop(stop.record())
        if news == cell.AT_REST:
            track = stop.track
            self.get_logger().info(f"at rest at step {k}, {track.time_s(self.dt):.3f} s and "
                                   f"{track.distance_m() * 1e3:.1f} mm after the stop began, "
                                   f"peak torque {track.peak_torque_nm:.2f} N m: holding")
            self.diagnose()
        return cmd

    # -- the loop --------------------------------------------------------------------------
    def on_request(self, msg: JointStateData) -> None:
        try:
            request = TorqueRequest.decode(msg, self.rate_hz)
        except BadMessage as e:
            self.reject("torque_request", str(e))
            return
        k = request.k
        if (k == self.last_k and self.last_msgs is not None and self.core.fault is None
                and self.active and self.stop is None):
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
        if self.core.fault is not None:
            self.last_k = k
            return  # FAULT: zero torque goes out per joint state until re-armed
        began = self.active and self.stop is None and (
            request.lost_control or (self.echo is not None and k > self.final_step))
        if began:
            # the controller's window (the reason summary.json's result looks past:
            # sim.first_cause), or a drive driver's cell past the job's last step: the driver
            # goes on after the job, the mechanism must not (the plant ends with its last
            # step): stop and hold, as a deactivate does
            if request.lost_control:
                self.begin_stop(cell.FOLLOWING_ERROR,
                                "loss of control: the controller's following-error window",
                                in_step=True)
            else:
                self.begin_stop(cell.JOB_DONE, "job done", in_step=True)
        if self.stop is not None and self.core.fault is None and (
                began or not self.stop_from_states):
            # the stop's first step, and every step of lockstep's (see begin_stop): answered
            # here from the request's measurement. Realtime's first one too: its state has
            # gone by, and a step without a command is a step the drives coast
            m = request.measured
            self.last_k = k
            self.last_msgs = self.publish(k, self.stop_command(k, m.q, m.q_dot, m.phi,
                                                               m.phi_dot))
            return
        if not self.active or self.stop is not None:
            self.last_k = k  # unconfigured, inactive, realtime stop: the states are answered
            return
        self.step(k, request)

    def step(self, k: int, request: TorqueRequest) -> None:
        t0 = time.perf_counter()
        n_events = len(self.core.events)
        cmd = self.core.step(request.requests, request.measured)
        self.position = request.measured.x
        self.last_msgs = self.publish(k, cmd)
        self.last_k, self.last_cmd = k, cmd
        for ev in self.core.events[n_events:]:
            before = [round(x, 3) for x in ev.torque_before]
            after = [round(x, 3) for x in ev.torque_after]
            self.get_logger().info(f"t = {ev.t:.3f} s: authority {ev.source} -> {ev.target} "
                                   f"({ev.reason}); torques {before} -> {after}")
        self.step_times.append(time.perf_counter() - t0)

    def publish(self, k: int, cmd: Command) -> tuple[bytes, bytes]:
        """Step k's drive command and, every step, the state: so the record has the authority
        of each step as surely as its torques (on change only, a state lost in transport came
        back only at the writer's next reliability heartbeat, 3 s, after a short run ended)."""
        out = DriveCommand(k, cmd.main, cmd.aux).encode(self.rate_hz)
        if self.echo is not None:
            self.echo.sent(k, (*cmd.main, *cmd.aux))
        level = ERROR if cmd.authority == FAULT else (
            WARN if cmd.authority in (AUX, STOP, HOLD) else OK)
        state = SupervisorState(k, cmd.authority, cmd.blend, cmd.main_sigma, cmd.aux_sigma,
                                level).encode(self.rate_hz)
        self.pub.publish(out)
        STEP_END.defer(lambda: self.state_pub.publish(state))  # off the command's path
        if STEP_END.owner is self:  # (a plant composed after takes it over)
            STEP_END.flush()  # the command is out: now what waited for it
        if self.job_law is not None:
            self.laser_pub.publish(LaserCommand(k, self.laser_power(k, cmd)).encode(
                self.rate_hz))
        return out, state

    def laser_power(self, k: int, cmd: Command) -> float:
        assert self.job_law is not None
        return float(self.job_law.laser(k * self.dt, cmd.authority))

    def diagnose(self) -> None:
        cmd = self.last_cmd
        now = time.monotonic()
        fault = self.core.fault
        values: dict[str, Any] = {"step": self.last_k, "strategy": self.core.strategy,
                                  "fault": fault or "none", "faults": len(self.core.latch.faults)}
        if self.last_request_wall is not None:
            values["request age ms"] = (now - self.last_request_wall) * 1e3
        if fault is not None and self.last_state_wall is not None:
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
        if self.echo is not None:
            values.update({f"echo {c}": self.echo.counts[c]
                           for c in (ON_TIME, LATE, TORQUE_FREE, MISSING, UNMATCHED)})
        level = ERROR if fault else (WARN if "plant" in values else OK)
        message = f"FAULT: {fault}" if fault else (cmd.authority if cmd else "waiting")
        stop = self.stop
        if stop is not None and fault is None:
            # a loss of control is an error; a commanded stop (deactivate) a warning
            level, message = (ERROR if stop.track.lost_control else WARN), f"STOP: {stop.reason}"
            values.update(stop.track.values(self.dt))
            values["stop cause"] = stop.cause
        self.publish_diagnostics(level, message, values)


def main() -> int:
    return run_node(SupervisorNode)


if __name__ == "__main__":
    raise SystemExit(main())
