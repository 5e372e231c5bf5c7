"""plant_node: the simulated mechanism (the stand-in for the real drives and encoders).

Lockstep: publishes the state of step k, waits for the ``drive_command`` stamped k, integrates
one step and publishes step k + 1 (and ``clock``); simulated time advances only then. Until
the loop has started it re-sends the current state every 0.2 s (a heartbeat), so nobody
waits on a message lost before discovery finished. Realtime: steps on a wall timer at the loop
rate and holds the last command (zero-order hold); late and missed commands are counted and
the state-to-command latency is measured. Either way a command older than
``supervisor.watchdog_s`` is dropped: the drives go torque-free, never hold an old torque.
"""

from __future__ import annotations

import json
import time
from typing import Any

from geometry_msgs.msg import Point, PointStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, ColorRGBA, Empty, Header, Int64
from visualization_msgs.msg import Marker, MarkerArray

from ..core import kinematics as kin
from ..core import simulation as sim
from ..core import trajectory as traj
from ..core.plant import Plant, initial_state
from ..core.scalar import Model
from ..core.simulation import ns_of_step, step_of_ns
from . import cdr
from .cdr import JointStateData
from .common import (JOB_QOS, ERROR, JOINTS, LOOP_QOS, OK, VIEW_QOS, BadMessage, PmechNode,
                     read_joints, run_node, stamp_for_step)

FRAME = "pmech_base"
# Lockstep back-pressure: the recorder takes loop messages from the publishers' history
# (LOOP_QOS depth 1000); the plant waits while the recorder is more than half of that behind.
RECORDER_MAX_LAG = LOOP_QOS.depth // 2


class LatencyHistogram:
    """State-to-command latencies in 10 us bins up to 1 s (overflow in the last bin) and the
    exact maximum: constant memory however long the run (a list grew 31 MB in 10 min)."""

    BIN_S = 1e-5

    def __init__(self) -> None:
        self.counts = [0] * 100_001
        self.n = 0
        self.max_s = 0.0

    def append(self, dt: float) -> None:
        self.counts[min(int(dt / self.BIN_S), 100_000)] += 1
        self.n += 1
        self.max_s = max(self.max_s, dt)

    def quantile_ms(self, f: float) -> float:
        if not self.n:
            return float("nan")
        target, seen = f * (self.n - 1), 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen > target:
                return (i + 0.5) * self.BIN_S * 1e3
        return self.max_s * 1e3

    def max_ms(self) -> float:
        return self.max_s * 1e3 if self.n else float("nan")


def linkage_markers(geom: kin.Geometry, q: Any, x: Any, stamp: Any) -> MarkerArray:
    """The linkage D-B-A-E-C (line strip), its joints (spheres) and the beam F-A."""
    header = Header(stamp=stamp, frame_id=FRAME)
    b, e = kin.elbows(geom, q)
    d, c = geom.bases
    f = geom.laser_mirror
    points = [Point(x=float(p[0]), y=float(p[1])) for p in (d, b, x, e, c)]

    def marker(i: int, kind: int, pts: list[Point], rgba: tuple[float, ...], size: float
               ) -> Marker:
        m = Marker(header=header, ns="pmech", id=i, type=kind, action=Marker.ADD, points=pts,
                   color=ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]))
        m.scale.x = m.scale.y = m.scale.z = size
        m.pose.orientation.w = 1.0
        return m

    beam = [Point(x=float(f[0]), y=float(f[1])), Point(x=float(x[0]), y=float(x[1]))]
    return MarkerArray(markers=[marker(0, Marker.LINE_STRIP, points, (0.2, 0.4, 0.9, 1.0), 0.02),
                                marker(1, Marker.SPHERE_LIST, points, (0.9, 0.5, 0.1, 1.0), 0.04),
                                marker(2, Marker.LINE_LIST, beam, (1.0, 0.0, 0.0, 0.8), 0.005)])


class PlantNode(PmechNode):
    def __init__(self, **kw: Any):
        super().__init__("plant_node", extra=(
            ("start_subscribers", 0, "joint_states subscribers to wait for before step 0"),
            ("exit_when_done", True, "exit after simulation.duration_s"),
            ("stats_file", "", "write timing statistics (JSON) here at the end"),
            ("wait_for_recorder", False, "start only after recorder/ready; lockstep: stay "
             "within RECORDER_MAX_LAG steps of recorder/progress"),
            ("clock_rate_hz", 100.0, "clock publication rate in simulated time (0: every step)")),
            **kw)
        p = self.params
        law = traj.from_params(p)
        self.n_steps, _ = sim.steps_for(p, law)
        ref0 = traj.reference(Model(p), law, 0.0)
        x0, v0 = initial_state(p, ref0.x, ref0.x_dot)
        self.core = Plant(p, x0, v0)
        self.geom = kin.Geometry.from_params(p)
        self.realtime = p["simulation.timing"] == "realtime"
        self.watchdog_steps = max(1, int(round(p["supervisor.watchdog_s"] * self.rate_hz)))
        self.k = 0
        self.started = False
        self.started_at = self.loop_wall_s = 0.0
        self.finished = False
        self.exit_code = 0
        self.command: tuple[int, tuple[float, ...]] | None = None  # (step, efforts)
        self.sent_at = 0.0
        self.latencies = LatencyHistogram()
        self.late = self.heartbeats = self.received = 0
        self.sent_times: dict[int, float] = {}  # realtime: when each step's state went out
        self.marker_every = max(1, int(self.rate_hz // 30))
        self.marker_k = -self.marker_every  # realtime: step of the last markers
        clock_hz = float(self.get_parameter("clock_rate_hz").value)
        # /clock is for sim-time tools; the loop keys on header stamps, so 100 Hz is plenty and
        # saves a DDS publish per step (what `ros2 bag play --clock` does by default, too)
        self.clock_every = max(1, int(round(self.rate_hz / clock_hz))) if clock_hz > 0 else 1
        self.pub = self.create_publisher(JointState, "joint_states", LOOP_QOS)
        clock_topic = "/clock" if self.get_namespace() == "/" else "clock"
        self.clock_pub = self.create_publisher(Clock, clock_topic, LOOP_QOS)
        self.point_pub = self.create_publisher(PointStamped, "output_point", LOOP_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, "markers", VIEW_QOS)
        self.subscribe_joints("drive_command", self.on_command)
        self.recorder_ready = not bool(self.get_parameter("wait_for_recorder").value)
        self.create_subscription(Bool, "recorder/ready", self.on_recorder_ready, JOB_QOS)
        self.recorded_k = -1  # recorder/progress: newest step recorded on every loop topic
        self.waiting_for_recorder = False
        self.follow_recorder = not self.realtime and not self.recorder_ready
        self.recorder_waits = 0
        self.create_subscription(Int64, "recorder/progress", self.on_recorder_progress,
                                 VIEW_QOS)
        self.create_subscription(Empty, "rearm", self.on_rearm, JOB_QOS)
        self.fault: str | None = None
        self.clipped = 0
        self.create_timer(0.005, self.check_publishers)
        self.create_timer(0.2, self.heartbeat)
        self.create_timer(0.5, self.diagnose)
        if self.realtime:
            self.create_timer(self.dt, self.tick)
        self.get_logger().info(f"{self.n_steps} steps at {self.rate_hz:g} Hz, "
                               f"{'realtime' if self.realtime else 'lockstep'}")

    # -- publishing ------------------------------------------------------------------------
    def publish_state(self) -> None:
        js = self.core.sample()
        stamp = stamp_for_step(self.k, self.rate_hz)
        t_ns = ns_of_step(self.k, self.rate_hz)
        self.pub.publish(cdr.encode(t_ns, JOINTS, (*js.q, *js.phi), (*js.q_dot, *js.phi_dot),
                                    (*js.effort_main, *js.effort_aux)))
        self.point_pub.publish(cdr.encode_point(t_ns, FRAME, float(js.x[0]), float(js.x[1])))
        if self.k % self.clock_every == 0:
            self.clock_pub.publish(Clock(clock=stamp))
        if self.k % self.marker_every == 0 and not self.realtime:
            self.marker_pub.publish(self.markers(js, stamp))
        self.sent_at = time.monotonic()
        if self.realtime:
            self.sent_times[self.k] = self.sent_at
            self.sent_times.pop(self.k - 1000, None)

    def markers(self, js: Any, stamp: Any) -> MarkerArray:
        return linkage_markers(self.geom, js.q, js.x, stamp)

    # -- stepping --------------------------------------------------------------------------
    def check_publishers(self) -> None:
        """Two publishers on drive_command would mix commands: fault, torque-free."""
        if self.waiting_for_recorder and self.count_publishers("recorder/progress") == 0:
            self.get_logger().warn("recorder gone: not waiting for it any more")
            self.follow_recorder = False
            self.waiting_for_recorder = False
            if self.k >= self.n_steps:
                self.finish_run()
            else:
                self.publish_state()
        n = self.count_publishers("drive_command")
        if n > 1 and self.fault is None:
            self.fault = f"{n} publishers on drive_command"
            self.get_logger().error(f"FAULT: {self.fault}: drives torque-free until re-armed")

    def on_rearm(self, msg: Empty) -> None:
        if self.fault is not None and self.count_publishers("drive_command") <= 1:
            self.get_logger().info(f"re-armed after FAULT ({self.fault})")
            self.fault = None

    def on_recorder_ready(self, msg: Bool) -> None:
        self.recorder_ready = self.recorder_ready or msg.data

    def recorder_behind(self) -> bool:
        """Lockstep with a recorder: is it too far behind to take another step now?"""
        return self.follow_recorder and self.k - self.recorded_k > RECORDER_MAX_LAG

    def on_recorder_progress(self, msg: Int64) -> None:
        self.recorded_k = max(self.recorded_k, msg.data)
        if self.waiting_for_recorder and self.k >= self.n_steps:
            if self.recorded_k >= self.n_steps:
                self.waiting_for_recorder = False
                self.finish_run()
        elif self.waiting_for_recorder and not self.recorder_behind():
            self.waiting_for_recorder = False
            self.publish_state()

    def ready(self) -> bool:
        want = int(self.get_parameter("start_subscribers").value)
        return self.recorder_ready and self.pub.get_subscription_count() >= want

    def start_if_ready(self) -> bool:
        """Publish step 0 once every expected subscriber is there; True once started."""
        if not self.started and self.ready():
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
        try:
            f = read_joints(msg, JOINTS, ("effort",))
        except BadMessage as e:
            self.reject("drive_command", str(e))
            return
        k = step_of_ns(msg.stamp_ns, self.rate_hz)
        if self.realtime:
            sent = self.sent_times.pop(k, None)
            if sent is None:
                return  # a repeat, or a step long gone
            self.latencies.append(time.monotonic() - sent)
            self.received += 1
            if k != self.k:
                self.late += 1  # the next tick came first: held one period (zero-order hold)
            if self.command is None or k > self.command[0]:
                self.command = (k, tuple(f["effort"]))
            if k - self.marker_k >= self.marker_every:
                self.marker_k = k
                # a MarkerArray costs ~0.25 ms to build and serialise: here, with step k's
                # command in, it delays nobody (single-process: the loop shares this thread)
                self.marker_pub.publish(self.markers(self.core.sample(), stamp_for_step(
                    self.k, self.rate_hz)))
            return
        if k != self.k or self.finished or not self.started:
            return  # a repeat of a step already taken
        self.latencies.append(time.monotonic() - self.sent_at)
        self.advance(tuple(f["effort"]))

    def tick(self) -> None:
        """Realtime: one step per timer period, with whatever command is current."""
        if self.finished or not self.start_if_ready():
            return
        self.advance(self.current_command())

    def current_command(self) -> tuple[float, ...]:
        if self.command is None or self.k - self.command[0] > self.watchdog_steps:
            return (0.0, 0.0, 0.0, 0.0)  # watchdog: torque-free
        return self.command[1]

    def advance(self, efforts: tuple[float, ...]) -> None:
        if self.k >= self.n_steps:
            if self.follow_recorder and self.recorded_k < self.n_steps:
                self.waiting_for_recorder = True  # lockstep ends when the bag has every step
                return
            self.finish_run()
            return
        if self.fault is not None:
            efforts = (0.0, 0.0, 0.0, 0.0)
        elif any(abs(e) > lim for e, lim in zip(efforts, (self.core.limit, self.core.limit,
                                                           self.core.aux_limit,
                                                           self.core.aux_limit))):
            self.clipped += 1  # the drive amplifier saturates it; counted
        self.core.step(efforts[:2], efforts[2:], self.dt)
        self.k += 1
        if self.recorder_behind():
            self.waiting_for_recorder = True  # on_recorder_progress publishes step k
            self.recorder_waits += 1
        else:
            self.publish_state()
        if self.k % max(1, self.n_steps // 10) == 0:
            self.get_logger().info(f"progress {self.k}/{self.n_steps}")

    def finish_run(self) -> None:
        if not self.finished:
            self.finished = True
            self.loop_wall_s = time.monotonic() - self.started_at
            self.get_logger().info(f"done: {self.k} steps in {self.loop_wall_s:.3f} s")
            self.write_stats()

    def stats(self) -> dict[str, Any]:
        lat = self.latencies
        q = lat.quantile_ms
        n = max(self.k, 1)
        # lockstep waits for every command; realtime: late = applied a period (or more) late,
        # missed = never arrived
        missed = max(0, self.k - self.received) if self.realtime else 0
        return {"steps": self.k, "loop_wall_s": self.loop_wall_s,
                "steps_per_s": self.k / self.loop_wall_s if self.loop_wall_s else 0.0,
                "latency_ms": {"p50": q(0.5), "p99": q(0.99), "max": lat.max_ms()},
                "late_fraction": self.late / n, "missed_fraction": missed / n,
                "heartbeats": self.heartbeats, "recorder_waits": self.recorder_waits,
                "rejected": dict(self.rejected),
                "clipped_commands": self.clipped, "fault": self.fault,
                "end_stops": self.core.end_stops}

    def write_stats(self) -> None:
        path = str(self.get_parameter("stats_file").value)
        if path:
            with open(path, "w") as fh:
                json.dump(self.stats(), fh, indent=2)

    def done(self) -> bool:
        return self.finished and bool(self.get_parameter("exit_when_done").value)

    def diagnose(self) -> None:
        s = self.stats()
        self.publish_diagnostics(ERROR if self.fault else OK,
                                 f"FAULT: {self.fault}" if self.fault else
                                 ("running" if not self.finished else "done"),
                                 {"step": self.k, "latency p99 ms": s["latency_ms"]["p99"],
                                  "late fraction": s["late_fraction"],
                                  "missed fraction": s["missed_fraction"]})


def main() -> int:
    return run_node(PlantNode, drain_s=0.2)


if __name__ == "__main__":
    raise SystemExit(main())
