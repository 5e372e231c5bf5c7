"""The bag player behind `pmech replay BAG`: publish recorded messages with their original
timing, as `ros2 bag play`.

Messages go out as the recorded CDR bytes (no re-serialisation), paced by their log times
scaled by ``--rate``; ``--clock [HZ]`` publishes ``/clock`` with the bag's time; a topic whose
type is not installed is skipped with a warning. Works on a bag directory and a bare .mcap,
from this package or any other rosbag2 / rosbags / mcap-ros2 writer.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import yaml

from ..bag.reader import BagError, iter_raw, mcap_files
from ..rt.env import localhost_here, tame_gc


class PlayError(ValueError):
    """A bad replay option (the CLI prints it as a usage error)."""


def _topics_of(bag: str) -> dict[str, tuple[str, list[dict[str, Any]]]]:
    """topic -> (type, offered QoS dictionaries) from the MCAP summary (or a scan)."""
    from mcap.reader import make_reader
    out: dict[str, tuple[str, list[dict[str, Any]]]] = {}
    for f in mcap_files(bag):
        with open(f, "rb") as fh:
            try:
                summary = make_reader(fh).get_summary()
            except Exception as e:  # the mcap library raises several kinds on bad files
                raise BagError(f"{f}: unreadable ({type(e).__name__}: {e})") from None
        if summary is None:
            raise BagError(f"{f}: no summary (a cut recording? pmech bag recover)")
        for ch in summary.channels.values():
            schema = summary.schemas.get(ch.schema_id)
            try:
                qos = yaml.safe_load(ch.metadata.get("offered_qos_profiles") or "[]") or []
            except yaml.YAMLError:
                qos = []
            out[ch.topic] = (schema.name if schema else "", qos if isinstance(qos, list) else [])
    return out


def _qos(profiles: list[dict[str, Any]], from_bag: bool) -> Any:
    """By default the most compatible offer (reliable + transient local matches every
    subscriber); with --qos-from-bag exactly what the recording's publishers offered."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    q = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL)
    if from_bag and profiles:
        p = profiles[0]
        best_effort = str(p.get("reliability", "")).lower() in ("best_effort", "2")
        volatile = str(p.get("durability", "")).lower() in ("volatile", "2")
        q.reliability = ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE
        q.durability = DurabilityPolicy.VOLATILE if volatile else DurabilityPolicy.TRANSIENT_LOCAL
    return q


def replay(args: argparse.Namespace) -> None:
    if args.rate <= 0:
        raise PlayError(f"--rate {args.rate:g}: must be > 0")
    if args.start_offset < 0:
        raise PlayError(f"--start-offset {args.start_offset:g}: must be >= 0")
    if args.clock is not None and args.clock <= 0:
        raise PlayError(f"--clock {args.clock:g}: must be > 0 Hz")
    remap: dict[str, str] = {}
    for item in args.remap:
        src, sep, dst = item.partition(":=")
        if not sep or not src or not dst:
            raise PlayError(f"--remap {item!r}: expected FROM:=TO")
        remap[src] = dst
    try:
        topics = _topics_of(args.bag)
    except BagError as e:
        raise PlayError(str(e)) from None
    if args.topics:
        unknown = [t for t in args.topics if t not in topics]
        if unknown:
            raise PlayError(f"--topics: {unknown[0]} is not in {args.bag} "
                             f"(it has {', '.join(sorted(topics))})")
        topics = {t: topics[t] for t in args.topics}
    localhost_here()
    import rclpy
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from .common import message_class, stamp_of
    rclpy.init(args=[])
    node = Node("pmech_replay")
    pubs: dict[str, Any] = {}
    for topic, (msgtype, qos) in topics.items():
        cls = message_class(msgtype) if msgtype.count("/") == 2 else None
        if cls is None:
            node.get_logger().warn(f"skipping {topic}: type '{msgtype}' is not installed")
            continue
        pubs[topic] = node.create_publisher(cls, remap.get(topic, topic),
                                            _qos(qos, args.qos_from_bag))
    clock_pub = node.create_publisher(Clock, "/clock", 10) if args.clock else None
    sent = 0
    t_play = 0.0
    late = [0.0]  # worst lateness of a publish against its due time, s
    try:
        # let subscribers discover the new publishers: up to 2 s for one on every topic
        end = time.monotonic() + 2.0
        while time.monotonic() < end and not all(p.get_subscription_count() for p in
                                                 pubs.values()):
            time.sleep(0.02)
        time.sleep(0.5)  # the readers' side of the match (volatile readers get no history)
        tame_gc()  # a full collection mid-bag stalls the pacing by 10-25 ms
        t0 = time.monotonic()
        while True:
            sent += _play(args, pubs, clock_pub, stamp_of, late)
            if not args.loop:
                break
        t_play = time.monotonic() - t0
    except KeyboardInterrupt:
        pass
    except BagError as e:
        raise PlayError(str(e)) from None
    finally:
        unacked = _wait_for_acks(pubs, args.wait_for_all_acked)
        if unacked:
            node.get_logger().warn(f"not acknowledged by every subscriber within "
                                   f"{args.wait_for_all_acked:g} ms: {', '.join(unacked)} "
                                   "(a subscriber may be missing messages)")
        node.destroy_node()
        rclpy.shutdown()
    rate = (f" in {t_play:.3f} s ({sent / t_play:,.0f} msg/s, at most "
            f"{late[0] * 1e3:.1f} ms late)" if t_play > 0 else "")
    print(f"replayed {sent} messages on {len(pubs)} topics{rate}", file=sys.stderr)


# A reliable sample that a busy subscriber's transport dropped is sent again only when the
# writer's next periodic heartbeat (Fast DDS: every 3 s) draws a negative acknowledgement;
# leaving earlier loses it for good. Hence --wait-for-all-acked, 5 s by default.
def _wait_for_acks(pubs: dict[str, Any], wait_ms: float) -> list[str]:
    """Topics whose reliable publisher still has unacknowledged samples after ``wait_ms``
    (0: wait for ever; < 0: do not wait)."""
    from rclpy.duration import Duration
    if wait_ms < 0:
        return []
    end = time.monotonic() + wait_ms / 1e3

    def left() -> Duration:
        return Duration(seconds=-1) if wait_ms == 0 else \
            Duration(seconds=max(0.0, end - time.monotonic()))
    return [topic for topic, pub in pubs.items() if not pub.wait_for_all_acked(left())]


def _play(args: argparse.Namespace, pubs: dict[str, Any], clock_pub: Any, stamp_of: Any,
          late: list[float]) -> int:
    from rosgraph_msgs.msg import Clock
    start_wall = 0.0
    t0: int | None = None
    next_clock = 0.0
    count = 0
    offset_ns = int(args.start_offset * 1e9)
    for topic, _, t, data in iter_raw(args.bag, set(pubs)):
        if t0 is None:
            t0 = t + offset_ns
        if t < t0:
            continue
        if not start_wall:  # the clock starts at the first message played, not at the open
            start_wall = time.monotonic()  # (opening a bag takes ~10 ms)
        due = start_wall + (t - t0) / 1e9 / args.rate
        while True:
            now = time.monotonic()
            if clock_pub is not None and now >= next_clock:
                bag_ns = t0 + int((now - start_wall) * args.rate * 1e9)
                clock_pub.publish(Clock(clock=stamp_of(bag_ns)))
                next_clock = now + 1.0 / args.clock
            if now >= due:
                break
            time.sleep(min(due - now, 0.002))
        late[0] = max(late[0], now - due)
        pubs[topic].publish(bytes(data))
        count += 1
    return count
