"""Raw rclpy baselines for `pmech bench cell`, run as ``python -m pmech_ros.bench_raw ROLE``.

- chain: a head publishes a JointState stamped k and waits for it to come back through two
  relays (3 hops, 3 processes), as plant -> controller -> supervisor -> plant.
- mirror: the cell's own topology with nothing computed: the same 5 processes, topics,
  message types, QoS, fan-out (the recorder's raw subscriptions included), stamps and
  scheduling (normal, or a SCHED_FIFO loop with a niced recorder) as a lockstep run; each
  role deserialises what the cell's node deserialises and publishes what it publishes,
  computing nothing. It leaves out what is not per step (clock at 100 Hz, markers at 30
  Hz, diagnostics at 2 Hz) and the plant's back-pressure, so it is an upper bound for the
  cell.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from typing import Any

CHAIN = ("chain_a", "chain_b", "chain_c")
MIRROR_ROLES = ("trajectory", "controller", "supervisor", "recorder")  # plant: the head
RATE = 1000.0


def _fill(names: tuple[str, ...], value: float) -> list[float]:
    return [value] * len(names)


def _main(role: str, steps: int, priority: int) -> None:
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from .nodes.common import (JOINTS, LOOP_QOS, LOOP_SUB_QOS, REFERENCE_NAMES, REQUEST_NAMES,
                               joint_state, make_executor, raise_priority, read_joints,
                               stamp_for_step, stamp_from_cdr, step_of, tame_gc)
    rclpy.init()
    node = Node(f"raw_{role}")
    st: dict[str, Any] = {"k": 0, "done": False, "sent": -1}
    head = role in ("head", "plant")
    pub: Any = None
    send: Any = None

    def state(k: int) -> JointState:
        return joint_state(JOINTS, stamp_for_step(k, RATE), _fill(JOINTS, 0.1), _fill(JOINTS, 0.2),
                           _fill(JOINTS, 0.3))

    if role == "head":
        pub = node.create_publisher(JointState, CHAIN[0], LOOP_QOS)
        send = lambda: pub.publish(state(st["k"]))  # noqa: E731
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
            pub.publish(state(st["k"]))
            m = PointStamped()
            m.header.stamp = stamp_for_step(st["k"], RATE)
            point.publish(m)
        back_topic = "drive_command"
    elif role == "trajectory":
        raise_priority(max(priority - 5, 1) if priority else 0)
        ref = node.create_publisher(JointState, "reference", LOOP_QOS)

        def on_state(data: bytes) -> None:
            k = int(round((stamp_from_cdr(data) or 0) * RATE / 1e9))
            for j in (k, k + 1):  # as the trajectory node: the step and the next one
                if j > st["sent"]:
                    ref.publish(joint_state(REFERENCE_NAMES, stamp_for_step(j, RATE),
                                            _fill(REFERENCE_NAMES, 0.1),
                                            _fill(REFERENCE_NAMES, 0.2),
                                            _fill(REFERENCE_NAMES, 0.3)))
                    st["sent"] = j
        node.create_subscription(JointState, "joint_states", on_state, LOOP_SUB_QOS, raw=True)
    elif role == "controller":
        raise_priority(priority)
        req = node.create_publisher(JointState, "torque_request", LOOP_QOS)
        have: dict[str, set[int]] = {"ref": set(), "state": set()}

        def arrived(kind: str, msg: JointState, names: tuple[str, ...], fields: tuple[str, ...]
                    ) -> None:
            read_joints(msg, names, fields)
            k = step_of(msg.header.stamp, RATE)
            have[kind].add(k)
            if k in have["ref"] and k in have["state"]:
                have["ref"].discard(k)
                have["state"].discard(k)
                req.publish(joint_state(REQUEST_NAMES, stamp_for_step(k, RATE),
                                        _fill(REQUEST_NAMES, 0.1), _fill(REQUEST_NAMES, 0.2),
                                        _fill(REQUEST_NAMES, 0.3)))
        node.create_subscription(JointState, "reference", lambda m: arrived(
            "ref", m, REFERENCE_NAMES, ("position", "velocity", "effort")), LOOP_SUB_QOS)
        node.create_subscription(JointState, "joint_states", lambda m: arrived(
            "state", m, JOINTS, ("position", "velocity")), LOOP_SUB_QOS)
    elif role == "supervisor":
        raise_priority(priority)
        cmd = node.create_publisher(JointState, "drive_command", LOOP_QOS)

        def on_request(msg: JointState) -> None:
            read_joints(msg, REQUEST_NAMES, ("position", "velocity", "effort"))
            cmd.publish(joint_state(JOINTS, msg.header.stamp, (), (), _fill(JOINTS, 0.1)))
        node.create_subscription(JointState, "torque_request", on_request, LOOP_SUB_QOS)
    elif role == "recorder":
        if priority:
            os.nice(10)  # as the launcher does in lockstep with a FIFO loop
        got = [0]

        def take(data: bytes) -> None:
            got[0] += 1
        for topic, msgtype in (("joint_states", JointState), ("output_point", PointStamped),
                               ("reference", JointState), ("torque_request", JointState),
                               ("drive_command", JointState)):
            node.create_subscription(msgtype, topic, take, LOOP_QOS, raw=True)
    if head:
        def back(msg: JointState) -> None:
            read_joints(msg, JOINTS, ("effort",))
            if step_of(msg.header.stamp, RATE) != st["k"]:
                return
            st["k"] += 1
            if st["k"] >= steps:
                st["done"] = True
            else:
                send()
        node.create_subscription(JointState, back_topic, back, LOOP_SUB_QOS)
    ex = make_executor()
    ex.add_node(node)
    tame_gc()
    if not head:
        try:
            while rclpy.ok():
                ex.spin_once(timeout_sec=0.1)
        except (KeyboardInterrupt, Exception):
            pass
        return
    # joint_states subscribers: the chain's relay; the cell's trajectory, controller, recorder
    want = 1 if role == "head" else 3
    while pub.get_subscription_count() < want or node.count_publishers(back_topic) < 1:
        ex.spin_once(timeout_sec=0.05)
    time.sleep(1.0)  # let the others finish matching each other
    t0 = time.perf_counter()
    send()
    last = (0, time.monotonic())
    while not st["done"]:
        ex.spin_once(timeout_sec=0.1)
        if st["k"] != last[0]:
            last = (st["k"], time.monotonic())
        elif time.monotonic() - last[1] > 0.2:  # lost before everyone had matched: again
            last = (st["k"], time.monotonic())
            send()
    dt = time.perf_counter() - t0
    print(json.dumps({"steps": steps, "wall_s": dt, "steps_per_s": steps / dt}))
    rclpy.shutdown()


def run(kind: str, steps: int, env: dict[str, str], priority: int = 0) -> dict[str, Any]:
    """steps/s of the ``chain`` or the ``mirror`` baseline (its processes ended by PID);
    ``priority``: the mirror's loop on SCHED_FIFO, as ``pmech run --realtime-priority``."""
    import tempfile
    roles, head = (("relay0", "relay1"), "head") if kind == "chain" else (MIRROR_ROLES, "plant")
    with tempfile.TemporaryFile() as errors:
        others = [subprocess.Popen([sys.executable, "-m", "pmech_ros.bench_raw", r, "0",
                                    str(priority)], env=env,
                                   stdout=subprocess.DEVNULL, stderr=errors,
                                   start_new_session=True) for r in roles]
        try:
            out = subprocess.run([sys.executable, "-m", "pmech_ros.bench_raw", head, str(steps),
                                  str(priority)],
                                 env=env, capture_output=True, text=True, timeout=120)
            if out.returncode != 0 or any(p.poll() is not None for p in others):
                errors.seek(0)
                raise RuntimeError(f"raw {kind} failed: {out.stderr[-2000:]}"
                                   f"{errors.read()[-2000:].decode(errors='replace')}")
            return json.loads(out.stdout.strip().splitlines()[-1])
        finally:
            for p in others:
                p.send_signal(2)
            for p in others:
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


if __name__ == "__main__":
    _main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))
