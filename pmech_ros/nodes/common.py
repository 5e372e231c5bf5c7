"""What every pmech node shares: parameters from the one schema, raw JointState takes,
rejection counters, diagnostics, and the spin loop (executor choice, GC, signals).

Nodes only translate messages and parameters; all computation is in ``pmech_ros.core``.
"""

from __future__ import annotations

import faulthandler
import math
import os
import re
import signal
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Empty
from std_srvs.srv import Trigger

from ..core import params as P
from ..core.safety import peer_stale
from ..core.params import Params
from ..core.trajectory import PathError
from ..interfaces.cdr import JointStateData
from ..core.cell import StopRecord
from ..interfaces.layouts import BadMessage, StopReport, decode_joint_state
from ..interfaces.stamps import ns_of_step, split_ns, step_of_ns
from ..rt import stall_dump
from ..rt.affinity import cpu_list, pin_process
from ..rt.env import TRANSPORTS, tame_gc
from ..rt.fifo_guard import DROPPED, FifoGuard
from ..rt.proc import thread_ids
from . import TEARDOWN_MARK
from .intra import INTRA, STEP_END, LoopPublisher
from .log import NodeLogger
from .qos import JOB_QOS, LOOP_QOS, LOOP_SUB_QOS, LOOP_SUB_QOS_REALTIME, VIEW_QOS

__all__ = ["STEP_END"]  # the nodes' import of it


def message_class(msgtype: str) -> Any:
    """The Python class of ``pkg/msg/Type`` (None if that package is not installed)."""
    import importlib
    pkg, _, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError):
        return None


def stamp_of(ns: int) -> Time:
    sec, nanosec = split_ns(ns)
    return Time(sec=sec, nanosec=nanosec)


def ns_of(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def step_of(stamp: Time, rate_hz: float) -> int:
    return step_of_ns(ns_of(stamp), rate_hz)


def stamp_for_step(k: int, rate_hz: float) -> Time:
    return stamp_of(ns_of_step(k, rate_hz))


def joint_state(names: Sequence[str], stamp: Time, position: Iterable[float] = (),
                velocity: Iterable[float] = (), effort: Iterable[float] = ()) -> JointState:
    """An rclpy JointState (the baselines and tests; the loop sends raw CDR)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


def take_joints(data: bytes) -> JointStateData:
    """A JointState taken raw: decoded by interfaces.cdr, or by rclpy if it is in another
    encoding; BadMessage if it does not deserialise."""
    try:
        return decode_joint_state(data)
    except BadMessage:
        if data[:2] == b"\x00\x01":
            raise  # little-endian XCDR1 but malformed
    from rclpy.serialization import deserialize_message
    try:
        m = deserialize_message(data, JointState)  # another encoding: rclpy reads it
    except Exception as e:  # rclpy raises several kinds on bad bytes
        raise BadMessage(f"malformed JointState ({len(data)} bytes): {e}") from None
    return JointStateData(ns_of(m.header.stamp), m.header.frame_id, list(m.name),
                          tuple(m.position), tuple(m.velocity), tuple(m.effort))


def params_files(argv: Sequence[str]) -> list[str]:
    """The ``--params-file`` arguments of a ROS command line (inside ``--ros-args``)."""
    out, in_ros = [], False
    items = iter(argv)
    for a in items:
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a == "--params-file":
            out.append(next(items, ""))
    return out


def descriptor(spec: P.Spec) -> ParameterDescriptor:
    unit = f" [{spec.unit}]" if spec.unit else ""
    extra = f" one of {', '.join(spec.choices)}" if spec.choices else ""
    # dynamic typing: a YAML "7" for a float must reach our checker (which accepts it), not
    # be refused by rcl; the type is enforced by P.check_value with the key in the message
    return ParameterDescriptor(name=spec.name, dynamic_typing=True,
                               description=f"({spec.kind}) {spec.description}{unit}{extra}",
                               read_only=not spec.runtime)


class PmechNode(Node):
    """A node with every pmech parameter declared from the schema, checked at start.

    A bad value raises ``P.ConfigError`` naming the parameter, so the node stops at start.
    Read-only parameters (geometry, limits, watchdogs, ...) cannot change while it runs;
    ``runtime`` ones may, and are re-validated first (then ``on_params`` applies them).
    """

    def __init__(self, name: str, **kw: Any):
        # rcl ignores keys of a params file that no node declares: check them as the CLI does
        # (a typo'd `mas: 50.0` would otherwise leave dynamics.mass at 7.0 without a word)
        argv = list(kw.get("cli_args") or [])
        if kw.get("use_global_arguments", True):
            argv += sys.argv
        for path in params_files(argv):
            P.load_file(path, node=name)
        super().__init__(name, **kw)
        self.cell_specs = P.cell_specs_of(name)  # only the sections this node reads
        for spec in self.cell_specs:
            self.declare_parameter(spec.name, spec.default, descriptor(spec))
        own = P.NODE_PARAMS.get(name, P.NodeCommon)
        for spec in P.node_specs(name):
            self.declare_parameter(spec.name, spec.default, descriptor(spec))
        self.node_params = P.resolve_node(own, {s.name: self._value(s.name)
                                                for s in P.node_specs(name)})
        cpus = self.node_params.cpu_affinity
        if cpus:
            try:
                pinned = pin_process(cpus)
            except ValueError as e:
                raise P.ConfigError(f"node parameter 'cpu_affinity' = {e}") from None
            if pinned:
                self.get_logger().info(f"process on CPU {cpu_list(pinned)} (cpu_affinity)")
            else:
                self.get_logger().warn(f"cpu_affinity {cpus} not applied: no CPU affinity "
                                       "on this platform")
        priority = self.node_params.realtime_priority
        if priority:
            why = raise_priority(priority, lambda reason: self.get_logger().error(
                f"realtime_priority {priority} {DROPPED}: {reason}"))
            if why:
                self.get_logger().warn(f"realtime_priority {priority} not applied ({why}): "
                                       "normal scheduling, expect more latency under load")
        self.params = self._resolve()
        self.rate_hz = float(self.params.simulation.rate_hz)
        self.dt = self.params.dt
        self.realtime = self.params.realtime
        self.loop_sub_qos = LOOP_SUB_QOS_REALTIME if self.realtime else LOOP_SUB_QOS
        self.rejected: dict[str, int] = {}
        self._last_log: dict[str, float] = {}
        self.add_on_set_parameters_callback(self._on_set)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", VIEW_QOS)

    def get_logger(self) -> Any:
        """rclpy's logger without its per-call caller search (nodes/log.py): a line costs
        ~20 us, not 0.5-1 ms, and the process's first not 44-62 ms (~1 s on a slow host: a
        controller's first line, its ~/stop answer, held its loop 14 steps at 200 Hz)."""
        fast = self.__dict__.get("_node_logger")
        if fast is None:
            fast = self.__dict__["_node_logger"] = NodeLogger(super().get_logger())
        return fast

    def _resolve(self) -> P.Params:
        """The cell's parameters as this node has them (the undeclared sections guarded)."""
        return P.resolve_for(self.get_name(), {s.name: self._value(s.name)
                                               for s in self.cell_specs})

    def _value(self, name: str) -> Any:
        v = self.get_parameter(name).value
        return list(v) if isinstance(v, (list, tuple)) or hasattr(v, "tolist") else v

    def _on_set(self, changes: list[Any]) -> SetParametersResult:
        merged = self.params.flat()
        for p in changes:
            if p.name not in P.SPEC_BY_NAME:
                continue  # node-level parameters are read-only (descriptor); use_sim_time
            spec = P.SPEC_BY_NAME[p.name]
            if not spec.runtime:
                return SetParametersResult(successful=False,
                                           reason=f"{p.name} is read-only while running")
            value = p.value.tolist() if hasattr(p.value, "tolist") else p.value
            merged[p.name] = list(value) if isinstance(value, (list, tuple)) else value
        try:
            resolved = P.resolve_for(self.get_name(), merged)
        except P.ConfigError as e:
            return SetParametersResult(successful=False, reason=str(e))
        self.params = resolved
        self.on_params(resolved)
        return SetParametersResult(successful=True)

    def offer_rearm(self, attempt: Callable[[], tuple[bool, str]],
                    faulted: Callable[[], bool]) -> None:
        """Re-arm after a FAULT: on the ``rearm`` topic (std_msgs/Empty) and the ``~/rearm``
        service (std_srvs/Trigger, which answers whether it worked and why not); the core
        decides (``attempt``), this logs and answers."""
        def run() -> tuple[bool, str]:
            accepted, what = attempt()
            # (two calls: rclpy refuses one call site logging at two severities)
            if accepted:
                self.get_logger().info(what)
            else:
                self.get_logger().warn(what)
            return accepted, what

        def on_topic(msg: Empty) -> None:
            if faulted():
                run()

        def on_service(request: Trigger.Request, response: Trigger.Response
                       ) -> Trigger.Response:
            response.success, response.message = run()
            return response
        self.create_subscription(Empty, "rearm", on_topic, JOB_QOS)
        self.create_service(Trigger, "~/rearm", on_service)

    def on_params(self, params: Params) -> None:
        """Apply validated run-time parameter changes (nodes override)."""

    # every callback of a pmech node runs inside INTRA.callback(): what it publishes on a loop
    # topic reaches this process's subscribers once it returns (nodes/intra.py)
    def create_subscription(self, msg_type: Any, topic: str, callback: Callable[..., Any],
                            *args: Any, **kw: Any) -> Any:
        def wrapped(msg: Any) -> None:
            with INTRA.callback():
                callback(msg)
        return super().create_subscription(msg_type, topic, wrapped, *args, **kw)

    def create_timer(self, period: float, callback: Callable[[], Any], *args: Any,
                     **kw: Any) -> Any:
        def wrapped() -> None:
            with INTRA.callback():
                callback()
        return super().create_timer(period, wrapped, *args, **kw)

    def loop_publisher(self, msg_type: Any, topic: str) -> LoopPublisher:
        """A loop topic's publisher (raw CDR bytes): straight to the subscribers of this
        process, to DDS for the others (nodes/intra.py)."""
        return LoopPublisher(self.create_publisher(msg_type, topic, LOOP_QOS))

    def subscribe_loop(self, msg_type: Any, topic: str, callback: Callable[[bytes], None],
                       qos: QoSProfile | None = None) -> Any:
        """A loop topic taken raw, from this process's publishers directly and from DDS for
        the others; the DDS copy of what came directly is dropped."""
        name = self.resolve_topic_name(topic)
        local = INTRA.subscribe(name, callback)
        qos = qos or self.loop_sub_qos
        if self.realtime and INTRA.share_dds:  # (nodes/intra.py: a drive driver's cell)
            group = INTRA.share(name, qos, local)
            if group is not None:
                return group.subscription
            group = INTRA.new_shared(name, qos, local)
            group.subscription = sub = super().create_subscription(
                msg_type, topic, lambda data: INTRA.from_dds(group, data), qos, raw=True)
            group.destroy = lambda: self.destroy_subscription(sub)
            INTRA.dds.setdefault(name, []).append(group.subscription)
            return group.subscription

        def from_dds(data: bytes) -> None:
            if not local.is_copy(data):
                with INTRA.callback():
                    callback(data)
        sub = super().create_subscription(msg_type, topic, from_dds, qos, raw=True)
        INTRA.dds.setdefault(name, []).append(sub)
        return sub

    def subscribe_joints(self, topic: str, callback: Callable[[JointStateData], None],
                         qos: QoSProfile | None = None) -> Any:
        """A JointState loop subscription decoded by cdr.py (half rclpy's cost); a message
        that does not deserialise is rejected and counted, like any bad one."""
        def take(data: bytes) -> None:
            try:
                msg = take_joints(data)
            except BadMessage as e:
                self.reject(topic, str(e))
                return
            callback(msg)
        return self.subscribe_loop(JointState, topic, take, qos)

    def too_far_ahead(self, k: int, last_k: int, last_wall: float | None) -> bool:
        """A stamp more than MAX_AHEAD_STEPS past ``last_k`` is bogus, except in realtime for
        the steps the wall clock has moved since ``last_wall`` (when ``last_k`` was taken):
        a node that stalled for over a second must take the present, not reject it for ever."""
        if last_k < 0:
            return False
        allowed = MAX_AHEAD_STEPS
        if self.realtime and last_wall is not None:
            allowed += int((time.monotonic() - last_wall) * self.rate_hz)
        return k > last_k + allowed

    def decoded(self, layout: Any, msg: Any, topic: str) -> Any:
        """``layout.decode(msg)`` (interfaces/layouts.py), or None with the message rejected
        and counted (a bad message never stops a node)."""
        try:
            return layout.decode(msg, self.rate_hz)
        except BadMessage as e:
            self.reject(topic, str(e))
            return None

    def reject(self, topic: str, reason: str) -> None:
        """Count a rejected message and log it, at most once a second per topic."""
        self.rejected[topic] = self.rejected.get(topic, 0) + 1
        now = time.monotonic()
        if now - self._last_log.get(topic, -math.inf) > 1.0:
            self._last_log[topic] = now
            self.get_logger().warn(f"rejected message on '{topic}' "
                                   f"({self.rejected[topic]} so far): {reason}")

    def offer_stop_reports(self) -> None:
        """The ``stops`` topic: each stop this node carries or sees, typed (core/cell.py's
        StopRecord; interfaces/layouts.StopReport), when it begins and at rest."""
        self._stops_pub = self.create_publisher(DiagnosticArray, "stops", JOB_QOS)

    def report_stop(self, record: StopRecord) -> None:
        self._stops_pub.publish(StopReport(record).encode(self.rate_hz))

    def publish_diagnostics(self, level: int, message: str, values: dict[str, Any]) -> None:
        st = DiagnosticStatus(level=bytes([level]),
                              name=f"pmech: {self.get_fully_qualified_name()}",
                              message=message, hardware_id="pmech_ros")
        kv = dict(values)
        kv.update({f"rejected {k}": v for k, v in self.rejected.items()})
        st.values = [KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v))
                     for k, v in kv.items()]
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [st]
        self.diag_pub.publish(msg)


class TransitionRefused(Exception):
    """A transition that cannot happen now (FAILURE: the node stays where it was, no FAULT);
    the message says why."""


class ManagedNode(LifecycleNodeMixin, PmechNode):  # type: ignore[misc]
    """A drive-facing node as a ROS 2 lifecycle (managed) node (``~/change_state`` etc., so
    `ros2 lifecycle set`, launch_ros and nav2-style managers drive it).

    * configure: the parameters are read again and checked (a bad one: FAILURE, logged with
      its key and reason; the node stays unconfigured); ``configure_node`` builds the state.
    * activate: armed (``activate_node``); deactivate: the node's own stop
      (``deactivate_node``: the supervisor's controlled stop, the plant's drives disabled).
    * an exception in a transition: ErrorProcessing, ``error_node``: the node's FAULT
      (torque-free), logged; then unconfigured, as the lifecycle design says.

    Its publishers and subscriptions exist from construction (discovery starts at once, the
    node starts as fast as before); what the node does with them follows its state.
    ``autostart`` (the default) configures and activates at start, for a plain `ros2 run`.
    """

    def __init__(self, name: str, **kw: Any):
        PmechNode.__init__(self, name, **kw)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        self.active = False
        self.was_active = False  # deactivated after running: the stop's state, not "waiting"

    def autostart(self) -> None:
        """End of a subclass's __init__: configure and activate unless a manager will."""
        if not getattr(self.node_params, "autostart", True):
            self.get_logger().info("unconfigured: waiting for a lifecycle manager")
            return
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise P.ConfigError(f"{self.get_name()}: configure failed (see its log)")
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise P.ConfigError(f"{self.get_name()}: activate failed (see its log)")

    def _guarded(self, what: str, action: Callable[[], None]) -> TransitionCallbackReturn:
        try:
            action()
        except P.ConfigError as e:
            self.get_logger().error(f"{what} failed: bad parameter: {e}")
            return TransitionCallbackReturn.FAILURE
        except TransitionRefused as e:
            self.get_logger().error(f"{what} refused: {e}")
            return TransitionCallbackReturn.FAILURE
        except Exception as e:  # rclpy swallows it silently: say what went wrong
            self.get_logger().error(f"{what} raised {type(e).__name__}: {e}")
            self.error_reason = f"{what} raised {type(e).__name__}: {e}"
            return TransitionCallbackReturn.ERROR
        self.get_logger().info(f"{what}: done")
        return TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        def configure() -> None:
            self.params = self._resolve()
            self.configure_node()
        return self._guarded("configure", configure)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        def activate() -> None:
            self.activate_node()
            self.active = True
        return self._guarded("activate", activate)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        def deactivate() -> None:
            self.active = False
            self.was_active = True
            self.deactivate_node()
        return self._guarded("deactivate", deactivate)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.was_active = False
        self.cleanup_node()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        reason = getattr(self, "error_reason", "lifecycle error")
        self.get_logger().error(f"FAULT: {reason}: drives torque-free until re-armed")
        self.error_node(reason)
        return TransitionCallbackReturn.SUCCESS  # -> unconfigured, still torque-free

    def configure_node(self) -> None:
        """Build the node's state from ``self.params`` (subclasses)."""

    def activate_node(self) -> None:
        """Arm (subclasses)."""

    def deactivate_node(self) -> None:
        """The node's stop (subclasses)."""

    def error_node(self, reason: str) -> None:
        """Enter FAULT: torque-free (subclasses)."""

    def cleanup_node(self) -> None:
        """Back to unconfigured (subclasses)."""


MAX_AHEAD_STEPS = 1000  # a stamp further ahead of the loop than this is rejected


def stale_after(params: Params) -> float:
    """Wall time without input after which a peer counts as late: the watchdog."""
    return float(params.supervisor.watchdog_s)


def peer_gone(node: Node, topic: str, params: Params, waited_s: float) -> bool:
    """Is the publisher of ``topic`` gone? The supervisor's rule (core.safety.peer_stale)."""
    return peer_stale(waited_s, stale_after(params), params.realtime,
                      lambda: node.count_publishers(topic))


def make_executor() -> Any:
    """EventsExecutor where rclpy has it (about half the latency and CPU here), else the
    SingleThreadedExecutor."""
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    except Exception:  # older rclpy: no experimental executor
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()


_PROCESS_PRIORITY = [0]
_GUARD: list[FifoGuard] = []


def raise_priority(priority: int, on_demote: Callable[[str], None] | None = None
                   ) -> str | None:
    """Put every thread of this process (the executor's and Fast DDS's receive threads, which
    are on the loop's path too) on SCHED_FIFO at ``priority``, as ros2_control does for its
    loop. Only ever raises it (single-process mode composes several nodes). None if applied,
    else why not (no permission: needs root or an rtprio limit, e.g. in limits.conf).

    At 1 kHz realtime, 5 processes on 2 cores, it takes the p99 latency from tens of ms to
    ~1 ms; docs/cell.md (Scheduling) says why realtime runs do not default to it.
    A FifoGuard then watches the process: if its normal-priority canary starves (FIFO threads
    keep every core), the process goes back to normal scheduling (``on_demote`` says why).
    """
    if _GUARD and _GUARD[0].demoted:
        return f"dropped earlier: {_GUARD[0].demoted}"
    if priority <= _PROCESS_PRIORITY[0]:
        return None
    if not hasattr(os, "sched_setscheduler"):
        return "no SCHED_FIFO on this platform"
    try:
        for tid in thread_ids("self"):
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as e:
        return e.strerror or str(e)
    _PROCESS_PRIORITY[0] = priority
    if not _GUARD:
        _GUARD.append(FifoGuard(on_demote or (lambda reason: print(reason, file=sys.stderr))))
        _GUARD[0].start()
    return None


def fifo_dropped() -> str | None:
    """Why this process's FifoGuard put it back on normal scheduling (None: it did not)."""
    return _GUARD[0].demoted if _GUARD else None


def spin(nodes: Sequence[Node], done: Callable[[], bool] | None = None,
         drain_s: float = 0.0) -> None:
    """Spin until SIGINT/SIGTERM or ``done()``; then keep spinning ``drain_s`` so messages in
    flight are still taken (the recorder wants them), and return."""
    executor = make_executor()
    for n in nodes:
        executor.add_node(n)
    stop = {"at": None}
    # Spin in C++ for up to 50 ms at a time, not one spin_once per event: at 1 kHz with ~10
    # events a step, the Python loop around spin_once (rclpy.ok(), done()) was 15 % of a
    # single-process cell's CPU. A signal completes ``wake``, so Ctrl-C still acts at once.
    wake = Future()

    def on_signal(signum: int, frame: Any) -> None:
        if stop["at"] is None:
            stop["at"] = time.monotonic()
        if not wake.done():
            wake.set_result(True)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    if stall_dump.wanted() and nodes:  # diagnosis: the stacks when the executor stops
        nodes[0].create_timer(stall_dump.REARM_S, stall_dump.rearm)
    tame_gc()
    try:
        while rclpy.ok():
            if stop["at"] is None and done is not None and done():
                stop["at"] = time.monotonic()
            if stop["at"] is not None:
                if time.monotonic() - stop["at"] >= drain_s:
                    break
                executor.spin_once(timeout_sec=0.01)  # draining: wake is done already
                continue
            executor.spin_until_future_complete(wake, timeout_sec=0.05)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        stall_dump.cancel()
        executor.shutdown()


TEARDOWN_DUMP_S = 5.0  # the launcher waits 10 s after SIGINT before SIGKILL


def node_name_of(factory: Callable[..., Node]) -> str:
    """ControllerNode -> controller_node (a factory may be a functools.partial); a class
    may say its name (``NODE_NAME``)."""
    func = getattr(factory, "func", factory)
    if isinstance(getattr(func, "NODE_NAME", None), str):
        return str(func.NODE_NAME)
    cls = getattr(factory, "__name__", func.__name__)
    return re.sub(r"(?<!^)(?=[A-Z])", "_", cls).lower()


def run_node(factory: Callable[[], Node], drain_s: float = 0.0) -> int:
    """Console-script main: start one node, spin it, report a bad config as exit code 2."""
    return run_nodes([(factory, {})], drain_s)


def run_nodes(factories: Sequence[tuple[Callable[..., Node], dict[str, Any]]],
              drain_s: float = 0.0, argv: Sequence[str] | None = None,
              made: Callable[[Sequence[Node]], None] | None = None) -> int:
    """Start the nodes (factory, keyword arguments) in this process on one executor, spin
    until one with ``done()`` is done (or a signal), report a bad config as exit code 2. The
    exit code is the first non-zero ``exit_code`` of a node. ``made``: called with the nodes
    once all are made, before they spin."""
    argv = list(sys.argv if argv is None else argv)
    names = [node_name_of(f) for f, _ in factories]
    for path in params_files(argv):  # rcl would raise an RCLError with a traceback
        if not os.path.isfile(path):
            print(f"{names[0]}: bad parameter: config file {path}: No such file or directory",
                  file=sys.stderr)
            return 2
    # the transport rule (rt/env.py: UDP, no shared memory) for a node started by ros2 run
    os.environ.setdefault(TRANSPORTS, "UDPv4")
    rclpy.init(args=argv)
    nodes: list[Node] = []
    try:
        for (factory, kw), name in zip(factories, names, strict=True):
            try:
                nodes.append(factory(**kw))
            except P.ConfigError as e:
                print(f"{name}: bad parameter: {e}", file=sys.stderr)
                return 2
            except PathError as e:  # a path or job file that cannot run (names the line)
                print(f"{name}: bad trajectory: {e}", file=sys.stderr)
                return 2
        if made is not None:
            made(nodes)
        ends = [d for d in (getattr(n, "done", None) for n in nodes) if d is not None]
        spin(nodes, (lambda: any(d() for d in ends)) if ends else None, drain_s)
        code = next((c for c in (getattr(n, "exit_code", 0) for n in nodes) if c), 0)
        for n in nodes:
            finish = getattr(n, "finish", None)
            if finish is not None:
                finish()
        return code
    finally:
        # Destroying the DDS participant hung now and then in a 5-process test run
        # (rmw destroy_participant -> DomainParticipant::set_listener, holding the GIL): say
        # that the work is done, so the launcher can tell such a hang from a failure, and
        # have faulthandler's own thread (no GIL needed) put the stack in the log
        for n in nodes:
            n.get_logger().info(TEARDOWN_MARK)
        faulthandler.dump_traceback_later(TEARDOWN_DUMP_S)
        for n in nodes:
            n.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        faulthandler.cancel_dump_traceback_later()
