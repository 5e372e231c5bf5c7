"""Reading pmech bags: messages in order, and the run's time series in ``simulation.COLUMNS``.

The series is rebuilt per loop step from the header stamps (never from receive times), so a
bag gives exactly the rows the offline loop records, and ``summarize`` gives the same
summary.json.
"""

from __future__ import annotations

import bisect
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.reader import make_reader

from ..core import params as P
from ..core.control import Reference
from ..core.params import Params
from ..core.scalar import Model
from ..core.simulation import AUTHORITY_CODE
from ..interfaces import cdr
from ..interfaces.cdr import JointStateData
from ..interfaces.contract import PER_STEP, namespace_prefix
from ..core.cell import StopRecord
from ..interfaces.layouts import (BadMessage, DriveCommand, JointStates, LaserCommand,
                                  ReferenceHorizon, ReferenceSample, StopReport,
                                  SupervisorState, TorqueRequest, decode_joint_state)
from ..interfaces.stamps import step_of_ns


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
                why = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
                raise BagError(f"{f}: unreadable ({why}); a cut or damaged recording? "
                               "`pmech bag recover` rebuilds what is intact") from None


def bag_params(bag: str | Path) -> Params:
    """The run's parameters stored by the recorder (defaults for a foreign bag)."""
    for f in mcap_files(bag):
        with open(f, "rb") as fh:
            try:
                for m in make_reader(fh).iter_metadata():
                    if m.name == "pmech" and "pmech_params" in m.metadata:
                        return P.resolve(json.loads(m.metadata["pmech_params"]))
            except Exception:  # noqa: BLE001 - no summary (a cut file): use the defaults
                pass
    return P.resolve({})


def statuses_from_bag(bag: str | Path) -> Iterator[tuple[float, Any]]:
    """Every status on /diagnostics with its log time, s after the first diagnostics message
    (about the run's start)."""
    t0 = None
    for _, _, t, data in iter_raw(bag, {"/diagnostics"}):
        t0 = t if t0 is None else t0
        try:
            _, statuses = cdr.decode_status(data)
        except ValueError as e:
            raise BagError(f"{bag}: unreadable /diagnostics message ({e})") from None
        for st in statuses:
            yield (t - t0) / 1e9, st


def faults_from_bag(bag: str | Path, namespace: str = "") -> list[dict[str, Any]]:
    """Each FAULT the supervisor reported on /diagnostics: when and why; the 2 Hz repeats of
    one FAULT count once, until a status without FAULT (a re-arm) ends it."""
    name = f"pmech: {namespace_prefix(namespace)}/supervisor_node"
    out: list[dict[str, Any]] = []
    in_fault = False
    for t_s, st in statuses_from_bag(bag):
        if st.name != name:
            continue
        faulted = st.message.startswith("FAULT")
        if faulted and not in_fault:
            out.append({"t_s": t_s, "reason": st.message})
        in_fault = faulted
    return out


def stops_from_bag(bag: str | Path, rate_hz: float, namespace: str = "") -> list[StopRecord]:
    """Each stop a node reported on ``stops`` (typed: interfaces/layouts.StopReport; a stop is
    reported when it is decided, at its first braked step and at rest): the last report of
    each (node, step decided at), in the order of their first steps. A report that does not
    decode is left out (a bag this project did not write may carry anything there)."""
    topic = f"{namespace_prefix(namespace)}/stops"
    last: dict[tuple[str, int], StopRecord] = {}
    for _, _, _, data in iter_raw(bag, {topic}):
        try:
            r = StopReport.decode(data, rate_hz).record
        except BadMessage:
            continue
        last[(r.node, r.step if r.decided_step is None else r.decided_step)] = r
    return sorted(last.values(), key=lambda r: (r.step, r.node))


def node_values_from_bag(bag: str | Path, node: str, namespace: str = "",
                         prefix: str = "") -> dict[str, str]:
    """The values (keys starting ``prefix``) of the last /diagnostics report of ``node``."""
    name = f"pmech: {namespace_prefix(namespace)}/{node}"
    out: dict[str, str] = {}
    for _, st in statuses_from_bag(bag):
        if st.name == name:
            values = {k: v for k, v in st.values if k.startswith(prefix)}
            if values:
                out = values
    return out


def joint_states_from_bag(bag: str | Path, namespace: str = "") -> dict[str, np.ndarray]:
    """Every distinct ``joint_states`` sample of a bag (repeats dropped), in stamp order, as
    arrays: ``t`` (s, from the stamps), and (n, 2) ``q``, ``q_dot``, ``phi``, ``phi_dot``,
    ``effort_main``, ``effort_aux``; joints found by name (msg_docs/), so a bag this project
    did not record reads too. A bag without efforts cannot identify anything: BagError."""
    topic = f"{namespace_prefix(namespace)}/joint_states"
    by_stamp: dict[int, JointStates] = {}
    for _, _, _, data in iter_raw(bag, {topic}):
        msg = _joints(data)
        try:
            js = JointStates.decode(msg, 1e9)  # k in ns: the stamp itself
        except BadMessage as e:
            raise BagError(f"{bag}: {topic}: {e}") from None
        by_stamp.setdefault(js.k, js)
    if not by_stamp:
        raise BagError(f"{bag}: no {topic} messages")
    rows = [by_stamp[k] for k in sorted(by_stamp)]
    if any(js.effort_main is None or js.effort_aux is None for js in rows):
        raise BagError(f"{bag}: {topic} carries no efforts (the drives' torques)")
    return {"t": np.array([js.k * 1e-9 for js in rows]),
            **{f: np.array([getattr(js, f) for js in rows], dtype=float)
               for f in ("q", "q_dot", "phi", "phi_dot", "effort_main", "effort_aux")}}


def laser_from_bag(bag: str | Path, rate_hz: float, namespace: str = "") -> dict[int, float]:
    """The ``laser`` topic of a job run: step k -> commanded power (empty: no job)."""
    topic = f"{namespace_prefix(namespace)}/laser"
    out: dict[int, float] = {}
    for _, _, _, data in iter_raw(bag, {topic}):
        try:
            cmd = LaserCommand.decode(_joints(data), rate_hz)
        except BadMessage as e:
            raise BagError(f"{bag}: {topic}: {e}") from None
        out.setdefault(cmd.k, cmd.power)
    return out


def references_from_bag(bag: str | Path, rate_hz: float, namespace: str = ""
                        ) -> dict[int, Reference]:
    """Step k -> the reference of step k: from ``reference_horizon`` (streamed ahead, the
    first sample of each step), and from ``reference`` (one per message: bags from before
    the horizon, or a generator that sends per step)."""
    ns = namespace_prefix(namespace)
    out: dict[int, Reference] = {}
    try:
        for topic, _, _, data in iter_raw(bag, {f"{ns}/reference", f"{ns}/reference_horizon"}):
            if topic.endswith("_horizon"):
                h = ReferenceHorizon.decode(data, rate_hz)
                for i, ref in enumerate(h.refs):
                    out.setdefault(h.k0 + i, ref)
            else:
                sample = ReferenceSample.decode(_joints(data), rate_hz)
                out.setdefault(sample.k, sample.ref)
    except BadMessage as e:
        raise BagError(f"{bag}: a reference does not follow msg_docs/ ({e})") from None
    return out


def series_from_bag(bag: str | Path, params: Params, namespace: str = "",
                    until_step: int | None = None) -> tuple[np.ndarray, dict[str, int]]:
    """The run's rows (``simulation.COLUMNS``) up to ``until_step`` (a drive driver goes on
    after the job) and per-topic counts of distinct steps. The output point is the true one
    (``output_point``, a simulated plant's) where the bag has it, else the controller's
    estimate from the encoders."""
    rate = float(params.simulation.rate_hz)
    dt = params.dt  # t = k * dt exactly as the loop computes it
    ns = namespace_prefix(namespace)
    want = {f"{ns}/{t}": t for t in PER_STEP}
    raw: dict[str, dict[int, bytes]] = {t: {} for t in want.values()}
    refs = references_from_bag(bag, rate, namespace)
    for topic, _, _, data in iter_raw(bag, set(want)):
        stamp = cdr.stamp_ns(data)
        if stamp is None:
            raise BagError(f"{bag}: a {topic} message without a header stamp")
        # the first of any repeats (start-up heartbeat)
        raw[want[topic]].setdefault(step_of_ns(stamp, rate), data)
    # per step; bags recorded before (bags/paper_sample) have it on change only: newest <= k
    states = raw.pop("supervisor/state")
    # a drive driver's cell has no true point (contract: sim_only): the point is the one the
    # controller estimated from the encoders for that step (torque_request's x, y)
    points = raw.pop("output_point")
    if until_step is not None:
        raw = {t: {k: d for k, d in v.items() if k <= until_step} for t, v in raw.items()}
    steps = sorted(set(refs).intersection(*(set(v) for v in raw.values()),
                                          *([set(points)] if points else []))) \
        if all(raw.values()) and states and refs else []
    state_steps = sorted(states)
    model = Model(params)
    rows = []
    try:
        for k in steps:
            i = bisect.bisect_right(state_steps, k) - 1
            if i < 0:
                continue  # no authority known yet for this step
            ref = refs[k]
            js = JointStates.decode(_joints(raw["joint_states"][k]), rate)
            request = TorqueRequest.decode(_joints(raw["torque_request"][k]), rate)
            req = request.requests
            cmd = DriveCommand.decode(_joints(raw["drive_command"][k]), rate)
            st = SupervisorState.decode(states[state_steps[i]], rate)
            if points:
                pt = cdr.decode_point(points[k])
                x, y = pt.x, pt.y
            else:
                x, y = request.measured.x
            rows.append([k * dt, *ref.x, x, y, *ref.q, *js.q, *ref.phi, *js.phi, *req.main,
                         *req.aux, *cmd.main, *cmd.aux, AUTHORITY_CODE[st.authority], st.blend,
                         model.det_a(x, y), model.det_a_aux(x, y),
                         math.hypot(x - ref.x[0], y - ref.x[1])])
    except (BadMessage, ValueError, KeyError) as e:
        raise BagError(f"{bag}: a loop message does not follow msg_docs/ ({e})") from None
    counts = {t: len(v) for t, v in raw.items()}
    counts["output_point"] = len(points)
    counts["reference"] = len(refs)
    counts["supervisor/state"] = len(states)
    return np.array(rows), counts


def _joints(data: bytes) -> JointStateData:
    try:
        return decode_joint_state(data)
    except BadMessage as e:
        raise BagError(str(e)) from None
