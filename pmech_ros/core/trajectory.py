"""Reference laws for the output point, their joint-space images, and path checks.

* ``SineLaw``: the paper's test law x = c_x + a_x sin(w t), y = c_y + a_y sin(w t).
* ``SegmentPath``: a cutting contour from a path string, one command per ';'::

      M x y       move (straight line) to x y at the feed rate
      L x y       straight line to x y at the feed rate
      A cx cy a   circular arc about (cx, cy) by angle a (rad, counter-clockwise > 0)
      P x y T     point-to-point straight line to x y in exactly T s

  Each segment runs rest-to-rest with minimum-jerk (quintic) timing, peak speed = feed rate
  (T = 1.875 L / feed), so corners are safe; after the last segment the point holds still.
* ``RetimedSine``: the sine path with a singularity-consistent time law (Briot & Arakelian):
  at each type-II crossing of the main drives the acceleration of A perpendicular to the
  lined-up distal links equals gravity's (0 on a horizontal table), so the main drives pass
  with bounded torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from . import kinematics as kin
from .control import Reference, Vec2
from .kinematics import Array, Geometry
from .params import Params
from .scalar import Model


class PathError(ValueError):
    """A path that cannot be run (message names the first bad point and its time)."""


class Law(Protocol):
    @property
    def duration(self) -> float | None: ...

    def sample(self, t: ArrayLike) -> tuple[Array, Array, Array]: ...


@dataclass(frozen=True)
class SineLaw:
    center: tuple[float, float]
    amplitude: tuple[float, float]
    omega: float
    duration: float | None = None

    def sample1(self, t: float) -> tuple[Vec2, Vec2, Vec2]:
        """One sample in plain floats (the loop's hot path)."""
        w = self.omega
        s, c = math.sin(w * t), math.cos(w * t)
        (cx, cy), (ax, ay) = self.center, self.amplitude
        return ((cx + ax * s, cy + ay * s), (ax * w * c, ay * w * c),
                (-ax * w * w * s, -ay * w * w * s))

    def sample(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        t = np.asarray(t, dtype=float)[..., None]
        s, c = np.sin(self.omega * t), np.cos(self.omega * t)
        center, amp = np.asarray(self.center), np.asarray(self.amplitude)
        return center + amp * s, amp * self.omega * c, -amp * self.omega ** 2 * s


@dataclass(frozen=True)
class FourierLaw:
    """x = center + sum_k a_k sin(k w t) + b_k (cos(k w t) - 1), k = 1..3, per axis: periodic,
    starting at the centre (an excitation trajectory for identification)."""

    center: tuple[float, float]
    coefficients: tuple[tuple[float, ...], tuple[float, ...]]  # (x, y): a1 b1 a2 b2 a3 b3
    omega: float
    duration: float | None = None

    def sample(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        t = np.asarray(t, dtype=float)
        out = [np.zeros(t.shape + (2,)) for _ in range(3)]
        for axis, coef in enumerate(self.coefficients):
            out[0][..., axis] = self.center[axis]
            for k in range(len(coef) // 2):
                a, b = coef[2 * k], coef[2 * k + 1]
                w = (k + 1) * self.omega
                s, c = np.sin(w * t), np.cos(w * t)
                out[0][..., axis] += a * s + b * (c - 1.0)
                out[1][..., axis] += w * (a * c - b * s)
                out[2][..., axis] += -w * w * (a * s + b * c)
        return out[0], out[1], out[2]


@dataclass(frozen=True)
class BrakeLaw:
    """A controlled stop (IEC 60204-1 category 2): from position x0 and velocity v0 at t0, a
    constant deceleration ``decel`` along the direction of motion until at rest, then hold
    there. Replaces a step to zero velocity, which at speed asks the drives for a torque
    impulse (and near type II hands the stop to the weaker auxiliary drives)."""

    t0: float
    x0: Vec2
    v0: Vec2
    decel: float
    duration: float | None = None

    def stop_time(self) -> float:
        return math.hypot(*self.v0) / self.decel

    def stop_point(self) -> Vec2:
        speed = math.hypot(*self.v0)
        if speed == 0.0:
            return self.x0
        d = speed / (2.0 * self.decel)
        return (self.x0[0] + self.v0[0] * d, self.x0[1] + self.v0[1] * d)

    def sample1(self, t: float) -> tuple[Vec2, Vec2, Vec2]:
        speed = math.hypot(*self.v0)
        tau = max(t - self.t0, 0.0)
        if speed == 0.0 or tau >= speed / self.decel:
            return self.stop_point(), (0.0, 0.0), (0.0, 0.0)
        ux, uy = self.v0[0] / speed, self.v0[1] / speed
        s = speed * tau - 0.5 * self.decel * tau * tau  # distance travelled
        v = speed - self.decel * tau
        return ((self.x0[0] + ux * s, self.x0[1] + uy * s), (ux * v, uy * v),
                (-ux * self.decel, -uy * self.decel))

    def sample(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        out = [self.sample1(float(x)) for x in ts]
        return tuple(np.array([o[i] for o in out]) for i in range(3))  # type: ignore[return-value]


def _quintic(tau: Array) -> tuple[Array, Array, Array]:
    tau = np.clip(tau, 0.0, 1.0)
    return (tau ** 3 * (10 - 15 * tau + 6 * tau ** 2), 30 * tau ** 2 * (1 - tau) ** 2,
            60 * tau * (1 - tau) * (1 - 2 * tau))


@dataclass(frozen=True)
class Segment:
    kind: str  # "line" | "arc"
    t0: float
    duration: float
    p0: Array
    p1: Array  # line end; for arcs: center
    angle: float = 0.0  # arcs: sweep

    def length(self) -> float:
        if self.kind == "line":
            return float(np.linalg.norm(self.p1 - self.p0))
        return float(np.linalg.norm(self.p0 - self.p1) * abs(self.angle))

    def end(self) -> Array:
        if self.kind == "line":
            return self.p1
        r = self.p0 - self.p1
        c, s = math.cos(self.angle), math.sin(self.angle)
        return self.p1 + np.array([c * r[0] - s * r[1], s * r[0] + c * r[1]])


class SegmentPath:
    def __init__(self, segments: list[Segment], start: Array):
        self.segments = segments
        self.start = start
        self.duration: float | None = (segments[-1].t0 + segments[-1].duration) if segments else 0.0

    @classmethod
    def parse(cls, text: str, start: ArrayLike, feed_rate: float) -> SegmentPath:
        """Parse a path string (see module docstring); errors name the bad command."""
        p = np.asarray(start, dtype=float)
        t = 0.0
        segs: list[Segment] = []
        for i, raw in enumerate(c for c in text.replace("\n", ";").split(";")):
            cmd = raw.split()
            if not cmd:
                continue
            op, args = cmd[0].upper(), cmd[1:]
            try:
                vals = [float(a) for a in args]
            except ValueError:
                raise PathError(f"path command {i + 1} '{raw.strip()}': arguments must be numbers"
                                ) from None
            want = {"M": 2, "L": 2, "A": 3, "P": 3}.get(op)
            if want is None:
                raise PathError(f"path command {i + 1} '{raw.strip()}': unknown op '{cmd[0]}' "
                                "(expected M, L, A or P)")
            if len(vals) != want or not all(math.isfinite(v) for v in vals):
                raise PathError(f"path command {i + 1} '{raw.strip()}': {op} takes {want} "
                                "finite numbers")
            if op == "A":
                seg = Segment("arc", t, 0.0, p, np.array(vals[:2]), vals[2])
            else:
                seg = Segment("line", t, 0.0, p, np.array(vals[:2]))
            length = seg.length()
            if op == "P":
                if vals[2] <= 0:
                    raise PathError(f"path command {i + 1} '{raw.strip()}': T must be > 0")
                dur = vals[2]
            else:
                dur = 1.875 * length / feed_rate
            if dur <= 0.0:
                continue  # zero-length segment
            seg = Segment(seg.kind, t, dur, seg.p0, seg.p1, seg.angle)
            segs.append(seg)
            t += dur
            p = seg.end()
        return cls(segs, np.asarray(start, dtype=float))

    def sample(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        x = np.tile(self.start, (t.size, 1))
        v = np.zeros_like(x)
        a = np.zeros_like(x)
        if self.segments:
            x[:] = self.segments[-1].end()
        for seg in self.segments:
            on = (t >= seg.t0) & (t < seg.t0 + seg.duration)
            if not np.any(on):
                continue
            s, sd, sdd = _quintic((t[on] - seg.t0) / seg.duration)
            sd, sdd = sd / seg.duration, sdd / seg.duration ** 2
            s, sd, sdd = s[:, None], sd[:, None], sdd[:, None]
            if seg.kind == "line":
                d = seg.p1 - seg.p0
                x[on], v[on], a[on] = seg.p0 + s * d, sd * d, sdd * d
            else:
                r0 = seg.p0 - seg.p1
                th = s * seg.angle
                c, sn = np.cos(th), np.sin(th)
                r = np.concatenate([c * r0[0] - sn * r0[1], sn * r0[0] + c * r0[1]], -1)
                perp = np.concatenate([-r[:, 1:2], r[:, 0:1]], -1)
                w, wd = sd * seg.angle, sdd * seg.angle
                x[on], v[on], a[on] = seg.p1 + r, w * perp, wd * perp - w ** 2 * r
        return x, v, a


def _bump(u: Array) -> tuple[Array, Array]:
    """w(u) = (1 - u^2)^3 on |u| < 1 and its derivative: w(0) = 1, w'(0) = 0, C2."""
    inside = np.abs(u) < 1.0
    one = 1.0 - u * u
    return np.where(inside, one ** 3, 0.0), np.where(inside, -6.0 * u * one ** 2, 0.0)


class RetimedSine:
    """The sine path x(s) = c + a sin s, s in [0, s_end], with speed v(s) = ds/dt shaped near
    each type-II crossing s_c so that n . (x'' v^2 + x' v v') = n . g there."""

    def __init__(self, geom: Geometry, mode: str, law: SineLaw, gravity: Array, s_end: float,
                 width: float = 0.3):
        self.law = law
        self.center, self.amplitude = np.asarray(law.center), np.asarray(law.amplitude)
        s = np.linspace(0.0, s_end, 200001)
        x = self.center + self.amplitude * np.sin(s)[:, None]
        q = kin.ik(geom, x, mode)
        self.crossings = kin.crossings(s, kin.det_a(geom, q, x))
        self.kappa: list[float] = []
        w0 = law.omega
        for sc in self.crossings:
            xc = self.center + self.amplitude * math.sin(sc)
            qc = kin.ik(geom, xc, mode)
            b, _ = kin.elbows(geom, qc)
            r = xc - b
            n = np.array([-r[1], r[0]]) / np.linalg.norm(r)
            d1 = self.amplitude * math.cos(sc)
            d2 = -self.amplitude * math.sin(sc)
            self.kappa.append(float((n @ gravity / w0 ** 2 - n @ d2) / (n @ d1)))
        self.width = width
        v = self.speed(s)[0]
        dt = np.diff(s) * 0.5 * (1.0 / v[1:] + 1.0 / v[:-1])
        self._s = s
        self._t = np.concatenate([[0.0], np.cumsum(dt)])
        self.duration: float | None = float(self._t[-1])

    def speed(self, s: Array) -> tuple[Array, Array]:
        """v(s) = ds/dt and dv/ds."""
        g = np.zeros_like(s)
        gd = np.zeros_like(s)
        for sc, k in zip(self.crossings, self.kappa, strict=False):
            u = (s - sc) / self.width
            w, wd = _bump(u)
            g += k * (s - sc) * w
            gd += k * (w + u * wd)
        v = self.law.omega * np.exp(g)
        return v, v * gd

    def sample(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        t = np.asarray(t, dtype=float)
        s = np.interp(t, self._t, self._s)[..., None]
        v, vd = self.speed(s)
        a = self.amplitude
        d1, d2 = a * np.cos(s), -a * np.sin(s)
        return self.center + a * np.sin(s), d1 * v, d1 * v * vd + d2 * v * v


def from_params(params: Params, start: ArrayLike | None = None) -> Law:
    """The configured reference law."""
    if params.trajectory.kind == "sine":
        law = SineLaw(params.trajectory.center, params.trajectory.amplitude,
                      float(params.trajectory.omega))
        if params.trajectory.retime:
            geom = Geometry.from_params(params)
            return RetimedSine(geom, params.control.working_mode, law,
                               np.array(params.dynamics.gravity),
                               law.omega * float(params.simulation.duration_s))
        return law
    if params.trajectory.kind == "job":
        from .job import job_law  # the job planner builds on this module
        return job_law(params)
    if params.trajectory.kind == "fourier":
        return FourierLaw(params.trajectory.center, (params.trajectory.fourier_x,
                                                     params.trajectory.fourier_y),
                          float(params.trajectory.omega))
    if start is None:
        start = params.trajectory.center
    return SegmentPath.parse(params.trajectory.path, start, params.trajectory.feed_rate)


def reference(model: Model, law: Law, t: float) -> Reference:
    """One reference sample: x_p and its images q_p, phi_p with rates and accelerations."""
    if hasattr(law, "sample1"):
        x, v, a = law.sample1(t)
    else:
        x, v, a = (np.asarray(z, dtype=float).reshape(2).tolist() for z in law.sample(t))
    m = model.maps(x[0], x[1], v[0], v[1])
    ax, ay = a
    return Reference(t, (x[0], x[1]), (v[0], v[1]), (ax, ay), (m.q1, m.q2), (m.qd1, m.qd2),
                     (m.kq11 * ax + m.kq12 * ay + m.cq1, m.kq21 * ax + m.kq22 * ay + m.cq2),
                     (m.phi1, m.phi2), (m.pd1, m.pd2),
                     (m.kp11 * ax + m.kp12 * ay + m.cp1, m.kp21 * ax + m.kp22 * ay + m.cp2))


def check_path(geom: Geometry, mode: str, law: Law, t_end: float, rate_hz: float
               ) -> dict[str, Any]:
    """Check a reference before running it; raise PathError on an unreachable or type-I point.

    Returns ``{"singular_crossings": [{"t", "kind"}...], "min_type1": .., ...}``.
    """
    n = int(round(t_end * rate_hz)) + 1
    t = np.linspace(0.0, t_end, n)
    x, _, _ = law.sample(t)
    q = kin.ik(geom, x, mode, strict=False)
    bad = np.flatnonzero(~np.all(np.isfinite(q), -1))
    if bad.size:
        i = int(bad[0])
        try:
            kin.ik(geom, x[i], mode)
        except kin.UnreachableError as e:
            raise PathError(f"path refused at t = {t[i]:.4f} s: {e}") from None
    type1 = kin.type1_measure(geom, q, x)
    worst = int(np.argmin(np.min(np.abs(type1), -1)))
    if np.min(np.abs(type1[worst])) < 1e-3:
        raise PathError(f"path refused at t = {t[worst]:.4f} s: point ({x[worst, 0]:.6g}, "
                        f"{x[worst, 1]:.6g}) is type-I singular (an arm stretched or folded)")
    found: list[dict[str, Any]] = []
    for kind, values in (("main_type2", kin.type2_measure(geom, q, x)),
                         ("aux_type2", kin.aux_type2_measure(geom, x))):
        times = kin.crossings(t, values)
        for end in (0, -1):  # a path that starts or ends on a singularity touches it
            if abs(values[end]) < 1e-9 and float(t[end]) not in times:
                times.append(float(t[end]))
        found += [{"t": tc, "kind": kind} for tc in times]
    found.sort(key=lambda c: (c["t"], c["kind"]))
    return {"singular_crossings": found,
            "min_type1_measure": float(np.min(np.abs(type1))),
            "min_type2_measure": float(np.min(np.abs(kin.type2_measure(geom, q, x)))),
            "min_aux_type2_measure": float(np.min(np.abs(kin.aux_type2_measure(geom, x))))}
