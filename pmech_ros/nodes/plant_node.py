"""plant_node: the simulated mechanism (the stand-in for the real drives and encoders).

Lockstep: publishes the state of step k, waits for the ``drive_command`` stamped k, integrates
one step and publishes step k + 1 (and ``clock``); simulated time advances only then. Until
the loop has started it re-sends the current state every 0.2 s (a heartbeat), so nobody
waits on a message lost before discovery finished. Realtime: steps on a wall timer at the loop
rate and holds the last command (zero-order hold); late and missed commands are counted and
the state-to-command latency is measured. Realtime, a command stream that stops for longer
than ``supervisor.watchdog_s`` + 20 ms (the supervisor lost; the margin lets the supervisor
catch a lost controller first: core/cell.py) is the drives' own quick stop below,
never an old torque held and never torque-free while moving (core/cell.py's policy).

A lifecycle (managed) node (nodes/common.py ManagedNode), as a drive driver is: configure
checks the parameters and builds the mechanism; activate enables the drives and starts the
run (step 0 goes out only then); deactivate disables the drives (torque-free, category 0 at
the drive: stop the supervisor first, whose deactivate is the controlled stop) while the
encoders keep reporting; an error in a transition latches FAULT, torque-free.
With ``autostart`` (the default) it configures and activates itself at start.

Deadline monitor (realtime, core/monitors.py): when more than ``supervisor.max_late_fraction``
of the last ``supervisor.deadline_window_s`` of steps had no command in time, the drives make
their own quick stop (core/stop.py: each damps its own joint from its own encoder, so it needs
no network), then hold; /diagnostics says ERROR ``STOP: deadline ...`` and the stats file
records the stop's figures (distance, time to rest, peak torque, drift while held).
"""

from __future__ import annotations

import json
import time
from typing import Any

from geometry_msgs.msg import PointStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Int64
from visualization_msgs.msg import MarkerArray

from ..core import kinematics as kin
from ..core import simulation as sim
from ..core import trajectory as traj
from ..core.params import PlantNodeParams
from ..core.plant import Plant, initial_state
from ..core.monitors import DeadlineMonitor
from ..core.safety import DriveGuard
from ..core import cell
from ..core.cell import BrakeStop
from ..core.stop import StopTrack
from ..core.scalar import Model
from ..interfaces import cdr
from ..interfaces.cdr import JointStateData
from ..interfaces.layouts import ERROR, OK, DriveCommand, JointStates
from ..interfaces.stamps import ns_of_step
from ..rt.inbox import CommandInbox
from .common import STEP_END, ManagedNode, run_node, stamp_for_step
from .qos import JOB_QOS, LOOP_QOS, VIEW_QOS
from .visual import FRAME, linkage_markers

# Lockstep back-pressure: the recorder takes loop messages from the publishers' history
# (LOOP_QOS depth 1000); the plant waits while the recorder is more than half of that behind.
RECORDER_MAX_LAG = LOOP_QOS.depth // 2
# ... but not for ever: a recorder whose progress stands this long (stopped, or a sample it
# can never get) is left behind, said in the log. Longer than any stall a loaded machine
# gave a live recorder here (1.5 s SIGSTOP test, beside a CPU hog)
RECORDER_STALL_S = 10.0


class PlantNode(ManagedNode):
    def __init__(self, **kw: Any):
        super().__init__("plant_node", **kw)
        assert isinstance(self.node_params, PlantNodeParams)
        self.own: PlantNodeParams = self.node_params
        self.configure_node()
        self.k = 0
        self.started = False
        self.started_at = self.loop_wall_s = 0.0
        self.finished = False
        self.exit_code = 0
        self.sent_at = 0.0
        self.inbox = CommandInbox()  # realtime: the commands' latency, late, the newest
        self.heartbeats = 0
        self.marker_every = max(1, int(self.rate_hz // 30))
        self.marker_k = -self.marker_every  # realtime: step of the last markers
        clock_hz = self.own.clock_rate_hz
        # /clock is for sim-time tools; the loop keys on header stamps, so 100 Hz is plenty and
        # saves a DDS publish per step (what `ros2 bag play --clock` does by default, too)
        self.clock_every = max(1, int(round(self.rate_hz / clock_hz))) if clock_hz > 0 else 1
        self.pub = self.loop_publisher(JointState, "joint_states")
        clock_topic = "/clock" if self.get_namespace() == "/" else "clock"
        self.clock_pub = self.create_publisher(Clock, clock_topic, LOOP_QOS)
        self.point_pub = self.create_publisher(PointStamped, "output_point", LOOP_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "markers", VIEW_QOS)
        self.subscribe_joints("drive_command", self.on_command)
        self.recorder_ready = not self.own.wait_for_recorder
        self.create_subscription(Bool, "recorder/ready", self.on_recorder_ready, JOB_QOS)
        self.recorded_k = -1  # recorder/progress: newest step recorded on every loop topic
        self.recorder_moved_at = time.monotonic()
        self.waiting_for_recorder = False
        # step k's state is held back until the recorder catches up (back-pressure); held at
        # the last step, it must go out before the end can wait for its record
        self.state_held = False
        self.follow_recorder = not self.realtime and not self.recorder_ready
        self.recorder_waits = 0
        self.create_subscription(Int64, "recorder/progress", self.on_recorder_progress,
                                 VIEW_QOS)
        self.offer_stop_reports()
        self.offer_rearm(lambda: self.guard.rearm(self.count_publishers("drive_command")),
                         lambda: self.guard.latch.faulted)
        self.clipped = 0
        self.create_timer(0.005, self.check_publishers)
        self.create_timer(0.2, self.heartbeat)
        self.create_timer(0.5, self.diagnose)
        if self.realtime:
            self.create_timer(self.dt, self.tick)
        self.get_logger().info(f"{self.n_steps} steps at {self.rate_hz:g} Hz, "
                               f"{'realtime' if self.realtime else 'lockstep'}")
        STEP_END.owner = self  # the nodes of this process publish their record after the step
        STEP_END.at_chain_end = True  # (and when a chain ends: lockstep)
        self.autostart()

    # -- lifecycle (common.ManagedNode) ------------------------------------------------------
    def configure_node(self) -> None:
        if getattr(self, "started", False):
            return  # a re-configure after a cleanup keeps the mechanism where it is
        p = self.params
        law = traj.from_params(p)
        self.n_steps, _ = sim.steps_for(p, law)
        ref0 = traj.reference(Model(p), law, 0.0)
        x0, v0 = initial_state(p, ref0.x, ref0.x_dot)
        self.core = Plant(p, x0, v0)
        self.geom = kin.Geometry.from_params(p)
        # (a little longer than the supervisor's watchdog: core/cell.py DRIVE_GRACE_S)
        self.guard = DriveGuard(cell.drive_stale_steps(p))
        # armed once a window is within the limit, or after 2 s (core/monitors.py)
        self.deadline = DeadlineMonitor(int(round(p.supervisor.deadline_window_s * self.rate_hz)),
                                        float(p.supervisor.max_late_fraction),
                                        arm_steps=int(round(2.0 * self.rate_hz)))
        self.quick_stop: BrakeStop | None = None

    def deactivate_node(self) -> None:
        self.get_logger().warn(f"drives disabled at step {self.k} (torque-free); the encoders "
                               "keep reporting")

    def error_node(self, reason: str) -> None:
        self.guard.latch.trip(reason, self.k, time.time())

    # -- publishing ------------------------------------------------------------------------
    def publish_state(self) -> None:
        js = self.core.measure()  # what the encoders report (x: the true point)
        stamp = stamp_for_step(self.k, self.rate_hz)
        t_ns = ns_of_step(self.k, self.rate_hz)
        self.pub.publish(JointStates(self.k, js.q, js.q_dot, js.phi, js.phi_dot, js.effort_main,
                                     js.effort_aux).encode(self.rate_hz))
        point = cdr.encode_point(t_ns, FRAME, float(js.x[0]), float(js.x[1]))
        STEP_END.defer(lambda: self.point_pub.publish(point))  # the record's: after the step
        if self.k % self.clock_every == 0:
            self.clock_pub.publish(Clock(clock=stamp))
        if self.k % self.marker_every == 0 and not self.realtime:
            self.marker_pub.publish(self.markers(js, stamp))
        self.sent_at = time.monotonic()
        if self.realtime:
            self.inbox.state_sent(self.k, self.sent_at)

    def markers(self, js: Any, stamp: Any) -> MarkerArray:
        return linkage_markers(self.geom, js.q, js.x, stamp)

    # -- stepping --------------------------------------------------------------------------
    def check_publishers(self) -> None:
        """Two publishers on drive_command would mix commands: fault, torque-free."""
        why_not = None
        if self.waiting_for_recorder and self.count_publishers("recorder/progress") == 0:
            why_not = "recorder gone"
        elif (self.waiting_for_recorder
              and time.monotonic() - self.recorder_moved_at > RECORDER_STALL_S):
            # a frontier that cannot move (a sample lost for good) must not hang the cell:
            # the recorder's log says which topic holds it, and its bag misses those steps
            why_not = (f"recorder progress stood at step {self.recorded_k} for "
                       f"{RECORDER_STALL_S:g} s (its log names the topic)")
        if why_not is not None:
            self.get_logger().warn(f"{why_not}: not waiting for it any more")
            self.follow_recorder = False
            self.waiting_for_recorder = False
            if self.k >= self.n_steps and not self.state_held:
                self.finish_run()
            else:
                self.state_held = False
                self.publish_state()
        why = self.guard.check(self.count_publishers("drive_command"), self.k, time.time())
        if why is not None:
            self.get_logger().error(f"FAULT: {why}: drives torque-free until re-armed")

    def on_recorder_ready(self, msg: Bool) -> None:
        self.recorder_ready = self.recorder_ready or msg.data

    def recorder_behind(self) -> bool:
        """Lockstep with a recorder: is it too far behind to take another step now?"""
        return self.follow_recorder and self.k - self.recorded_k > RECORDER_MAX_LAG

    def on_recorder_progress(self, msg: Int64) -> None:
        if msg.data > self.recorded_k:
            self.recorded_k = msg.data
            self.recorder_moved_at = time.monotonic()
        if self.state_held:
            # (first: held at the last step, the state must go out before the end can come;
            # the end waited for a record of it, 10 s, and the bag lacked the last step)
            if not self.recorder_behind():
                self.waiting_for_recorder = self.state_held = False
                self.publish_state()
        elif self.waiting_for_recorder and self.k >= self.n_steps:
            if self.recorded_k >= self.n_steps:
                self.waiting_for_recorder = False
                self.finish_run()

    def ready(self) -> bool:
        want = self.own.start_subscribers
        return self.recorder_ready and self.pub.get_subscription_count() >= want

    def start_if_ready(self) -> bool:
        """Publish step 0 once active and every expected subscriber is there; True once
        started."""
        if not self.started and self.active and self.ready():
            self.started = True
            self.started_at = time.monotonic()
            self.publish_state()
            return False  # just started: nothing else this call
        return self.started

    def heartbeat(self) -> None:
        if self.finished or self.realtime or not self.start_if_ready():
            return
        if self.waiting_for_recorder:
            return  # nothing lost: step k goes out when the recorder has caught up
        if time.monotonic() - self.sent_at > 0.2:
            self.heartbeats += 1
            self.publish_state()  # a lost message or a peer not up yet: say it again

    def on_command(self, msg: JointStateData) -> None:
        command = self.decoded(DriveCommand, msg, "drive_command")
        if command is None:
            return
        k = command.k
        if self.realtime:
            if not self.inbox.take(k, command.efforts, self.k, time.monotonic()):
                return  # a repeat, or a step long gone
            STEP_END.flush()
            if k - self.marker_k >= self.marker_every:
                self.marker_k = k
                # a MarkerArray costs ~0.25 ms to build and serialise: here, with step k's
                # command in, it delays nobody (single-process: the loop shares this thread)
                self.marker_pub.publish(self.markers(self.core.sample(), stamp_for_step(
                    self.k, self.rate_hz)))
            return
        if k != self.k or self.finished or not self.started:
            return  # a repeat of a step already taken
        self.inbox.latencies.append(time.monotonic() - self.sent_at)
        STEP_END.flush()
        self.advance(command.efforts)

    def tick(self) -> None:
        """Realtime: one step per timer period, with whatever command is current."""
        if self.finished or not self.start_if_ready():
            return
        STEP_END.flush()  # a command that did not come in time: the record goes out now
        if self.active and not self.guard.latch.faulted and self.quick_stop is None:
            newest = self.inbox.newest
            why = cell.drives_stop(self.deadline, self.k, None if newest is None else newest[0],
                                   self.guard.watchdog_steps, self.dt)
            if why is not None:
                self.begin_quick_stop(why)
        self.advance(self.current_command())

    def current_command(self) -> tuple[float, ...]:
        if self.quick_stop is not None and not self.guard.latch.faulted:
            return self.quick_stop_command()
        return self.guard.command(self.k, self.inbox.newest)  # stale or FAULT: torque-free

    # -- the drives' own quick stop (deadline monitor) ---------------------------------------
    @property
    def stop(self) -> StopTrack | None:
        """The quick stop's figures."""
        return None if self.quick_stop is None else self.quick_stop.track

    def begin_quick_stop(self, reason: str) -> None:
        x = self.core.sample().x
        self.quick_stop = BrakeStop(self.params, "plant_node", cell.DEADLINE, reason, self.k,
                                    (float(x[0]), float(x[1])))
        self.get_logger().error(f"STOP: {reason}: the drives stop by themselves (each damps its "
                                "joint), then hold; commands are no longer applied")
        self.diagnose()

    def quick_stop_command(self) -> tuple[float, ...]:
        brake, stop = self.quick_stop, self.stop
        assert brake is not None and stop is not None
        js = self.core.measure()  # the drives brake on their own encoders
        main, aux, news = brake.command(self.k, js.q, js.q_dot, js.phi, js.phi_dot,
                                        lambda: (float(js.x[0]), float(js.x[1])))
        if news:  # its first step, or at rest: the typed report
            self.report_stop(brake.record())
        if news == cell.AT_REST:
            self.get_logger().info(f"at rest at step {self.k}: {stop.time_s(self.dt):.3f} s, "
                                   f"{stop.distance_m() * 1e3:.1f} mm, peak torque "
                                   f"{stop.peak_torque_nm:.2f} N m: holding")
        return (*main, *aux)

    def advance(self, efforts: tuple[float, ...]) -> None:
        if self.k >= self.n_steps:
            if self.follow_recorder and self.recorded_k < self.n_steps:
                self.waiting_for_recorder = True  # lockstep ends when the bag has every step
                return
            self.finish_run()
            return
        if self.guard.latch.faulted or not self.active:
            efforts = (0.0, 0.0, 0.0, 0.0)  # FAULT, or the drives disabled (deactivated)
        elif any(abs(e) > lim for e, lim in zip(efforts, (self.core.limit, self.core.limit,
                                                           self.core.aux_limit,
                                                           self.core.aux_limit), strict=False)):
            self.clipped += 1  # the drive amplifier saturates it; counted
        self.core.step(efforts[:2], efforts[2:], self.dt)
        self.k += 1
        if self.recorder_behind():
            self.waiting_for_recorder = self.state_held = True  # on_recorder_progress sends k
            self.recorder_waits += 1
        else:
            self.publish_state()
        if self.k % max(1, self.n_steps // 10) == 0:
            self.get_logger().info(f"progress {self.k}/{self.n_steps}")

    def finish_run(self) -> None:
        STEP_END.flush()
        if not self.finished:
            self.finished = True
            self.loop_wall_s = time.monotonic() - self.started_at
            self.get_logger().info(f"done: {self.k} steps in {self.loop_wall_s:.3f} s")
            self.write_stats()

    def stats(self) -> dict[str, Any]:
        n = max(self.k, 1)
        # lockstep waits for every command; realtime: late = applied a period (or more) late,
        # missed = never arrived
        missed = max(0, self.k - self.inbox.received) if self.realtime else 0
        return {"steps": self.k, "loop_wall_s": self.loop_wall_s,
                "steps_per_s": self.k / self.loop_wall_s if self.loop_wall_s else 0.0,
                "latency_ms": self.inbox.latency_ms(),
                "late_fraction": self.inbox.late / n, "missed_fraction": missed / n,
                "heartbeats": self.heartbeats, "recorder_waits": self.recorder_waits,
                "rejected": dict(self.rejected),
                "clipped_commands": self.clipped, "fault": self.guard.latch.reason,
                "end_stops": self.core.end_stops,
                "stop": None if self.quick_stop is None else self.stop_figures()}

    def stop_figures(self) -> dict[str, Any]:
        """The quick stop's typed record (core/cell.py), and where it came to rest."""
        assert self.quick_stop is not None
        rest = self.quick_stop.track.rest_x
        return {**self.quick_stop.record().as_dict(),
                "rest_x": None if rest is None else list(rest)}

    def write_stats(self) -> None:
        path = self.own.stats_file
        if path:
            with open(path, "w") as fh:
                json.dump(self.stats(), fh, indent=2)

    def done(self) -> bool:
        return self.finished and self.own.exit_when_done

    def diagnose(self) -> None:
        s = self.stats()
        fault = self.guard.latch.reason
        stop = self.stop.reason if self.stop else None
        values = {"step": self.k, "latency p99 ms": s["latency_ms"]["p99"],
                  "late fraction": s["late_fraction"], "missed fraction": s["missed_fraction"]}
        if self.quick_stop is not None:
            values.update(self.quick_stop.track.values(self.dt))
            values["stop cause"] = self.quick_stop.cause
        self.publish_diagnostics(ERROR if fault or stop else OK,
                                 f"FAULT: {fault}" if fault else f"STOP: {stop}" if stop else
                                 ("running" if not self.finished else "done"), values)


def main() -> int:
    return run_node(PlantNode, drain_s=0.2)


if __name__ == "__main__":
    raise SystemExit(main())
