"""A controlled stop with every drive (IEC 60204-1 category 2), needing no reference and no
model: joint-space damping until the mechanism is at rest, then a hold at the rest pose.

Why this law is safe at any pose: the drives put power ``sum(tau_i * omega_i)`` into the
mechanism over the main joints (q at D, C) and the auxiliary ones (phi at B, E). With
``tau_i = -clip(d * omega_i, +-limit_i)`` every term is <= 0 (clipping keeps the sign), so the
kinetic energy can only fall, whatever the configuration: also at a type-II position, where
the main drives alone cannot act on the output point along one direction (K_q is singular
there) and the auxiliary drives carry the stop. Once every rate is below ``rest_rate`` the pose
is frozen and a spring pulls back to it; kinetic plus spring energy still only falls, and its
minimum is the frozen pose, so the hold does not drift.

The supervisor carries it on a lost controller, a following error and a lifecycle deactivate
(the controller's requests are no longer obeyed), and the drives on a lost command stream
(core/cell.py's policy); the deceleration is bounded through the torque bound.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from .control import Vec2
from .params import Params
from .plant import saturate

Vec4 = tuple[float, float, float, float]
REST_RATE = 1e-3  # rad/s: below this on every joint the mechanism is at rest


@dataclass
class JointBrake:
    """Step object: ``command(q, q_dot, phi, phi_dot)`` gives (main, aux) torques, N m."""

    damping_nms: float  # d, N m s/rad on each of the four joints
    stiffness_nm_rad: float  # k of the hold, N m/rad on each joint
    main_limit_nm: float
    aux_limit_nm: float
    rest_rate: float = REST_RATE
    anchor: Vec4 | None = None  # the frozen pose (q1, q2, phi1, phi2); None while braking

    @classmethod
    def from_params(cls, params: Params) -> JointBrake:
        s = params.supervisor
        return cls(float(s.stop_damping_nms), float(s.hold_stiffness_nm_rad),
                   float(s.torque_limit_nm), float(s.aux_torque_limit_nm))

    @property
    def at_rest(self) -> bool:
        return self.anchor is not None

    def command(self, q: Vec2, q_dot: Vec2, phi: Vec2, phi_dot: Vec2) -> tuple[Vec2, Vec2]:
        pose = (q[0], q[1], phi[0], phi[1])
        rates = (q_dot[0], q_dot[1], phi_dot[0], phi_dot[1])
        if self.anchor is None and max(map(abs, rates)) < self.rest_rate:
            self.anchor = pose
        anchor = self.anchor or pose  # braking: no spring, the pose is not yet chosen
        d, k = self.damping_nms, self.stiffness_nm_rad
        tau = [-d * w - k * (p - a) for w, p, a in zip(rates, pose, anchor, strict=True)]
        return saturate(tau[:2], self.main_limit_nm), saturate(tau[2:], self.aux_limit_nm)

    def reset(self) -> None:
        """Forget the frozen pose (a new stop brakes first)."""
        self.anchor = None


@dataclass
class StopTrack:
    """The figures of one controlled stop, kept by whoever carries it (the supervisor's
    category 2 stop, the drives' own quick stop): why, from where, time and distance to rest,
    peak torque, and the drift while held. Call ``step`` once per loop step of the stop."""

    reason: str
    lost_control: bool
    start_k: int
    start_x: tuple[float, float]
    rest_k: int | None = None
    rest_x: tuple[float, float] | None = None
    peak_torque_nm: float = 0.0
    drift_m: float = 0.0

    def step(self, k: int, torques: Sequence[float], at_rest: bool,
             point: Callable[[], tuple[float, float] | None]) -> bool:
        """Step ``k`` applied ``torques``; ``point()`` is the output point (None: unknown),
        asked for only once at rest. True on the step the mechanism came to rest."""
        self.peak_torque_nm = max(self.peak_torque_nm, *map(abs, torques))
        if not at_rest:
            return False
        x = point()
        if self.rest_k is None:
            self.rest_k, self.rest_x = k, x
            return True
        if x is not None and self.rest_x is not None:
            self.drift_m = max(self.drift_m, math.dist(self.rest_x, x))
        return False

    def time_s(self, dt: float) -> float:
        return math.nan if self.rest_k is None else (self.rest_k - self.start_k) * dt

    def distance_m(self) -> float:
        return math.nan if self.rest_x is None else math.dist(self.start_x, self.rest_x)

    def values(self, dt: float) -> dict[str, Any]:
        """For /diagnostics, which a person reads (programs read the typed stop report:
        core/cell.py's StopRecord)."""
        return {"stop step": self.start_k, "stop at rest": self.rest_k is not None,
                "stop time s": self.time_s(dt), "stop distance m": self.distance_m(),
                "stop peak torque N m": self.peak_torque_nm, "stop drift m": self.drift_m}
