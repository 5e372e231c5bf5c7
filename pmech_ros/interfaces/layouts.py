"""The loop's per-step messages: one typed layout each, with its one encode and one decode.

Every per-step message is stamped with its loop step k (``stamps``). On the wire they are
ordinary ROS messages (msg_docs/README.md); this module is the only place that knows which
joint names they carry and what each array means, so nothing else packs or unpacks by index.

=================  ===========================  =============================================
topic              type                         layout
=================  ===========================  =============================================
joint_states       sensor_msgs/JointState       ``JointStates``: q1 q2 phi1 phi2; position,
                                                velocity, effort = applied torque (optional)
reference_horizon  trajectory_msgs/Joint-       ``ReferenceHorizon``: the reference of steps
                   Trajectory                   k0 .. k0 + n - 1 (stamp: step k0; point i at
                                                i / rate): q1 q2 phi1 phi2 x y; positions,
                                                velocities, accelerations
reference          sensor_msgs/JointState       ``ReferenceSample``: one step's reference (a
                                                one-sample horizon, for a generator that
                                                sends per step): effort = acceleration
torque_request     sensor_msgs/JointState       ``TorqueRequest``: q1 q2 phi1 phi2 x y;
                                                position, velocity = the measurement it was
                                                computed for; effort = main M (q1 q2), aux M*
                                                (phi1 phi2), task force W (x y); frame_id
                                                lists the sets exactly singular
drive_command      sensor_msgs/JointState       ``DriveCommand``: q1 q2 phi1 phi2; effort
supervisor/state   diagnostic_msgs/Diagnostic-  ``SupervisorState``: one status, message =
                   Array                        authority; values blend, main_sigma, aux_sigma
stops              diagnostic_msgs/Diagnostic-  ``StopReport``: one status, name = the node,
                   Array                        message = the cause; values the fields of
                                                ``core.cell.StopRecord`` (stamp: the stop's
                                                first step)
=================  ===========================  =============================================

A decode takes the joint names in any order and raises ``BadMessage`` on missing, unknown or
duplicate names, wrong array lengths and non-finite values: what a node rejects and counts.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ..core.cell import POLICY, StopRecord
from ..core.control import Measured, Reference, Requests, Vec2
from . import cdr
from .cdr import JointStateData
from .stamps import ns_of_step, step_of_ns, time_of_step


JOINTS = ("q1", "q2", "phi1", "phi2")
# the reference and the torque request carry both joint sets and the output point (x, y)
REFERENCE_NAMES = (*JOINTS, "x", "y")
REQUEST_NAMES = (*JOINTS, "x", "y")
# and, last, the predicted main feed-forward |M| (effort; position and velocity 0): older
# senders leave it out, which reads as no look-ahead
AHEAD_NAME = "m_ahead"
# frame_id of a torque request: the joint sets whose request is not finite (exactly singular)
MAIN_SINGULAR, AUX_SINGULAR = "main_singular", "aux_singular"
LOST = "lost_control"  # torque_request flag: the controller's following-error window tripped
# the supervisor state's status: its name, hardware id and value keys
STATE_NAME, HARDWARE_ID = "authority", "pmech_ros"
OK, WARN, ERROR, STALE = 0, 1, 2, 3


class BadMessage(ValueError):
    """A message that is rejected (the reason is counted and logged, throttled)."""


def joint_index(got: Sequence[str], names: Sequence[str]) -> Callable[[Sequence[float]],
                                                                      tuple[float, ...]]:
    """A picker of ``names``' values from arrays in the order ``got`` (a message's names);
    BadMessage if ``got`` is not ``names`` in some order. Cached: a stream repeats one order."""
    key = (tuple(got), tuple(names))
    pick = _PICKERS.get(key)
    if pick is None:
        if not got:
            raise BadMessage("empty message (no joint names)")
        if len(set(got)) != len(got):
            raise BadMessage(f"duplicate joint names {list(got)}")
        unknown = [n for n in got if n not in names]
        if unknown:
            raise BadMessage(f"unknown joint names {unknown}")
        missing = [n for n in names if n not in got]
        if missing:
            raise BadMessage(f"missing joint names {missing}")
        index = [list(got).index(n) for n in names]
        getter = operator.itemgetter(*index)
        pick = (lambda v: tuple(getter(v))) if len(index) > 1 else (lambda v: (getter(v),))
        if len(_PICKERS) < 64:  # (a stream of ever new orders is not worth remembering)
            _PICKERS[key] = pick
    return pick


_PICKERS: dict[tuple[tuple[str, ...], tuple[str, ...]], Callable[[Sequence[float]],
                                                                 tuple[float, ...]]] = {}


def read_joints(msg: JointStateData, names: Sequence[str], fields: Sequence[str],
                optional: Sequence[str] = ()) -> dict[str, tuple[float, ...]]:
    """Fields of a JointState mapped to ``names`` (any order on the wire). A field in
    ``optional`` may be empty (then it is left out of the result)."""
    pick = joint_index(msg.name, names)
    n = len(msg.name)
    # in the order asked for, decoded by cdr.py (tuples of floats): taken as they are once
    # finite (the picking and converting were most of a loop message's decode)
    as_sent = tuple(msg.name) == tuple(names)
    out: dict[str, tuple[float, ...]] = {}
    for field in (*fields, *optional):
        values = getattr(msg, field)
        if field in optional and not values:
            continue
        if as_sent and type(values) is tuple and len(values) == n and \
                all(map(math.isfinite, values)):
            out[field] = values
        else:
            out[field] = _checked(field, values, n, pick)
    return out


def _checked(field: str, values: Sequence[float], n: int,
             pick: Callable[[Sequence[float]], tuple[float, ...]]) -> tuple[float, ...]:
    if len(values) != n:
        raise BadMessage(f"{field} has {len(values)} values for {n} names")
    picked = pick(values)
    if not all(map(math.isfinite, picked)):
        raise BadMessage(f"non-finite {field} {list(picked)}")
    return tuple(map(float, picked))


def decode_joint_state(data: bytes) -> JointStateData:
    """A JointState from CDR bytes (little-endian XCDR1, what rmw_fastrtps sends); BadMessage
    if malformed or in another encoding (a node hands those to rclpy instead)."""
    try:
        msg = cdr.decode(data)
    except ValueError as e:
        raise BadMessage(f"malformed JointState ({len(data)} bytes): {e}") from None
    if msg is None:
        raise BadMessage(f"JointState of {len(data)} bytes is not little-endian XCDR1")
    return msg


def _pair(v: Sequence[float], i: int) -> Vec2:
    return (v[i], v[i + 1])


@dataclass(frozen=True)
class JointStates:
    """``joint_states``: what the drives' encoders read, and the torques they apply."""

    k: int
    q: Vec2
    q_dot: Vec2
    phi: Vec2
    phi_dot: Vec2
    effort_main: Vec2 | None = None  # the applied torques (a driver may leave them out)
    effort_aux: Vec2 | None = None

    def encode(self, rate_hz: float) -> bytes:
        effort = () if self.effort_main is None or self.effort_aux is None else (
            *self.effort_main, *self.effort_aux)
        return cdr.encode(ns_of_step(self.k, rate_hz), JOINTS, (*self.q, *self.phi),
                          (*self.q_dot, *self.phi_dot), effort)

    @classmethod
    def decode(cls, msg: JointStateData, rate_hz: float) -> JointStates:
        f = read_joints(msg, JOINTS, ("position", "velocity"), optional=("effort",))
        p, v, e = f["position"], f["velocity"], f.get("effort")
        return cls(step_of_ns(msg.stamp_ns, rate_hz), _pair(p, 0), _pair(v, 0), _pair(p, 2),
                   _pair(v, 2), None if e is None else _pair(e, 0),
                   None if e is None else _pair(e, 2))


@dataclass(frozen=True)
class ReferenceSample:
    """``reference``: step k's reference in task space and both joint sets."""

    k: int
    ref: Reference

    def encode(self, rate_hz: float) -> bytes:
        r = self.ref
        return cdr.encode(ns_of_step(self.k, rate_hz), REFERENCE_NAMES, (*r.q, *r.phi, *r.x),
                          (*r.q_dot, *r.phi_dot, *r.x_dot), (*r.q_ddot, *r.phi_ddot, *r.x_ddot))

    @classmethod
    def decode(cls, msg: JointStateData, rate_hz: float) -> ReferenceSample:
        f = read_joints(msg, REFERENCE_NAMES, ("position", "velocity", "effort"))
        p, v, a = f["position"], f["velocity"], f["effort"]
        k = step_of_ns(msg.stamp_ns, rate_hz)
        return cls(k, Reference(time_of_step(k, rate_hz), _pair(p, 4), _pair(v, 4), _pair(a, 4),
                                _pair(p, 0), _pair(v, 0), _pair(a, 0), _pair(p, 2), _pair(v, 2),
                                _pair(a, 2)))


@dataclass(frozen=True)
class ReferenceHorizon:
    """``reference_horizon``: the reference of steps k0, k0 + 1, ... streamed ahead of the
    loop in one message, so the reference is not a per-step hop (the controller keeps it
    and stops under control when it runs dry)."""

    k0: int
    refs: tuple[Reference, ...]

    def encode(self, rate_hz: float) -> bytes:
        t0 = ns_of_step(self.k0, rate_hz)
        return cdr.encode_trajectory(t0, REFERENCE_NAMES, [
            ((*r.q, *r.phi, *r.x), (*r.q_dot, *r.phi_dot, *r.x_dot),
             (*r.q_ddot, *r.phi_ddot, *r.x_ddot), ns_of_step(self.k0 + i, rate_hz) - t0)
            for i, r in enumerate(self.refs)])

    @classmethod
    def decode(cls, data: bytes, rate_hz: float) -> ReferenceHorizon:
        try:
            msg = cdr.decode_trajectory(data)
        except ValueError as e:
            raise BadMessage(f"malformed JointTrajectory ({len(data)} bytes): {e}") from None
        k0 = step_of_ns(msg.stamp_ns, rate_hz)
        pick = joint_index(msg.name, REFERENCE_NAMES)  # one order for every point
        n = len(msg.name)
        # the trajectory node's own order: the values as they are, checked all at once
        # (three _checked a point were a third of a horizon's decode)
        as_sent = tuple(msg.name) == REFERENCE_NAMES
        refs = []
        for i, p in enumerate(msg.points):
            # each point's step from its time: a horizon must be one sample per step
            k = step_of_ns(msg.stamp_ns + p.t_ns, rate_hz)
            if k != k0 + i:
                raise BadMessage(f"point {i} is at step {k}, not {k0 + i} (one per step)")
            pos, vel, acc = p.position, p.velocity, p.acceleration
            if not (as_sent and type(pos) is type(vel) is type(acc) is tuple and
                    len(pos) == len(vel) == len(acc) == n and
                    all(map(math.isfinite, pos + vel + acc))):
                pos, vel, acc = (_checked("position", p.position, n, pick),
                                 _checked("velocity", p.velocity, n, pick),
                                 _checked("acceleration", p.acceleration, n, pick))
            refs.append(Reference(time_of_step(k, rate_hz), _pair(pos, 4), _pair(vel, 4),
                                  _pair(acc, 4), _pair(pos, 0), _pair(vel, 0), _pair(acc, 0),
                                  _pair(pos, 2), _pair(vel, 2), _pair(acc, 2)))
        if not refs:
            raise BadMessage("a reference horizon without points")
        return cls(k0, tuple(refs))


@dataclass(frozen=True)
class TorqueRequest:
    """``torque_request``: the controller's requests for step k and the measurement they were
    computed for (the supervisor needs both and then listens to nothing else)."""

    k: int
    requests: Requests
    measured: Measured
    lost_control: bool = False  # stop: the supervisor brakes, requests are no longer obeyed

    def encode(self, rate_hz: float) -> bytes:
        req, m = self.requests, self.measured
        flags = [n for n, ok in ((MAIN_SINGULAR, req.main_valid), (AUX_SINGULAR, req.aux_valid),
                                 (LOST, not self.lost_control)) if not ok]
        return cdr.encode(ns_of_step(self.k, rate_hz), (*REQUEST_NAMES, AHEAD_NAME),
                          (*m.q, *m.phi, *m.x, 0.0), (*m.q_dot, *m.phi_dot, *m.x_dot, 0.0),
                          (*req.main, *req.aux, *req.task_force, req.main_ahead),
                          frame_id=",".join(flags))

    @classmethod
    def decode(cls, msg: JointStateData, rate_hz: float) -> TorqueRequest:
        names = (*REQUEST_NAMES, AHEAD_NAME) if AHEAD_NAME in msg.name else REQUEST_NAMES
        f = read_joints(msg, names, ("position", "velocity", "effort"))
        p, v, e = f["position"], f["velocity"], f["effort"]
        flags = msg.frame_id.split(",")
        k = step_of_ns(msg.stamp_ns, rate_hz)
        t = time_of_step(k, rate_hz)
        ahead = e[6] if len(e) > 6 else 0.0
        req = Requests(t, _pair(e, 0), _pair(e, 2), _pair(e, 4), MAIN_SINGULAR not in flags,
                       AUX_SINGULAR not in flags, ahead)
        meas = Measured(t, _pair(p, 0), _pair(v, 0), _pair(p, 2), _pair(v, 2), _pair(p, 4),
                        _pair(v, 4))
        return cls(k, req, meas, LOST in flags)


@dataclass(frozen=True)
class DriveCommand:
    """``drive_command``: the torques the drives apply for step k (within their limits)."""

    k: int
    main: Vec2
    aux: Vec2

    @property
    def efforts(self) -> tuple[float, float, float, float]:
        return (*self.main, *self.aux)

    def encode(self, rate_hz: float) -> bytes:
        return cdr.encode(ns_of_step(self.k, rate_hz), JOINTS, (), (), self.efforts)

    @classmethod
    def decode(cls, msg: JointStateData, rate_hz: float) -> DriveCommand:
        e = read_joints(msg, JOINTS, ("effort",))["effort"]
        return cls(step_of_ns(msg.stamp_ns, rate_hz), _pair(e, 0), _pair(e, 2))


LASER_NAMES = ("laser",)


@dataclass(frozen=True)
class LaserCommand:
    """``laser``: the beam's power for step k, 0..1 (0: off), as the supervisor commands it
    with that step's drive command (core/job.py's rule and interlock)."""

    k: int
    power: float

    def encode(self, rate_hz: float) -> bytes:
        return cdr.encode(ns_of_step(self.k, rate_hz), LASER_NAMES, (self.power,), (), ())

    @classmethod
    def decode(cls, msg: JointStateData, rate_hz: float) -> LaserCommand:
        p = read_joints(msg, LASER_NAMES, ("position",))["position"]
        if not 0.0 <= p[0] <= 1.0:
            raise BadMessage(f"laser power {p[0]!r} outside 0..1")
        return cls(step_of_ns(msg.stamp_ns, rate_hz), float(p[0]))


ZERO = (0.0, 0.0)


def _one_status(data: bytes, what: str) -> tuple[int, cdr.StatusData]:
    """A DiagnosticArray layout's stamp and its one status; BadMessage otherwise."""
    try:
        stamp, statuses = cdr.decode_status(data)
    except ValueError as e:
        raise BadMessage(f"malformed {what}: {e}") from None
    if len(statuses) != 1:
        raise BadMessage(f"{what} with {len(statuses)} statuses")
    return stamp, statuses[0]


@dataclass(frozen=True)
class SupervisorState:
    """``supervisor/state``: who drives at step k, the blend and the conditioning."""

    k: int
    authority: str
    blend: float
    main_sigma: float
    aux_sigma: float
    level: int = OK

    def encode(self, rate_hz: float) -> bytes:
        return cdr.encode_status(ns_of_step(self.k, rate_hz), self.level, STATE_NAME,
                                 self.authority, HARDWARE_ID,
                                 (("blend", repr(self.blend)),
                                  ("main_sigma", repr(self.main_sigma)),
                                  ("aux_sigma", repr(self.aux_sigma))))

    @classmethod
    def decode(cls, data: bytes, rate_hz: float) -> SupervisorState:
        stamp, st = _one_status(data, "supervisor state")
        values = dict(st.values)
        try:
            blend, main_sigma, aux_sigma = (float(values[n]) for n in
                                            ("blend", "main_sigma", "aux_sigma"))
        except (KeyError, ValueError) as e:
            raise BadMessage(f"supervisor state values {values}: {e}") from None
        return cls(step_of_ns(stamp, rate_hz), st.message, blend, main_sigma, aux_sigma,
                   st.level)


# a stop report's value keys and their types; "none": a figure that does not exist (yet)
_STOP_FIELDS: tuple[tuple[str, type], ...] = (
    ("stop", str), ("reason", str), ("lost_control", bool), ("carried", bool),
    ("t_s", float), ("start_x", float), ("start_y", float), ("at_rest", bool),
    ("at_rest_step", int), ("time_s", float), ("distance_m", float),
    ("peak_torque_nm", float), ("drift_m", float), ("decided_step", int))
_OPTIONAL = {"at_rest_step", "time_s", "distance_m", "decided_step"}


def _text(value: object) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    return value if isinstance(value, str) else repr(value)


def _typed(key: str, kind: type, text: str) -> object:
    if text == "none" and key in _OPTIONAL:
        return None
    if kind is bool:
        if text not in ("true", "false"):
            raise ValueError(f"{key} = {text!r}: not true or false")
        return text == "true"
    if kind is str:
        return text
    value = kind(text)
    if kind is float and not math.isfinite(value):
        raise ValueError(f"{key} = {text!r}: not finite")
    return value


@dataclass(frozen=True)
class StopReport:
    """``stops``: one stop's typed record (core/cell.py), sent when it begins and again when
    the mechanism is at rest (the last report of a stop has its figures)."""

    record: StopRecord

    def encode(self, rate_hz: float) -> bytes:
        r = self.record
        fields = {**r.as_dict(), "start_x": r.start_x[0], "start_y": r.start_x[1]}
        return cdr.encode_status(ns_of_step(r.step, rate_hz), ERROR if r.lost_control else WARN,
                                 r.node, r.cause, HARDWARE_ID,
                                 tuple((key, _text(fields[key])) for key, _ in _STOP_FIELDS))

    @classmethod
    def decode(cls, data: bytes, rate_hz: float) -> StopReport:
        stamp, st = _one_status(data, "stop report")
        if st.message not in POLICY:
            raise BadMessage(f"stop report: unknown cause {st.message!r}")
        values = dict(st.values)
        try:
            f = {key: _typed(key, kind, values.get(key, "none") if key in _OPTIONAL
                             else values[key]) for key, kind in _STOP_FIELDS}
        except (KeyError, ValueError) as e:
            raise BadMessage(f"stop report values {values}: {e}") from None
        start = (float(f.pop("start_x")), float(f.pop("start_y")))  # type: ignore[arg-type]
        return cls(StopRecord(node=st.name, cause=st.message, step=step_of_ns(stamp, rate_hz),
                              start_x=start, **f))  # type: ignore[arg-type]
