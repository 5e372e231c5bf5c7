"""Raw rclpy baselines for `pmech bench cell`, run as ``python -m pmech_ros.bench.raw ROLE``.

- chain: a head publishes a JointState stamped k and waits for it to come back through two
  relays (3 hops, 3 processes), as plant -> controller -> supervisor -> plant.
- mirror: the cell's own topology with nothing computed: the same 5 processes, topics,
  message types, QoS, fan-out (the recorder's raw subscriptions included), stamps and
  scheduling (normal, or a SCHED_FIFO loop with a niced recorder) as a lockstep run; each
  role reads the fields the cell's node reads and publishes what it publishes, computing
  nothing. Its JointStates are rclpy messages (plain rclpy, the baseline), or with
  ``codec`` go through cdr.py as the cell's do (the cell's own transport, computing
  nothing). It leaves out what is not per step (clock at 100 Hz, markers at 30 Hz,
  diagnostics at 2 Hz) and the plant's back-pressure.
- mirror at a ``rate``: the same, but its plant steps on a wall timer as a realtime cell's
  does and measures what the cell's plant measures (state-to-command latency, late, missed):
  the latency the transport alone gives on this machine.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from typing import Any

from ..rt.proc import cpu_s

CHAIN = ("chain_a", "chain_b", "chain_c")
MIRROR_ROLES = ("trajectory", "controller", "supervisor", "recorder")  # plant: the head
RATE = 1000.0


def _both_in(have: dict[str, set[int]], kind: str, k: int) -> bool:
    """The mirror's controller: step k's ``kind`` ("ref" or "state") came; True once both
    are in (then it answers, as the cell's controller computes)."""
    have[kind].add(k)
    if k in have["ref"] and k in have["state"]:
        have["ref"].discard(k)
        have["state"].discard(k)
        return True
    return False


def _fill(names: tuple[str, ...], value: float) -> list[float]:
    return [value] * len(names)


def _main(role: str, steps: int, priority: int, codec: bool, rate: float = 0.0) -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PointStamped
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    from ..interfaces import cdr
    from ..interfaces.layouts import JOINTS, REFERENCE_NAMES, REQUEST_NAMES, read_joints
    from ..interfaces.stamps import ns_of_step, step_of_ns
    from ..nodes.common import joint_state, raise_priority, spin, stamp_for_step, step_of
    from ..nodes.qos import LOOP_QOS, LOOP_SUB_QOS, LOOP_SUB_QOS_REALTIME
    rclpy.init()
    node = Node(f"raw_{role}")
    st: dict[str, Any] = {"k": 0, "done": False, "sent": -1}
    head = role in ("head", "plant")
    pub: Any = None
    send: Any = None

    def js(names: tuple[str, ...], k: int, fields: str = "pve") -> Any:
        """Step k's JointState: an rclpy message, or with ``codec`` its CDR (as the cell)."""
        p, v, e = (_fill(names, 0.1 * (i + 1)) if f in fields else []
                   for i, f in enumerate("pve"))
        if codec:
            return cdr.encode(ns_of_step(k, RATE), names, p, v, e)
        return joint_state(names, stamp_for_step(k, RATE), p, v, e)

    sub_qos = LOOP_SUB_QOS_REALTIME if rate else LOOP_SUB_QOS  # as the cell's nodes

    def subscribe(topic: str, callback: Any) -> None:
        if codec:
            node.create_subscription(JointState, topic, lambda data: callback(cdr.decode(data)),
                                     sub_qos, raw=True)
        else:
            node.create_subscription(JointState, topic, callback, sub_qos)

    def k_of(msg: Any) -> int:
        return step_of_ns(msg.stamp_ns, RATE) if codec else step_of(msg.header.stamp, RATE)

    if role == "head":
        pub = node.create_publisher(JointState, CHAIN[0], LOOP_QOS)
        send = lambda: pub.publish(js(JOINTS, st["k"]))  # noqa: E731
        back_topic = CHAIN[2]
    elif role.startswith("relay"):
        index = int(role[-1])
        out = node.create_publisher(JointState, CHAIN[index + 1], LOOP_QOS)

        def relay(msg: JointState) -> None:
            f = read_joints(msg, JOINTS, ("effort",))
            out.publish(joint_state(JOINTS, msg.header.stamp, (), (), f["effort"]))
        node.create_subscription(JointState, CHAIN[index], relay, LOOP_SUB_QOS)
    elif role == "plant":
        raise_priority(priority)
        pub = node.create_publisher(JointState, "joint_states", LOOP_QOS)
        point = node.create_publisher(PointStamped, "output_point", LOOP_QOS)

        def send() -> None:
            pub.publish(js(JOINTS, st["k"]))
            m = PointStamped()
            m.header.stamp = stamp_for_step(st["k"], RATE)
            point.publish(m)
        back_topic = "drive_command"
    elif role == "trajectory":
        raise_priority(max(priority - 5, 1) if priority else 0)
        ref = node.create_publisher(JointState, "reference", LOOP_QOS)

        def on_state(data: bytes) -> None:
            k = step_of_ns(cdr.stamp_ns(data) or 0, RATE)
            for j in (k, k + 1):  # as the trajectory node: the step and the next one
                if j > st["sent"]:
                    ref.publish(js(REFERENCE_NAMES, j))
                    st["sent"] = j
        node.create_subscription(JointState, "joint_states", on_state, sub_qos, raw=True)
    elif role == "controller":
        raise_priority(priority)
        req = node.create_publisher(JointState, "torque_request", LOOP_QOS)
        have: dict[str, set[int]] = {"ref": set(), "state": set()}

        def arrived(kind: str, msg: Any, names: tuple[str, ...], fields: tuple[str, ...]
                    ) -> None:
            read_joints(msg, names, fields)
            k = k_of(msg)
            if _both_in(have, kind, k):
                req.publish(js(REQUEST_NAMES, k))
        subscribe("reference", lambda m: arrived("ref", m, REFERENCE_NAMES,
                                                 ("position", "velocity", "effort")))
        subscribe("joint_states", lambda m: arrived("state", m, JOINTS,
                                                    ("position", "velocity")))
    elif role == "supervisor":
        raise_priority(priority)
        cmd = node.create_publisher(JointState, "drive_command", LOOP_QOS)
        state = node.create_publisher(DiagnosticArray, "supervisor/state", LOOP_QOS)
        values = (("blend", "0.0"), ("main_sigma", "0.5"), ("aux_sigma", "0.5"))

        def on_request(msg: Any) -> None:
            read_joints(msg, REQUEST_NAMES, ("position", "velocity", "effort"))
            k = k_of(msg)
            cmd.publish(js(JOINTS, k, "e"))
            if codec:
                state.publish(cdr.encode_status(ns_of_step(k, RATE), 0, "authority", "main",
                                                "pmech_ros", values))
            else:
                status = DiagnosticStatus(level=b"\x00", name="authority", message="main",
                                          hardware_id="pmech_ros",
                                          values=[KeyValue(key=a, value=b) for a, b in values])
                state.publish(DiagnosticArray(header=Header(stamp=stamp_for_step(k, RATE)),
                                              status=[status]))
        subscribe("torque_request", on_request)
    elif role == "recorder":
        if priority:
            os.nice(10)  # as the launcher does in lockstep with a FIFO loop
        got = [0]

        def take(data: bytes) -> None:
            got[0] += 1
        for topic, msgtype in (("joint_states", JointState), ("output_point", PointStamped),
                               ("reference", JointState), ("torque_request", JointState),
                               ("drive_command", JointState),
                               ("supervisor/state", DiagnosticArray)):
            node.create_subscription(msgtype, topic, take, LOOP_QOS, raw=True)
    if role == "plant" and rate:
        _realtime_head(node, st, pub, send, subscribe, k_of, steps, rate)
        return
    if head:
        def back(msg: Any) -> None:
            read_joints(msg, JOINTS, ("effort",))
            if k_of(msg) != st["k"]:
                return
            st["k"] += 1
            if st["k"] >= steps:
                st["done"] = True
                st["end"] = time.perf_counter()  # spin() sees done up to 50 ms later
            else:
                send()
        if role == "plant":
            subscribe(back_topic, back)
        else:
            node.create_subscription(JointState, back_topic, back, LOOP_SUB_QOS)
    if not head:
        spin([node])  # as the cell's nodes spin, until SIGINT
        return
    # joint_states subscribers: the chain's relay; the cell's trajectory, controller, recorder
    want = 1 if role == "head" else 3
    when_matched = _start_when_matched(node, pub, want, back_topic)
    t: dict[str, float] = {}

    def watch() -> None:
        if "t0" not in t:
            if when_matched():
                t["t0"] = time.perf_counter()
                st["last"] = (0, time.monotonic())
                send()
        elif st["k"] != st["last"][0]:
            st["last"] = (st["k"], time.monotonic())
        elif time.monotonic() - st["last"][1] > 0.2:  # lost before everyone had matched
            st["last"] = (st["k"], time.monotonic())
            send()
    node.create_timer(0.05, watch)
    spin([node], lambda: st["done"])
    dt = st["end"] - t["t0"]
    print(json.dumps({"steps": steps, "wall_s": dt, "steps_per_s": steps / dt}))
    rclpy.shutdown()


def _start_when_matched(node: Any, pub: Any, want: int, back_topic: str) -> Any:
    """A check that is True once ``pub`` has ``want`` subscribers, ``back_topic`` a
    publisher, and 1 s has passed for the others to finish matching each other."""
    matched: dict[str, float] = {}

    def check() -> bool:
        if "at" not in matched:
            if pub.get_subscription_count() >= want and node.count_publishers(back_topic) >= 1:
                matched["at"] = time.monotonic()
            return False
        return time.monotonic() - matched["at"] >= 1.0
    return check


class RoundTrips:
    """A wall-timed head's state-to-command latency, late and missed commands, counted as
    the cell's plant_node counts them."""

    def __init__(self) -> None:
        from ..rt.histogram import LatencyHistogram
        self.lat = LatencyHistogram()
        self.sent: dict[int, float] = {}
        self.late = self.received = 0

    def sending(self, k: int) -> None:
        self.sent[k] = time.monotonic()
        self.sent.pop(k - 1000, None)

    def back(self, k: int, next_k: int) -> None:
        """The command of step k came, the head's next step being ``next_k``."""
        t = self.sent.pop(k, None)
        if t is None:
            return
        self.lat.append(time.monotonic() - t)
        self.received += 1
        if k != next_k - 1:
            self.late += 1  # the next tick came first, as plant_node counts it

    def figures(self, steps: int) -> dict[str, Any]:
        q = self.lat.quantile_ms
        return {"latency_ms": {"p50": q(0.5), "p99": q(0.99), "max": self.lat.max_ms()},
                "late_fraction": self.late / steps,
                "missed_fraction": (steps - self.received) / steps}


def _realtime_head(node: Any, st: dict[str, Any], pub: Any, send: Any, subscribe: Any,
                   k_of: Any, steps: int, rate: float) -> None:
    """The mirror's plant on a wall timer, measured as the cell's plant_node measures."""
    import rclpy

    from ..nodes.common import spin
    trips = RoundTrips()
    subscribe("drive_command", lambda msg: trips.back(k_of(msg), st["k"]))
    when_matched = _start_when_matched(node, pub, 3, "drive_command")
    clock: dict[str, float] = {}

    def tick() -> None:
        if not clock:
            if when_matched():
                print("start", flush=True)  # run() samples the others' CPU from here
                clock.update(cpu0=time.process_time(), t0=time.monotonic())
            return
        if st["k"] >= steps:
            clock.setdefault("end", time.monotonic())
            return
        trips.sending(st["k"])
        send()
        st["k"] += 1
    node.create_timer(1.0 / rate, tick)
    # the last commands arrive within the 0.1 s drain
    spin([node], lambda: st["k"] >= steps, drain_s=0.1)
    print(json.dumps({"steps": steps, "wall_s": clock.get("end", time.monotonic()) - clock["t0"],
                      "head_cpu_s": time.process_time() - clock["cpu0"],
                      **trips.figures(steps)}))
    rclpy.shutdown()


def run(kind: str, steps: int, env: dict[str, str], priority: int = 0, codec: bool = False,
        rate: float = 0.0) -> dict[str, Any]:
    """steps/s of the ``chain`` or the ``mirror`` baseline (its processes ended by PID);
    ``priority``: the mirror's loop on SCHED_FIFO, as ``pmech run --realtime-priority``;
    ``codec``: the mirror's JointStates through cdr.py, as the cell's, not rclpy messages;
    ``rate``: the mirror in realtime at that rate (latency, late, missed, CPU % of all its
    processes) instead of lockstep."""
    import tempfile
    roles, head = (("relay0", "relay1"), "head") if kind == "chain" else (MIRROR_ROLES, "plant")
    with tempfile.TemporaryFile() as errors:
        extra = [str(priority), "cdr" if codec else "rclpy", str(rate)]
        others = [subprocess.Popen([sys.executable, "-m", "pmech_ros.bench.raw", r, "0", *extra],
                                   env=env,
                                   stdout=subprocess.DEVNULL, stderr=errors,
                                   start_new_session=True) for r in roles]
        try:
            with subprocess.Popen([sys.executable, "-m", "pmech_ros.bench.raw", head,
                                   str(steps), *extra], env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True) as proc:
                assert proc.stdout is not None
                lines, others_cpu = [], 0.0
                for line in proc.stdout:  # the realtime head says "start" as its loop starts
                    lines.append(line)
                    if line.strip() == "start":
                        others_cpu = -sum(cpu_s(p.pid) for p in others)
                    elif rate and line.startswith("{"):
                        others_cpu += sum(cpu_s(p.pid) for p in others)
                stderr = proc.stderr.read() if proc.stderr else ""
                proc.wait(120)
            if proc.returncode != 0 or any(p.poll() is not None for p in others):
                errors.seek(0)
                raise RuntimeError(f"raw {kind} failed: {stderr[-2000:]}"
                                   f"{errors.read()[-2000:].decode(errors='replace')}")
            result: dict[str, Any] = json.loads(lines[-1])
            if rate:
                cpu = result["head_cpu_s"] + others_cpu
                result["cpu_percent"] = 100.0 * cpu / result["wall_s"]
            return result
        finally:
            for p in others:
                p.send_signal(2)
            for p in others:
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()




def floor_in_process(steps: int, rate: float = RATE) -> dict[str, Any]:
    """The raw floor of one process: plant (a 1 kHz wall timer, as the realtime head),
    trajectory, controller and supervisor as four rclpy nodes on one EventsExecutor, the
    cell's topics and QoS, JointStates through cdr.py, computing nothing; measured as the
    cell's plant measures (state-to-command latency, late, missed). Runs in this process
    (call it in a fresh one: ``python -m pmech_ros.bench.raw floor STEPS``)."""
    import rclpy
    from sensor_msgs.msg import JointState

    from ..interfaces import cdr
    from ..interfaces.layouts import JOINTS, REFERENCE_NAMES, REQUEST_NAMES, read_joints
    from ..interfaces.stamps import ns_of_step, step_of_ns
    from ..nodes.common import make_executor, tame_gc
    from ..nodes.qos import LOOP_QOS, LOOP_SUB_QOS_REALTIME as SUB
    rclpy.init()
    nodes = [rclpy.create_node(f"floor_{n}") for n in ("plant", "trajectory", "controller",
                                                       "supervisor")]
    plant, trajectory, controller, supervisor = nodes

    def js(names: tuple[str, ...], k: int, fields: str = "pve") -> bytes:
        p, v, e = (_fill(names, 0.1 * (i + 1)) if f in fields else [] for i, f in
                   enumerate("pve"))
        return cdr.encode(ns_of_step(k, rate), names, p, v, e)

    def k_of(data: bytes) -> int:
        return step_of_ns(cdr.stamp_ns(data) or 0, rate)
    state_pub = plant.create_publisher(JointState, "joint_states", LOOP_QOS)
    ref_pub = trajectory.create_publisher(JointState, "reference", LOOP_QOS)
    req_pub = controller.create_publisher(JointState, "torque_request", LOOP_QOS)
    cmd_pub = supervisor.create_publisher(JointState, "drive_command", LOOP_QOS)
    have: dict[str, set[int]] = {"ref": set(), "state": set()}

    def arrived(kind: str, data: bytes, names: tuple[str, ...], fields: tuple[str, ...]
                ) -> None:
        read_joints(cdr.decode(data), names, fields)
        k = k_of(data)
        if _both_in(have, kind, k):
            req_pub.publish(js(REQUEST_NAMES, k))
    sent_ref = [-1]

    def on_state_trajectory(data: bytes) -> None:
        k = k_of(data)
        for j in (k, k + 1):
            if j > sent_ref[0]:
                ref_pub.publish(js(REFERENCE_NAMES, j))
                sent_ref[0] = j
    trajectory.create_subscription(JointState, "joint_states", on_state_trajectory, SUB,
                                   raw=True)
    controller.create_subscription(JointState, "reference", lambda d: arrived(
        "ref", d, REFERENCE_NAMES, ("position", "velocity", "effort")), SUB, raw=True)
    controller.create_subscription(JointState, "joint_states", lambda d: arrived(
        "state", d, JOINTS, ("position", "velocity")), SUB, raw=True)

    def on_request(data: bytes) -> None:
        read_joints(cdr.decode(data), REQUEST_NAMES, ("position", "velocity", "effort"))
        cmd_pub.publish(js(JOINTS, k_of(data), "e"))
    supervisor.create_subscription(JointState, "torque_request", on_request, SUB, raw=True)
    trips = RoundTrips()
    st = {"k": 0}
    plant.create_subscription(JointState, "drive_command",
                              lambda data: trips.back(k_of(data), st["k"]), SUB, raw=True)
    def tick() -> None:
        if st["k"] >= steps:
            return
        trips.sending(st["k"])
        state_pub.publish(js(JOINTS, st["k"]))
        st["k"] += 1
    executor = make_executor()
    for n in nodes:
        executor.add_node(n)
    # matching within one participant is immediate; 0.5 s for the executor to settle
    start = time.monotonic() + 0.5
    tame_gc()
    while time.monotonic() < start:
        executor.spin_once(timeout_sec=0.05)
    plant.create_timer(1.0 / rate, tick)
    while st["k"] < steps:
        executor.spin_once(timeout_sec=0.05)
    end = time.monotonic() + 0.1
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.01)
    out = {"steps": steps, **trips.figures(steps)}
    executor.shutdown()
    for n in nodes:
        n.destroy_node()
    rclpy.shutdown()
    return out


if __name__ == "__main__":
    if sys.argv[1] == "floor":
        print(json.dumps(floor_in_process(int(sys.argv[2]))))
    else:
        _main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "cdr",
              float(sys.argv[5]))
