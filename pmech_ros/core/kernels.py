"""The five-bar's per-configuration equations, each written once.

Every kernel is arithmetic plus the few functions of an ``Ops``: ``SCALAR`` (``math``, plain
floats: the loop's per-step path, where numpy costs a microsecond a call) or ``ARRAY`` (numpy,
any shape: workspace maps and the vectorised modules). So the loop and the maps run the same
equations, and ``scalar.Model`` / ``dynamics.joint_maps`` are thin callers.

Symbols (dynamics.py): bases D = (dx, dy), C = (cx, cy); per arm i the elbow P_i (B, E),
n_i = P_i - base_i = l1_i (cos q_i, sin q_i), t_i = l1_i (-sin q_i, cos q_i), r_i = A - P_i,
rt_i = r_i . t_i; q_dot = K_q X_dot with rows K_q,i = r_i / rt_i, q_ddot = K_q X_ddot + c_q;
phi (interior elbow angle) with rho_i = A - base_i: K_phi,i = rho_i / (l1 l2 sin phi_i).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

Num = Any  # a float (SCALAR) or a numpy array (ARRAY)

# Coulomb friction F tanh(q_dot / COULOMB_RATE): smooth, so RK4 keeps its order; at
# 1e-3 rad/s it is 76 % of F, far below any speed of a job
COULOMB_RATE = 1e-3


class UnreachableError(ValueError):
    """A point or joint configuration outside the workspace (message says where, how far)."""


class Ops:
    """The non-arithmetic functions a kernel needs."""

    def root(self, h2: Num) -> Num:
        """sqrt of a squared half-chord; a negative one (beyond 1e-12) has no solution."""
        raise NotImplementedError

    def acos(self, c: Num) -> Num:
        """arccos of a cosine clipped to [-1, 1] (rounding can step outside)."""
        raise NotImplementedError

    def atan2(self, y: Num, x: Num) -> Num:
        raise NotImplementedError

    def sine(self, c: Num) -> Num:
        """sin phi of phi in [0, pi] from cos phi (clipped): sqrt(1 - c^2)."""
        raise NotImplementedError


class _Scalar(Ops):
    def root(self, h2: Num) -> Num:
        if h2 < -1e-12:
            raise UnreachableError("no intersection")
        return math.sqrt(h2) if h2 > 0.0 else 0.0

    def acos(self, c: Num) -> Num:
        return math.acos(1.0 if c > 1.0 else (-1.0 if c < -1.0 else c))

    def atan2(self, y: Num, x: Num) -> Num:
        return math.atan2(y, x)

    def sine(self, c: Num) -> Num:
        s2 = 1.0 - c * c
        return math.sqrt(s2) if s2 > 0.0 else 0.0


class _Array(Ops):
    def root(self, h2: Num) -> Num:
        # NaN where there is no solution (also for NaN input, e.g. a point on a base)
        return np.where(h2 >= -1e-12, np.sqrt(np.maximum(h2, 0.0)), np.nan)

    def acos(self, c: Num) -> Num:
        return np.arccos(np.clip(c, -1.0, 1.0))

    def atan2(self, y: Num, x: Num) -> Num:
        return np.arctan2(y, x)

    def sine(self, c: Num) -> Num:
        return np.sqrt(np.maximum(1.0 - c * c, 0.0))


SCALAR: Ops = _Scalar()
ARRAY: Ops = _Array()


# -- circle-circle intersection: every position problem of the five-bar is one ---------------

def circle_intersection(px: Num, py: Num, wx: Num, wy: Num, ra2: Num, rb2: Num, side: Num,
                        root: Callable[[Num], Num]) -> tuple[Num, Num]:
    """Where the circles about P (radius^2 ra2) and P + w (radius^2 rb2) meet, on ``side``:
    X = P + k w + side h w_perp (w_perp = w turned +90 deg; h relative to |w|). Every position
    problem of the five-bar is one: IK (the elbow from base and A), FK (A from the elbows),
    and the elbow-angle FK (A from the bases and the distances the angles give).
    ``root``: an Ops' root (a point with no intersection raises, or is NaN in arrays)."""
    d2 = wx * wx + wy * wy
    k = (ra2 - rb2 + d2) / (2.0 * d2)
    h = root(ra2 / d2 - k * k)
    return px + k * wx - side * h * wy, py + k * wy + side * h * wx


@dataclass(frozen=True, slots=True)
class Links:
    """The geometry and working mode as plain floats (``sl``, ``sr``: elbow sides)."""

    dx: float
    dy: float
    cx: float
    cy: float
    l1l: float
    l2l: float
    l1r: float
    l2r: float
    sl: float
    sr: float


class Arms(NamedTuple):
    """Velocity-free terms of both arms at output point (x, y)."""

    nx1: Num  # n_i = P_i - base_i
    ny1: Num
    nx2: Num
    ny2: Num
    rx1: Num  # r_i = A - P_i
    ry1: Num
    rx2: Num
    ry2: Num
    rt1: Num  # r_i . t_i
    rt2: Num
    hx1: Num  # rho_i = A - base_i
    hy1: Num
    hx2: Num
    hy2: Num
    c1: Num  # cos phi_i (unclipped)
    c2: Num


def arms(g: Links, x: Num, y: Num, ops: Ops) -> Arms:
    """Both elbows for output point A (IK in the working mode) and the terms of the maps."""
    hx1, hy1, hx2, hy2 = x - g.dx, y - g.dy, x - g.cx, y - g.cy
    root = ops.root
    l1l, l2l, l1r, l2r = g.l1l, g.l2l, g.l1r, g.l2r
    try:
        nx1, ny1 = circle_intersection(0.0, 0.0, hx1, hy1, l1l * l1l, l2l * l2l, g.sl, root)
        nx2, ny2 = circle_intersection(0.0, 0.0, hx2, hy2, l1r * l1r, l2r * l2r, g.sr, root)
    except UnreachableError:
        raise UnreachableError(f"point ({x:.6g}, {y:.6g}) is unreachable") from None
    rx1, ry1, rx2, ry2 = hx1 - nx1, hy1 - ny1, hx2 - nx2, hy2 - ny2
    c1 = (l1l * l1l + l2l * l2l - hx1 * hx1 - hy1 * hy1) / (2.0 * l1l * l2l)
    c2 = (l1r * l1r + l2r * l2r - hx2 * hx2 - hy2 * hy2) / (2.0 * l1r * l2r)
    # tuple.__new__: a NamedTuple's own constructor is Python code (0.4 us on this path)
    return tuple.__new__(Arms, (nx1, ny1, nx2, ny2, rx1, ry1, rx2, ry2, -rx1 * ny1 + ry1 * nx1,
                                -rx2 * ny2 + ry2 * nx2, hx1, hy1, hx2, hy2, c1, c2))


class Rates(NamedTuple):
    """q_dot = K_q X_dot and q_ddot = K_q X_ddot + c_q (main drives)."""

    k11: Num
    k12: Num
    k21: Num
    k22: Num
    qd1: Num
    qd2: Num
    cq1: Num
    cq2: Num


def main_rates(a: Arms, vx: Num, vy: Num) -> Rates:
    """From r_i . r_i = l2_i^2 differentiated once and twice: r_i . a = rt_i q_ddot_i - h_i,
    h_i = (r_i . n_i) q_dot_i^2 + |r_dot_i|^2, r_dot_i = v - t_i q_dot_i."""
    nx1, ny1, nx2, ny2, rx1, ry1, rx2, ry2, rt1, rt2 = a[:10]  # locals: the hot path
    k11, k12, k21, k22 = rx1 / rt1, ry1 / rt1, rx2 / rt2, ry2 / rt2
    qd1, qd2 = k11 * vx + k12 * vy, k21 * vx + k22 * vy
    ux1, uy1 = vx + ny1 * qd1, vy - nx1 * qd1
    ux2, uy2 = vx + ny2 * qd2, vy - nx2 * qd2
    cq1 = ((rx1 * nx1 + ry1 * ny1) * qd1 * qd1 + ux1 * ux1 + uy1 * uy1) / rt1
    cq2 = ((rx2 * nx2 + ry2 * ny2) * qd2 * qd2 + ux2 * ux2 + uy2 * uy2) / rt2
    return tuple.__new__(Rates, (k11, k12, k21, k22, qd1, qd2, cq1, cq2))


def aux_rows(g: Links, a: Arms, s1: Num, s2: Num) -> tuple[Num, Num, Num, Num]:
    """K_phi (rows rho_i / (l1 l2 sin phi_i)), s_i = sin phi_i."""
    w1, w2 = g.l1l * g.l2l * s1, g.l1r * g.l2r * s2
    return a.hx1 / w1, a.hy1 / w1, a.hx2 / w2, a.hy2 / w2


def aux_rates(g: Links, a: Arms, s1: Num, s2: Num, vx: Num, vy: Num) -> Rates:
    """The same for phi (s_i = sin phi_i): rho_i . X_ddot + |X_dot|^2
    = l1 l2 (sin phi phi_ddot + cos phi phi_dot^2)."""
    p11, p12, p21, p22 = aux_rows(g, a, s1, s2)
    pd1, pd2 = p11 * vx + p12 * vy, p21 * vx + p22 * vy
    v2 = vx * vx + vy * vy
    cp1 = v2 / (g.l1l * g.l2l * s1) - a.c1 / s1 * pd1 * pd1
    cp2 = v2 / (g.l1r * g.l2r * s2) - a.c2 / s2 * pd2 * pd2
    return tuple.__new__(Rates, (p11, p12, p21, p22, pd1, pd2, cp1, cp2))


def phi_sines(a: Arms, ops: Ops) -> tuple[Num, Num, Num, Num]:
    """(phi1, phi2, sin phi1, sin phi2)."""
    return ops.acos(a.c1), ops.acos(a.c2), ops.sine(a.c1), ops.sine(a.c2)


def angles(a: Arms, ops: Ops) -> tuple[Num, Num]:
    """Drive angles q (counter-clockwise from +x)."""
    return ops.atan2(a.ny1, a.nx1), ops.atan2(a.ny2, a.nx2)


def ct_acceleration(pos: Num, vel: Num, ref_pos: Num, ref_vel: Num, ref_acc: Num,
                    gamma0: float, gamma1: float) -> Num:
    """Commanded acceleration that makes the error Delta = pos - ref obey paper eq. 1,
    Delta'' + gamma1 Delta' + gamma0 Delta = 0 (the stable sign, ERRATA 1)."""
    return ref_acc - gamma1 * (vel - ref_vel) - gamma0 * (pos - ref_pos)
