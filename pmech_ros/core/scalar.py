"""Scalar (one configuration at a time) kernels of the per-step hot path, in plain floats.

Why: numpy costs about a microsecond per call on 2-vectors, and one closed-loop step makes
hundreds of such calls; the same formulas in float arithmetic are ~30x faster. The vectorised
modules (``kinematics``, ``dynamics``) remain the reference: tests check every kernel here
against them to 1e-12. Formulas and symbols are those of ``dynamics.joint_maps``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from . import kernels as K
from .kinematics import UnreachableError, mode_sigma
from .params import Params


class Maps(NamedTuple):
    """Joint values and maps at (X, X_dot): q_dot = K_q X_dot, q_ddot = K_q X_ddot + c_q."""

    q1: float
    q2: float
    qd1: float
    qd2: float
    kq11: float
    kq12: float
    kq21: float
    kq22: float
    cq1: float
    cq2: float
    phi1: float
    phi2: float
    pd1: float
    pd2: float
    kp11: float
    kp12: float
    kp21: float
    kp22: float
    cp1: float
    cp2: float


def _solve2(a11: float, a12: float, a21: float, a22: float, b1: float, b2: float
            ) -> tuple[float, float]:
    det = a11 * a22 - a12 * a21
    return (a22 * b1 - a12 * b2) / det, (a11 * b2 - a21 * b1) / det


def _solve2_t(a11: float, a12: float, a21: float, a22: float, b1: float, b2: float
              ) -> tuple[float, float]:
    """Solve A^T u = b."""
    return _solve2(a11, a21, a12, a22, b1, b2)


# arms, q1, q2, phi1, phi2, sin phi1, sin phi2 of one output point
Geo = tuple[K.Arms, float, float, float, float, float, float]
MEMO_POINTS = 8


def _strict_root(h2: float) -> float:
    """The fast path of ``estimate_point`` wants two distinct assemblies (h^2 > 0)."""
    if not h2 > 0.0:
        raise UnreachableError("tangent")
    return math.sqrt(h2)


class Model:
    """Geometry, inertia and working mode as plain floats."""

    def __init__(self, params: Params):
        self.dx, self.dy = (float(v) for v in params.geometry.base_left)
        self.cx, self.cy = (float(v) for v in params.geometry.base_right)
        self.l1l, self.l2l = float(params.geometry.l1_left), float(params.geometry.l2_left)
        self.l1r, self.l2r = float(params.geometry.l1_right), float(
            params.geometry.l2_right)
        self.sl, self.sr = mode_sigma(str(params.control.working_mode))
        self.m = float(params.dynamics.mass)
        self.j1, self.j2 = (float(v) for v in params.dynamics.rotor_inertia)
        self.gx, self.gy = (float(v) for v in params.dynamics.gravity)
        self.b1, self.b2 = (float(v) for v in params.dynamics.viscous_friction)
        self.fc1, self.fc2 = (float(v) for v in params.dynamics.coulomb_friction)
        # the drives' encoders read q - q_offset (a calibration finds the offsets)
        self.q_off1, self.q_off2 = (float(v) for v in params.geometry.q_offset)
        self.coulomb = bool(self.fc1 or self.fc2)  # off: not a tanh in the hot loop
        self.links = K.Links(self.dx, self.dy, self.cx, self.cy, self.l1l, self.l2l, self.l1r,
                             self.l2r, self.sl, self.sr)
        # the last few points' geometry: one step asks for the reference point, the measured
        # one (the controller, the supervisor) and the plant's state (its sample and the
        # first RK4 stage), each more than once
        self._memo: dict[tuple[float, float], Geo] = {}

    # -- kinematics ------------------------------------------------------------------------
    def elbow(self, px: float, py: float, x: float, y: float, l1: float, l2: float,
              sigma: float) -> tuple[float, float]:
        """One arm's elbow for output point (x, y): circle(base, l1) meets circle(A, l2)."""
        wx, wy = x - px, y - py
        if wx == 0.0 and wy == 0.0:
            raise UnreachableError(f"point ({x:.6g}, {y:.6g}) is unreachable: on a drive axis")
        try:
            return K.circle_intersection(px, py, wx, wy, l1 * l1, l2 * l2, sigma, K.SCALAR.root)
        except UnreachableError:
            raise UnreachableError(f"point ({x:.6g}, {y:.6g}) is unreachable (distance "
                                   f"{math.hypot(wx, wy):.6g} m to base ({px:g}, {py:g}))"
                                   ) from None

    def _geometry(self, x: float, y: float) -> Geo:
        """The velocity-free part of ``maps`` (memoised: the measurement, the controller and
        the supervisor of one step all ask for the same point): arms, q1, q2, phi1, phi2 and
        sin phi1, sin phi2."""
        geo = self._memo.get((x, y))
        if geo is not None:
            return geo
        if (x == self.dx and y == self.dy) or (x == self.cx and y == self.cy):
            raise UnreachableError(f"point ({x:.6g}, {y:.6g}) is unreachable: on a drive axis")
        arms = K.arms(self.links, x, y, K.SCALAR)
        q1, q2 = K.angles(arms, K.SCALAR)
        phi1, phi2, s1, s2 = K.phi_sines(arms, K.SCALAR)
        if len(self._memo) >= MEMO_POINTS:
            self._memo.clear()
        geo = self._memo[(x, y)] = (arms, q1, q2, phi1, phi2, s1, s2)
        return geo

    def check_reachable(self, x: float, y: float) -> None:
        """UnreachableError (or ZeroDivisionError on a base) if no working-mode configuration
        reaches (x, y); its geometry is kept for the next ``maps`` there."""
        self._geometry(x, y)

    def maps(self, x: float, y: float, vx: float, vy: float) -> Maps:
        arms, q1, q2, phi1, phi2, s1, s2 = self._geometry(x, y)
        m = K.main_rates(arms, vx, vy)
        p = K.aux_rates(self.links, arms, s1, s2, vx, vy)
        k11, k12, k21, k22, qd1, qd2, cq1, cq2 = m
        p11, p12, p21, p22, pd1, pd2, cp1, cp2 = p
        return tuple.__new__(Maps, (q1, q2, qd1, qd2, k11, k12, k21, k22, cq1, cq2, phi1, phi2,
                                    pd1, pd2, p11, p12, p21, p22, cp1, cp2))

    def det_a(self, x: float, y: float) -> float:
        """det A = 4 (A - B) x (A - E) (kinematics.det_a), at a point of the working mode."""
        a = self._geometry(x, y)[0]
        return 4.0 * (a.rx1 * a.ry2 - a.ry1 * a.rx2)

    def det_a_aux(self, x: float, y: float) -> float:
        """det A* = 4 (A - D) x (A - C)."""
        return 4.0 * ((x - self.dx) * (y - self.cy) - (y - self.dy) * (x - self.cx))

    # -- dynamics --------------------------------------------------------------------------
    def task_mass(self, mp: Maps) -> tuple[float, float, float]:
        """M_X = m I + K_q^T J K_q as (xx, xy, yy)."""
        return self._task_mass(mp.kq11, mp.kq12, mp.kq21, mp.kq22)

    def _task_mass(self, k11: float, k12: float, k21: float, k22: float
                   ) -> tuple[float, float, float]:
        j1, j2 = self.j1, self.j2
        return (self.m + j1 * k11 ** 2 + j2 * k21 ** 2, j1 * k11 * k12 + j2 * k21 * k22,
                self.m + j1 * k12 ** 2 + j2 * k22 ** 2)

    def forward(self, x: float, y: float, vx: float, vy: float, m1: float, m2: float,
                a1: float, a2: float) -> tuple[float, float]:
        """X_ddot for main torques (m1, m2) and auxiliary torques (a1, a2).

        The lean form of ``task_mass`` / ``task_force`` over ``maps``: no angles (atan2, acos)
        are needed, only the maps, and sin phi = sqrt(1 - cos^2 phi); 4 calls per RK4 step."""
        geo = self._memo.get((x, y))
        arms = geo[0] if geo is not None else K.arms(self.links, x, y, K.SCALAR)
        k11, k12, k21, k22, qd1, qd2, cq1, cq2 = K.main_rates(arms, vx, vy)
        r1 = m1 - self.b1 * qd1 - self.j1 * cq1
        r2 = m2 - self.b2 * qd2 - self.j2 * cq2
        if self.coulomb:
            r1 -= self.fc1 * math.tanh(qd1 / K.COULOMB_RATE)
            r2 -= self.fc2 * math.tanh(qd2 / K.COULOMB_RATE)
        fx = self.m * self.gx + k11 * r1 + k21 * r2
        fy = self.m * self.gy + k12 * r1 + k22 * r2
        if a1 or a2:  # the auxiliary drives act (zero torque adds exactly nothing)
            if geo is not None:
                s1, s2 = geo[5], geo[6]
            else:
                s1, s2 = K.SCALAR.sine(arms.c1), K.SCALAR.sine(arms.c2)
            p11, p12, p21, p22 = K.aux_rows(self.links, arms, s1, s2)
            fx += p11 * a1 + p21 * a2
            fy += p12 * a1 + p22 * a2
        mxx, mxy, myy = self._task_mass(k11, k12, k21, k22)
        det = mxx * myy - mxy * mxy
        return (myy * fx - mxy * fy) / det, (mxx * fy - mxy * fx) / det

    def task_force(self, mp: Maps, ax: float, ay: float) -> tuple[float, float]:
        """W = M_X X_ddot - m g + K_q^T (b q_dot + J c_q)."""
        mxx, mxy, myy = self.task_mass(mp)
        r1 = self.b1 * mp.qd1 + self.j1 * mp.cq1
        r2 = self.b2 * mp.qd2 + self.j2 * mp.cq2
        if self.coulomb:
            r1 += self.fc1 * math.tanh(mp.qd1 / K.COULOMB_RATE)
            r2 += self.fc2 * math.tanh(mp.qd2 / K.COULOMB_RATE)
        return (mxx * ax + mxy * ay - self.m * self.gx + mp.kq11 * r1 + mp.kq21 * r2,
                mxy * ax + myy * ay - self.m * self.gy + mp.kq12 * r1 + mp.kq22 * r2)

    @staticmethod
    def torque_for(k11: float, k12: float, k21: float, k22: float, w: tuple[float, float]
                   ) -> tuple[float, float]:
        """Drive torques u with K^T u = W, for a joint set alone (K = K_q or K_phi)."""
        return _solve2_t(k11, k12, k21, k22, w[0], w[1])

    @staticmethod
    def task_accel(k11: float, k12: float, k21: float, k22: float, c1: float, c2: float,
                   dd1: float, dd2: float) -> tuple[float, float]:
        """X_ddot = K^-1 (joint_ddot - c) for a joint set (K_q, c_q or K_phi, c_phi)."""
        return _solve2(k11, k12, k21, k22, dd1 - c1, dd2 - c2)

    def main_torque(self, mp: Maps, qdd1: float, qdd2: float) -> tuple[float, float]:
        """M = K_q^-T W(X_ddot), X_ddot = K_q^-1 (q_ddot - c_q) (= dynamics.main_torque)."""
        ax, ay = _solve2(mp.kq11, mp.kq12, mp.kq21, mp.kq22, qdd1 - mp.cq1, qdd2 - mp.cq2)
        wx, wy = self.task_force(mp, ax, ay)
        return _solve2_t(mp.kq11, mp.kq12, mp.kq21, mp.kq22, wx, wy)

    def aux_torque(self, mp: Maps, pdd1: float, pdd2: float) -> tuple[float, float]:
        """M* = K_phi^-T W(X_ddot), X_ddot = K_phi^-1 (phi_ddot - c_phi)."""
        ax, ay = _solve2(mp.kp11, mp.kp12, mp.kp21, mp.kp22, pdd1 - mp.cp1, pdd2 - mp.cp2)
        wx, wy = self.task_force(mp, ax, ay)
        return _solve2_t(mp.kp11, mp.kp12, mp.kp21, mp.kp22, wx, wy)

    def rk4(self, x: float, y: float, vx: float, vy: float, torques: tuple[float, ...],
            h: float) -> tuple[float, float, float, float]:
        f = self.forward
        ax1, ay1 = f(x, y, vx, vy, *torques)
        x2, y2 = x + 0.5 * h * vx, y + 0.5 * h * vy
        vx2, vy2 = vx + 0.5 * h * ax1, vy + 0.5 * h * ay1
        ax2, ay2 = f(x2, y2, vx2, vy2, *torques)
        x3, y3 = x + 0.5 * h * vx2, y + 0.5 * h * vy2
        vx3, vy3 = vx + 0.5 * h * ax2, vy + 0.5 * h * ay2
        ax3, ay3 = f(x3, y3, vx3, vy3, *torques)
        x4, y4, vx4, vy4 = x + h * vx3, y + h * vy3, vx + h * ax3, vy + h * ay3
        ax4, ay4 = f(x4, y4, vx4, vy4, *torques)
        k = h / 6.0
        return (x + k * (vx + 2 * vx2 + 2 * vx3 + vx4), y + k * (vy + 2 * vy2 + 2 * vy3 + vy4),
                vx + k * (ax1 + 2 * ax2 + 2 * ax3 + ax4), vy + k * (ay1 + 2 * ay2 + 2 * ay3 + ay4))

    # -- measurement -----------------------------------------------------------------------
    def true_angles(self, q_encoder: Sequence[float]) -> tuple[float, float]:
        """The link angles q of encoder readings (geometry.q_offset added)."""
        return (q_encoder[0] + self.q_off1, q_encoder[1] + self.q_off2)

    def estimate_point(self, q1: float, q2: float, phi1: float, phi2: float, prev_x: float,
                       prev_y: float) -> tuple[float, float]:
        """Output point from both encoder sets: of the main FK's and the aux FK's two
        assemblies, the candidate that satisfies both sets of constraints best (ties: nearest
        to the previous point). Main FK alone is ambiguous at its type II, aux FK alone at A,
        D, C collinear; together they are not (except where both are singular at once)."""
        bx, by = self.dx + self.l1l * math.cos(q1), self.dy + self.l1l * math.sin(q1)
        ex, ey = self.cx + self.l1r * math.cos(q2), self.cy + self.l1r * math.sin(q2)
        rho1_2 = self.l1l ** 2 + self.l2l ** 2 - 2 * self.l1l * self.l2l * math.cos(phi1)
        rho2_2 = self.l1r ** 2 + self.l2r ** 2 - 2 * self.l1r * self.l2r * math.cos(phi2)
        # fast path: the main FK assembly nearest the previous point, if the elbow readings
        # agree with it (they do except within ~1e-7 m of the main type II)
        l2l2, l2r2 = self.l2l ** 2, self.l2r ** 2
        wx, wy = ex - bx, ey - by
        if wx != 0.0 or wy != 0.0:
            pair: tuple[tuple[float, float], tuple[float, float]] | None
            try:
                pair = (K.circle_intersection(bx, by, wx, wy, l2l2, l2r2, 1.0, _strict_root),
                        K.circle_intersection(bx, by, wx, wy, l2l2, l2r2, -1.0, _strict_root))
            except UnreachableError:
                pair = None  # tangent or apart: the general case below decides
            if pair is not None:
                up, down = pair
                if ((up[0] - prev_x) ** 2 + (up[1] - prev_y) ** 2
                        > (down[0] - prev_x) ** 2 + (down[1] - prev_y) ** 2):
                    up, down = down, up
                if (self._aux_residual(up, rho1_2, rho2_2) < 1e-20
                        < self._aux_residual(down, rho1_2, rho2_2)):
                    return up
        # both FKs (main: from the elbows; aux: from the bases and the elbow angles), both
        # assemblies each: the candidate that satisfies both constraint sets best
        cands = []
        for s in (1.0, -1.0):
            for (px, py, ra2, qx, qy, rb2) in ((bx, by, l2l2, ex, ey, l2r2),
                                               (self.dx, self.dy, rho1_2, self.cx, self.cy,
                                                rho2_2)):
                wx, wy = qx - px, qy - py
                if wx == 0.0 and wy == 0.0:
                    continue
                try:
                    cands.append(K.circle_intersection(px, py, wx, wy, ra2, rb2, s,
                                                       K.SCALAR.root))
                except UnreachableError:
                    continue
        if not cands:
            raise UnreachableError("no output point is consistent with the joint readings")
        best, best_cost = cands[0], math.inf
        for x, y in cands:
            f1 = self.l2l ** 2 - (x - bx) ** 2 - (y - by) ** 2
            f2 = self.l2r ** 2 - (x - ex) ** 2 - (y - ey) ** 2
            g1 = rho1_2 - (x - self.dx) ** 2 - (y - self.dy) ** 2
            g2 = rho2_2 - (x - self.cx) ** 2 - (y - self.cy) ** 2
            cost = f1 * f1 + f2 * f2 + g1 * g1 + g2 * g2 + 1e-12 * (
                (x - prev_x) ** 2 + (y - prev_y) ** 2)
            if cost < best_cost:
                best, best_cost = (x, y), cost
        return best

    def _aux_residual(self, p: tuple[float, float], rho1_2: float, rho2_2: float) -> float:
        """Squared residual of the elbow-angle constraints |A - base_i|^2 = rho_i^2 at p."""
        g1 = rho1_2 - (p[0] - self.dx) ** 2 - (p[1] - self.dy) ** 2
        g2 = rho2_2 - (p[0] - self.cx) ** 2 - (p[1] - self.cy) ** 2
        return g1 * g1 + g2 * g2

    def estimate_velocity(self, mp: Maps, qd1: float, qd2: float, pd1: float, pd2: float
                          ) -> tuple[float, float]:
        """Least squares [K_q; K_phi] X_dot = [q_dot; phi_dot]."""
        n11 = mp.kq11 ** 2 + mp.kq21 ** 2 + mp.kp11 ** 2 + mp.kp21 ** 2
        n12 = mp.kq11 * mp.kq12 + mp.kq21 * mp.kq22 + mp.kp11 * mp.kp12 + mp.kp21 * mp.kp22
        n22 = mp.kq12 ** 2 + mp.kq22 ** 2 + mp.kp12 ** 2 + mp.kp22 ** 2
        b1 = mp.kq11 * qd1 + mp.kq21 * qd2 + mp.kp11 * pd1 + mp.kp21 * pd2
        b2 = mp.kq12 * qd1 + mp.kq22 * qd2 + mp.kp12 * pd1 + mp.kp22 * pd2
        return _solve2(n11, n12, n12, n22, b1, b2)

    def sigmas(self, x: float, y: float, q1: float, q2: float) -> tuple[float, float]:
        """sigma_min/sigma_max of A (main) and A* (aux); both are -2 [rows], scale cancels."""
        bx, by = self.dx + self.l1l * math.cos(q1), self.dy + self.l1l * math.sin(q1)
        ex, ey = self.cx + self.l1r * math.cos(q2), self.cy + self.l1r * math.sin(q2)
        return (sigma_ratio(x - bx, y - by, x - ex, y - ey),
                sigma_ratio(x - self.dx, y - self.dy, x - self.cx, y - self.cy))


def sigma_ratio(a: float, b: float, c: float, d: float) -> float:
    """sigma_min / sigma_max of [[a, b], [c, d]]."""
    fro2 = a * a + b * b + c * c + d * d
    det = abs(a * d - b * c)
    disc = math.sqrt(max(fro2 * fro2 - 4.0 * det * det, 0.0))
    smax2 = 0.5 * (fro2 + disc)
    # sigma_min sigma_max = |det|: no cancellation near a singularity
    return det / smax2 if smax2 > 0.0 else 0.0
