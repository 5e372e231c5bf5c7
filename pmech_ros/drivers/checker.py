"""`pmech check-driver`: the controller side of the cell against a drive driver that is
running, to tell its author whether it follows msg_docs/ (the judgements: core/conformance.py).

Phases, one state at a time (1 kHz: about 3 s in all):

1. listen: states only, no command (names, stamps, units, the loop's closure);
2. zero: each state answered with zero torque (the effort must be 0);
3. echo: each state answered at once with small torques, distinct from step to step
   (``--probe-torque``, 0.05 N m by default: a real mechanism barely moves), so the effort of
   the next state says which command was applied in which step;
4. slack: the same, answered 0.25, 0.5, 0.75 of a period late: how much of the period the
   driver's round trip leaves (the on-time fraction per hold-back);
5. stale: no command at all: within the watchdog the last command's torque must be gone,
   the drives braking (every joint's effort against its motion: their own stop) or
   torque-free;
6. rearm: the driver's ``~/rearm`` service called, then answered again: still applied?

A lifecycle driver found unconfigured or inactive is brought up for the check and put back.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import rclpy
from lifecycle_msgs.msg import Transition
from rclpy.context import Context
from rclpy.qos import QoSProfile, qos_check_compatible
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ..core import conformance as C
from ..core.kinematics import Geometry
from ..core.monitors import LATE, ON_TIME, UNMATCHED, EchoMonitor
from ..core.params import Params
from ..interfaces.cdr import JointStateData
from ..interfaces.layouts import DriveCommand
from ..interfaces.stamps import step_of_ns
from ..nodes.common import take_joints
from ..nodes.qos import LOOP_QOS, LOOP_SUB_QOS_REALTIME, RECORDER_QOS
from ..rt.env import localhost_here

PHASES = (("listen", 300), ("zero", 300), ("echo", 500), ("slack 0.25", 250),
          ("slack 0.5", 250), ("slack 0.75", 250), ("stale", 0), ("rearm", 300), ("done", 0))
DISCOVERY_S = 10.0  # how long a lifecycle driver's services may take to be seen
UNKNOWN = "_NODE_NAME_UNKNOWN_"  # what the graph says of a node it does not know yet
PATTERN = (1.0, -1.0, 0.5, -0.5, 0.25, -0.25, 0.75)  # consecutive commands all differ


@dataclass
class Record:
    names: list[tuple[list[str], int, int, int]] = field(default_factory=list)
    stamps: list[int] = field(default_factory=list)
    arrivals: list[float] = field(default_factory=list)
    positions: list[tuple[float, ...]] = field(default_factory=list)
    velocities: list[tuple[float, ...]] = field(default_factory=list)
    zero_echoes: list[tuple[float, ...]] = field(default_factory=list)
    commands: list[tuple[float, ...]] = field(default_factory=list)
    echoes: list[tuple[float, ...]] = field(default_factory=list)
    replies: list[float] = field(default_factory=list)
    last_command_at: float = 0.0
    last_command: tuple[float, ...] | None = None
    released_at: float | None = None  # the first state without the last command's torque
    released_how: str | None = None  # braking, or torque-free


class Checker:
    def __init__(self, params: Params, namespace: str = "", probe_torque: float = 0.05,
                 domain_id: int | None = None):
        localhost_here()
        self.params = params
        self.rate_hz = float(params.simulation.rate_hz)
        self.period = 1.0 / self.rate_hz
        self.geom = Geometry.from_params(params)
        self.probe = probe_torque
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id)
        ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
        self.node = rclpy.create_node("pmech_check_driver", namespace=ns, context=self.context)
        self.pub = self.node.create_publisher(JointState, "drive_command", LOOP_QOS)
        self.node.create_subscription(JointState, "joint_states", self.on_state,
                                      LOOP_SUB_QOS_REALTIME, raw=True)
        self.executor = executor_for(self.context)
        self.executor.add_node(self.node)
        self.record = Record()
        self.phase = 0
        self.in_phase = 0
        self.echo = EchoMonitor()
        self.echo_counts: dict[str, dict[str, int]] = {}
        self.rejected: list[str] = []
        self.stale_started: float | None = None

    # -- the loop --------------------------------------------------------------------------
    def command_for(self, k: int) -> tuple[float, float, float, float]:
        a = self.probe
        return tuple(a * PATTERN[(k + 2 * j) % len(PATTERN)] for j in range(4))  # type: ignore

    def on_state(self, data: bytes) -> None:
        now = time.monotonic()
        try:
            msg = take_joints(data)
        except Exception as e:  # a message that does not deserialise: said, not fatal
            self.rejected.append(str(e))
            return
        self.take(msg, now)

    def take(self, msg: JointStateData, now: float) -> None:
        r = self.record
        r.names.append((list(msg.name), len(msg.position), len(msg.velocity), len(msg.effort)))
        r.stamps.append(msg.stamp_ns)
        r.arrivals.append(now)
        by_name = dict(zip(msg.name, range(len(msg.name)), strict=False))
        try:
            idx = [by_name[n] for n in C.JOINT_NAMES]
            pos = tuple(msg.position[i] for i in idx)
            vel = tuple(msg.velocity[i] for i in idx)
            eff = tuple(msg.effort[i] for i in idx) if len(msg.effort) == 4 else None
        except (KeyError, IndexError):
            return  # names or lengths wrong: judged from r.names
        r.positions.append(pos)
        r.velocities.append(vel)
        k = step_of_ns(msg.stamp_ns, self.rate_hz)
        name, steps = PHASES[self.phase]
        if eff is not None and name != "listen":
            last_class = None
            for _, c in self.echo.states(k, eff):
                counts = self.echo_counts.setdefault(name, {})
                counts[c] = counts.get(c, 0) + 1
                last_class = c
            if name == "zero" and self.in_phase > 2:
                r.zero_echoes.append(eff)
            # the units' scale from the steps applied in their own step, or not matched at
            # all (a driver in other units matches none): a late one pairs another command
            if name == "echo" and k - 1 in self.echo.commands and \
                    last_class in (ON_TIME, UNMATCHED):
                r.commands.append(self.echo.commands[k - 1])
                r.echoes.append(eff)
            if name == "stale" and r.released_at is None:
                how = C.released(eff, vel, r.last_command)
                if how is not None:
                    r.released_at, r.released_how = now, how
        self.in_phase += 1
        if name in ("stale", "done"):
            return
        if name != "listen":
            self.answer(k, name, now)
        if self.in_phase >= steps:
            self.next_phase()

    def answer(self, k: int, name: str, received: float) -> None:
        cmd = (0.0, 0.0, 0.0, 0.0) if name == "zero" else self.command_for(k)
        if name.startswith("slack"):
            until = received + float(name.split()[1]) * self.period
            while time.monotonic() < until:
                pass  # a precise hold-back (a sleep overshoots by ~60 us)
        self.echo.sent(k, cmd)
        self.pub.publish(DriveCommand(k, cmd[:2], cmd[2:]).encode(self.rate_hz))
        self.record.replies.append(time.monotonic() - received)
        self.record.last_command_at = time.monotonic()
        self.record.last_command = cmd

    def next_phase(self) -> None:
        self.phase = min(self.phase + 1, len(PHASES) - 1)
        self.in_phase = 0
        self.echo = EchoMonitor()  # each phase judged by itself
        if PHASES[self.phase][0] == "stale":
            self.stale_started = time.monotonic()

    # -- running it ------------------------------------------------------------------------
    def spin_until(self, done: Callable[[], bool], timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not done():
            if time.monotonic() > end:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def driver_node(self) -> str | None:
        infos = self.node.get_publishers_info_by_topic(self.node.resolve_topic_name(
            "joint_states"))
        names = [i.node_name for i in infos if i.node_name != self.node.get_name()]
        return names[0] if len(names) == 1 else None

    def qos_check(self) -> C.Check:
        topic_js = self.node.resolve_topic_name("joint_states")
        topic_cmd = self.node.resolve_topic_name("drive_command")
        # the graph may show an endpoint a while after its first message (a busy machine)
        self.spin_until(lambda: self.node.count_subscribers(topic_cmd) >= 2, 5.0)
        pubs = [i for i in self.node.get_publishers_info_by_topic(topic_js)
                if i.node_name != self.node.get_name()]
        subs = [i for i in self.node.get_subscriptions_info_by_topic(topic_cmd)
                if i.node_name != self.node.get_name()]
        if not pubs or not subs:
            return C.Check("QoS", C.FAIL, f"{len(pubs)} joint_states publishers, {len(subs)} "
                           "drive_command subscriptions besides this checker")
        # what the graph reports, as profiles of the policies the contract sets (its deadline
        # and liveliness fields come back as 'infinite' and would not compare)
        pub, sub = (QoSProfile(history=i.qos_profile.history, depth=max(i.qos_profile.depth, 1),
                               reliability=i.qos_profile.reliability,
                               durability=i.qos_profile.durability) for i in (pubs[0], subs[0]))
        compatible = {}
        for label, offered, requested in (
                ("joint_states to the loop's nodes", pub, LOOP_SUB_QOS_REALTIME),
                ("joint_states to the recorder", pub, RECORDER_QOS["loop"]),
                ("drive_command from the supervisor", LOOP_QOS, sub)):
            ok, why = qos_check_compatible(offered, requested)
            compatible[label] = (ok.name != "ERROR", why)
        return C.qos(pub.reliability.name, sub.reliability.name, compatible)

    def call_rearm(self, driver: str) -> tuple[bool, str] | None:
        client = self.node.create_client(Trigger, f"{driver}/rearm")
        if not self.spin_until(client.service_is_ready, 3.0):
            return None
        future = client.call_async(Trigger.Request())
        self.spin_until(future.done, 3.0)
        if not future.done():
            return None
        res = future.result()
        return bool(res.success), str(res.message)

    def bring_up(self, driver: str) -> str | None:
        """A lifecycle driver that is not active: configured and activated for the check
        (its step 0 then), and put back after it (``put_back``). What was done, or None."""
        from ..nodes.manager import LifecycleError, Manager
        self.manager = Manager(self.node.get_namespace(), self.rate_hz, (driver,))
        # a driver started a moment ago (a script starts it and the check at once) can take
        # seconds to be discovered on a busy machine (beside CPU hogs its service was not
        # seen within 2 s): its lifecycle service, or else its states, within DISCOVERY_S
        client = self.manager.change[driver]
        if not self.spin_until(lambda: client.service_is_ready() or bool(self.record.stamps),
                               DISCOVERY_S) or self.record.stamps:
            return None  # no lifecycle driver, or active after all (nothing to bring up)
        was = self.manager.state(driver)
        if was not in ("unconfigured", "inactive"):
            # active (its states were only slow to come), or a state this check does not
            # change ("unknown", finalized): nothing brought up, and nothing to put back (an
            # active driver was deactivated after the check)
            return None
        try:
            if was == "unconfigured":
                self.manager.transition(driver, Transition.TRANSITION_CONFIGURE, "configure")
            if was in ("unconfigured", "inactive"):
                self.manager.transition(driver, Transition.TRANSITION_ACTIVATE, "activate")
        except LifecycleError as e:
            return f"could not bring {driver} up: {e}"
        self.restore = (driver, was)
        return f"{driver} was {was}: brought up for the check"

    def put_back(self) -> None:
        restore = getattr(self, "restore", None)
        if restore is None:
            return
        driver, was = restore
        from ..nodes.manager import LifecycleError
        try:
            self.manager.transition(driver, Transition.TRANSITION_DEACTIVATE, "deactivate")
            if was == "unconfigured":
                self.manager.transition(driver, Transition.TRANSITION_CLEANUP, "cleanup")
        except LifecycleError:
            pass  # said by the driver's own log; the check's result stands

    def run(self, driver_node: str = "drive_driver") -> list[C.Check]:
        checks: list[C.Check] = []
        started = time.monotonic()
        if not self.spin_until(lambda: len(self.record.stamps) > 0, 2.0):
            done = self.bring_up(driver_node)
            if done is not None:
                checks.append(C.Check("lifecycle", C.PASS if "brought up" in done else C.FAIL,
                                      done))
        if not self.spin_until(lambda: len(self.record.stamps) > 0, 5.0):
            return checks + [C.Check("joint_states", C.FAIL, f"no joint_states within "
                                     f"{time.monotonic() - started:.0f} s: is the driver "
                                     "running and active (its lifecycle state)?")]
        checks.append(self.qos_check())
        watchdog = float(self.params.supervisor.watchdog_s)
        until_stale = [n for n, _ in PHASES].index("stale")
        if not self.spin_until(lambda: self.phase >= until_stale, 10.0):
            checks.append(C.Check("states", C.FAIL, f"the states stopped in phase "
                                  f"{PHASES[self.phase][0]}"))
        self.spin_until(lambda: False, 3 * watchdog + 0.1)  # stale: no command at all
        # (the graph may name an endpoint's node only a while after it is seen)
        self.spin_until(lambda: self.driver_node() not in (None, UNKNOWN), 2.0)
        driver = self.driver_node()
        rearm_answer = self.call_rearm(driver) if driver not in (None, UNKNOWN) else None
        self.next_phase()  # rearm: answered again
        self.spin_until(lambda: PHASES[self.phase][0] == "done", 5.0)
        r = self.record
        n = len(r.stamps)
        checks.append(C.names(r.names))
        checks.append(C.stamps(r.stamps, r.arrivals, self.rate_hz))
        checks.append(C.units_and_ranges(self.geom, r.positions, r.velocities))
        checks.append(C.zero_command(r.zero_echoes))
        echo = self.echo_counts.get("echo", {})
        counts = {c: echo.get(c, 0) for c in ("on time", "late", "torque-free", "missing",
                                              "unmatched")}
        checks.append(C.effort_echo(counts, C.effort_ratio(r.commands, r.echoes)))
        slack = {0.0: self._on_time("echo")}
        for name, _ in PHASES:
            if name.startswith("slack"):
                slack[float(name.split()[1]) * self.period] = self._on_time(name)
        checks.append(C.latency(r.replies, slack, self.period))
        checks.append(C.stale_command(self.stale_started or r.last_command_at,
                                      r.released_at, watchdog, self.period,
                                      r.released_how))
        checks.append(C.rearm(rearm_answer, self._applied("rearm"), self._applied("echo")))
        checks = C.not_judged_without_steps(checks)
        if self.rejected:
            checks.append(C.Check("messages", C.FAIL, f"{len(self.rejected)} of {n} states "
                                  f"did not deserialise: {self.rejected[0]}"))
        return checks

    def _applied(self, phase: str) -> float:
        """The share of a phase's commands the driver applied, in their step or late."""
        return self._share(phase, ON_TIME, LATE)

    def _on_time(self, phase: str) -> float:
        """The share of a phase's commands applied in their own step."""
        return self._share(phase, ON_TIME)

    def _share(self, phase: str, *classes: str) -> float:
        """The share of a phase's answered steps whose echo is in ``classes`` (NaN: none). A
        step this checker sent nothing for (a busy machine) says nothing of the driver."""
        c = self.echo_counts.get(phase, {})
        n = C.answered(c)
        return sum(c.get(k, 0) for k in classes) / n if n else math.nan

    def close(self) -> None:
        self.put_back()
        if getattr(self, "manager", None) is not None:
            self.manager.close()
        self.executor.shutdown()
        self.node.destroy_node()
        if self.context.ok():
            rclpy.shutdown(context=self.context)


def executor_for(context: Context) -> Any:
    """The cell's executor choice (EventsExecutor where rclpy has it) in this context."""
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    except Exception:  # older rclpy
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)
