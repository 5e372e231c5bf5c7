"""Reading pmech bags: messages in order, and the run's time series in ``simulation.COLUMNS``.

The series is rebuilt per loop step from the header stamps (never from receive times), so a
bag gives exactly the rows the offline loop records, and ``summarize`` gives the same
summary.json.
"""

from __future__ import annotations

import bisect
from pathlib import Path
from typing import Any
from collections.abc import Iterator, Mapping

import numpy as np
import yaml
from mcap.reader import make_reader

from ..core.scalar import Model
from ..core.simulation import AUTHORITY_CODE, step_of_ns


class BagError(ValueError):
    """A bag that cannot be read (message names the file and why)."""


def mcap_files(bag: str | Path) -> list[Path]:
    """The MCAP file(s) of a bag directory (from metadata.yaml) or a bare .mcap file."""
    p = Path(bag)
    if not p.exists():
        raise BagError(f"{p}: no such file or directory")
    if p.is_file():
        with open(p, "rb") as f:
            if f.read(8) != b"\x89MCAP0\r\n":
                raise BagError(f"{p}: not an MCAP file")
        return [p]
    meta = p / "metadata.yaml"
    if not meta.exists():
        found = sorted(p.glob("*.mcap"))
        raise BagError(f"{p}: no metadata.yaml" + (f" (found {found[0].name}: pmech bag recover "
                                                    "rebuilds it)" if found else ""))
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        files = [p / f for f in info["relative_file_paths"]]
    except (yaml.YAMLError, KeyError, TypeError) as e:
        raise BagError(f"{meta}: not a rosbag2 metadata file ({e})") from None
    for f in files:
        if not f.exists():
            raise BagError(f"{f}: listed in metadata.yaml but missing")
    return files


def iter_raw(bag: str | Path, topics: set[str] | None = None
             ) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, type, log_time_ns, cdr bytes) in log-time order."""
    for f in mcap_files(bag):
        with open(f, "rb") as fh:
            try:
                reader = make_reader(fh)
                for schema, channel, message in reader.iter_messages(
                        topics=list(topics) if topics else None, log_time_order=True):
                    yield channel.topic, schema.name if schema else "", message.log_time, \
                        message.data
            except Exception as e:  # the mcap library raises several kinds on bad files
                raise BagError(f"{f}: unreadable ({type(e).__name__}: {e})") from None


def _msg_class(msgtype: str) -> Any:
    from ..nodes.common import message_class
    return message_class(msgtype)


def iter_messages(bag: str | Path, topics: set[str] | None = None
                  ) -> Iterator[tuple[str, int, Any]]:
    from rclpy.serialization import deserialize_message
    classes: dict[str, Any] = {}
    for topic, msgtype, t, data in iter_raw(bag, topics):
        if msgtype not in classes:
            classes[msgtype] = _msg_class(msgtype)
        if classes[msgtype] is not None:
            yield topic, t, deserialize_message(data, classes[msgtype])


def faults_from_bag(bag: str | Path, namespace: str = "") -> list[dict[str, Any]]:
    """Each FAULT the supervisor reported on /diagnostics: when (s of log time after the first
    diagnostics message, about the run's start) and why; the 2 Hz repeats of one FAULT count
    once, until a status without FAULT (a re-arm) ends it."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    name = f"pmech: {ns}/supervisor_node"
    out: list[dict[str, Any]] = []
    t0, in_fault = None, False
    for _, t, msg in iter_messages(bag, {"/diagnostics"}):
        t0 = t if t0 is None else t0
        for st in msg.status:
            if st.name != name:
                continue
            faulted = st.message.startswith("FAULT")
            if faulted and not in_fault:
                out.append({"t_s": (t - t0) / 1e9, "reason": st.message})
            in_fault = faulted
    return out


def _k(stamp: Any, rate: float) -> int:
    return step_of_ns(stamp.sec * 1_000_000_000 + stamp.nanosec, rate)


def series_from_bag(bag: str | Path, params: Mapping[str, Any], namespace: str = ""
                    ) -> tuple[np.ndarray, dict[str, int]]:
    """The run's rows (``simulation.COLUMNS``) and per-topic counts of distinct steps."""
    rate = float(params["simulation.rate_hz"])
    dt = 1.0 / rate  # t = k * dt exactly as the loop computes it
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    want = {f"{ns}/{t}": t for t in ("reference", "joint_states", "output_point",
                                      "torque_request", "drive_command", "supervisor/state")}
    per: dict[str, dict[int, Any]] = {t: {} for t in want.values()}
    for topic, _, msg in iter_messages(bag, set(want)):
        key = want[topic]
        k = _k(msg.header.stamp, rate)
        per[key].setdefault(k, msg)  # the first of any repeats (start-up heartbeat)
    # per step; bags recorded before (bags/paper_sample) have it on change only: newest <= k
    states = per.pop("supervisor/state")
    steps = sorted(set.intersection(*(set(v) for v in per.values()))) if all(per.values()) \
        and states else []
    state_steps = sorted(states)
    model = Model(params)
    rows = []
    for k in steps:
        ref, js, pt = per["reference"][k], per["joint_states"][k], per["output_point"][k]
        req, cmd = per["torque_request"][k], per["drive_command"][k]
        i = bisect.bisect_right(state_steps, k) - 1
        if i < 0:
            continue  # no authority known yet for this step
        st = states[state_steps[i]]
        x, y = pt.point.x, pt.point.y
        status = st.status[0]
        blend = float(next(v.value for v in status.values if v.key == "blend"))
        r = list(ref.position)
        rows.append([k * dt, r[4], r[5], x, y, r[0], r[1], js.position[0], js.position[1],
                     r[2], r[3], js.position[2], js.position[3], *req.effort[:4], *cmd.effort[:4],
                     AUTHORITY_CODE[status.message], blend, model.det_a(x, y),
                     model.det_a_aux(x, y), float(np.hypot(x - r[4], y - r[5]))])
    counts = {t: len(v) for t, v in per.items()}
    counts["supervisor/state"] = len(states)
    return np.array(rows), counts
