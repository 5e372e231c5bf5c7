"""Scalar (one configuration at a time) kernels of the per-step hot path, in plain floats.

Why: numpy costs about a microsecond per call on 2-vectors, and one closed-loop step makes
hundreds of such calls; the same formulas in float arithmetic are ~30x faster. The vectorised
modules (``kinematics``, ``dynamics``) remain the reference: tests check every kernel here
against them to 1e-12. Formulas and symbols are those of ``dynamics.joint_maps``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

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
        self._memo_key: tuple[float, float] | None = None
        self._memo: tuple[float, ...] = ()

    # -- kinematics ------------------------------------------------------------------------
    def elbow(self, px: float, py: float, x: float, y: float, l1: float, l2: float,
              sigma: float) -> tuple[float, float]:
        wx, wy = x - px, y - py
        d2 = wx * wx + wy * wy
        if d2 == 0.0:
            raise UnreachableError(f"point ({x:.6g}, {y:.6g}) is unreachable: on a drive axis")
        k = (l1 * l1 - l2 * l2 + d2) / (2.0 * d2)
        h2 = l1 * l1 / d2 - k * k
        if h2 < -1e-12:
            raise UnreachableError(f"point ({x:.6g}, {y:.6g}) is unreachable "
                                   f"(distance {math.sqrt(d2):.6g} m to base ({px:g}, {py:g}))")
        h = math.sqrt(h2) if h2 > 0.0 else 0.0
        return px + k * wx - sigma * h * wy, py + k * wy + sigma * h * wx

    def _geometry(self, x: float, y: float) -> tuple[float, ...]:
        """The velocity-free part of ``maps`` (memoised: the measurement, the controller and
        the supervisor of one step all ask for the same point)."""
        if (x, y) == self._memo_key:
            return self._memo
        dx, dy, cx, cy = self.dx, self.dy, self.cx, self.cy
        bx, by = self.elbow(dx, dy, x, y, self.l1l, self.l2l, self.sl)
        ex, ey = self.elbow(cx, cy, x, y, self.l1r, self.l2r, self.sr)
        nx1, ny1 = bx - dx, by - dy  # n = l1 (cos q, sin q); t = l1 (-sin q, cos q)
        nx2, ny2 = ex - cx, ey - cy
        rx1, ry1 = x - bx, y - by
        rx2, ry2 = x - ex, y - ey
        rt1 = -rx1 * ny1 + ry1 * nx1
        rt2 = -rx2 * ny2 + ry2 * nx2
        hx1, hy1 = x - dx, y - dy
        hx2, hy2 = x - cx, y - cy
        ll1, ll2 = self.l1l * self.l2l, self.l1r * self.l2r
        c1 = (self.l1l ** 2 + self.l2l ** 2 - hx1 * hx1 - hy1 * hy1) / (2.0 * ll1)
        c2 = (self.l1r ** 2 + self.l2r ** 2 - hx2 * hx2 - hy2 * hy2) / (2.0 * ll2)
        c1 = 1.0 if c1 > 1.0 else (-1.0 if c1 < -1.0 else c1)
        c2 = 1.0 if c2 > 1.0 else (-1.0 if c2 < -1.0 else c2)
        phi1, phi2 = math.acos(c1), math.acos(c2)
        s1, s2 = ll1 * math.sin(phi1), ll2 * math.sin(phi2)
        geo = (nx1, ny1, nx2, ny2, rx1, ry1, rx2, ry2, rt1, rt2, hx1 / s1, hy1 / s1, hx2 / s2,
               hy2 / s2, ll1 * c1 / s1, ll2 * c2 / s2, 1.0 / s1, 1.0 / s2,
               math.atan2(ny1, nx1), math.atan2(ny2, nx2), phi1, phi2)
        self._memo_key, self._memo = (x, y), geo
        return geo

    def maps(self, x: float, y: float, vx: float, vy: float) -> Maps:
        (nx1, ny1, nx2, ny2, rx1, ry1, rx2, ry2, rt1, rt2, p11, p12, p21, p22, cot1, cot2,
         inv1, inv2, q1, q2, phi1, phi2) = self._geometry(x, y)
        k11, k12 = rx1 / rt1, ry1 / rt1
        k21, k22 = rx2 / rt2, ry2 / rt2
        qd1 = k11 * vx + k12 * vy
        qd2 = k21 * vx + k22 * vy
        ux1, uy1 = vx + ny1 * qd1, vy - nx1 * qd1  # r_dot = v - t q_dot
        ux2, uy2 = vx + ny2 * qd2, vy - nx2 * qd2
        cq1 = ((rx1 * nx1 + ry1 * ny1) * qd1 * qd1 + ux1 * ux1 + uy1 * uy1) / rt1
        cq2 = ((rx2 * nx2 + ry2 * ny2) * qd2 * qd2 + ux2 * ux2 + uy2 * uy2) / rt2
        v2 = vx * vx + vy * vy
        pd1 = p11 * vx + p12 * vy
        pd2 = p21 * vx + p22 * vy
        cp1 = v2 * inv1 - cot1 * pd1 * pd1
        cp2 = v2 * inv2 - cot2 * pd2 * pd2
        return Maps(q1, q2, qd1, qd2, k11, k12, k21, k22, cq1, cq2, phi1, phi2, pd1, pd2,
                    p11, p12, p21, p22, cp1, cp2)

    def det_a(self, x: float, y: float) -> float:
        """det A = 4 (A - B) x (A - E) (kinematics.det_a), at a point of the working mode."""
        g = self._geometry(x, y)
        return 4.0 * (g[4] * g[7] - g[5] * g[6])

    def det_a_aux(self, x: float, y: float) -> float:
        """det A* = 4 (A - D) x (A - C)."""
        return 4.0 * ((x - self.dx) * (y - self.cy) - (y - self.dy) * (x - self.cx))

    # -- dynamics --------------------------------------------------------------------------
    def task_mass(self, mp: Maps) -> tuple[float, float, float]:
        j1, j2 = self.j1, self.j2
        return (self.m + j1 * mp.kq11 ** 2 + j2 * mp.kq21 ** 2,
                j1 * mp.kq11 * mp.kq12 + j2 * mp.kq21 * mp.kq22,
                self.m + j1 * mp.kq12 ** 2 + j2 * mp.kq22 ** 2)

    def forward(self, x: float, y: float, vx: float, vy: float, m1: float, m2: float,
                a1: float, a2: float) -> tuple[float, float]:
        """X_ddot for main torques (m1, m2) and auxiliary torques (a1, a2).

        The lean form of ``task_mass`` / ``task_force`` over ``maps``: no angles (atan2, acos)
        are needed, only the maps, and sin(acos c) = sqrt(1 - c^2); 4 calls per RK4 step."""
        dx, dy, cx, cy = self.dx, self.dy, self.cx, self.cy
        l1l, l2l, l1r, l2r = self.l1l, self.l2l, self.l1r, self.l2r
        # the elbows, inline (this is the innermost call of the simulator): see ``elbow``
        hx1, hy1, hx2, hy2 = x - dx, y - dy, x - cx, y - cy
        d1, d2 = hx1 * hx1 + hy1 * hy1, hx2 * hx2 + hy2 * hy2
        k1 = (l1l * l1l - l2l * l2l + d1) / (2.0 * d1)
        k2 = (l1r * l1r - l2r * l2r + d2) / (2.0 * d2)
        e1, e2 = l1l * l1l / d1 - k1 * k1, l1r * l1r / d2 - k2 * k2
        if e1 < -1e-12 or e2 < -1e-12:
            raise UnreachableError(f"point ({x:.6g}, {y:.6g}) is unreachable")
        g1 = self.sl * math.sqrt(e1) if e1 > 0.0 else 0.0
        g2 = self.sr * math.sqrt(e2) if e2 > 0.0 else 0.0
        nx1, ny1 = k1 * hx1 - g1 * hy1, k1 * hy1 + g1 * hx1  # B - D
        nx2, ny2 = k2 * hx2 - g2 * hy2, k2 * hy2 + g2 * hx2  # E - C
        bx, by, ex, ey = dx + nx1, dy + ny1, cx + nx2, cy + ny2
        rx1, ry1, rx2, ry2 = x - bx, y - by, x - ex, y - ey
        rt1 = -rx1 * ny1 + ry1 * nx1
        rt2 = -rx2 * ny2 + ry2 * nx2
        k11, k12, k21, k22 = rx1 / rt1, ry1 / rt1, rx2 / rt2, ry2 / rt2
        qd1 = k11 * vx + k12 * vy
        qd2 = k21 * vx + k22 * vy
        ux1, uy1 = vx + ny1 * qd1, vy - nx1 * qd1
        ux2, uy2 = vx + ny2 * qd2, vy - nx2 * qd2
        cq1 = ((rx1 * nx1 + ry1 * ny1) * qd1 * qd1 + ux1 * ux1 + uy1 * uy1) / rt1
        cq2 = ((rx2 * nx2 + ry2 * ny2) * qd2 * qd2 + ux2 * ux2 + uy2 * uy2) / rt2
        ll1, ll2 = l1l * l2l, l1r * l2r
        c1 = (l1l * l1l + l2l * l2l - d1) / (2.0 * ll1)
        c2 = (l1r * l1r + l2r * l2r - d2) / (2.0 * ll2)
        s1 = ll1 * math.sqrt(max(1.0 - c1 * c1, 0.0))
        s2 = ll2 * math.sqrt(max(1.0 - c2 * c2, 0.0))
        j1, j2 = self.j1, self.j2
        r1 = m1 - self.b1 * qd1 - j1 * cq1
        r2 = m2 - self.b2 * qd2 - j2 * cq2
        fx = self.m * self.gx + k11 * r1 + k21 * r2 + hx1 / s1 * a1 + hx2 / s2 * a2
        fy = self.m * self.gy + k12 * r1 + k22 * r2 + hy1 / s1 * a1 + hy2 / s2 * a2
        mxx = self.m + j1 * k11 * k11 + j2 * k21 * k21
        mxy = j1 * k11 * k12 + j2 * k21 * k22
        myy = self.m + j1 * k12 * k12 + j2 * k22 * k22
        det = mxx * myy - mxy * mxy
        return (myy * fx - mxy * fy) / det, (mxx * fy - mxy * fx) / det

    def task_force(self, mp: Maps, ax: float, ay: float) -> tuple[float, float]:
        """W = M_X X_ddot - m g + K_q^T (b q_dot + J c_q)."""
        mxx, mxy, myy = self.task_mass(mp)
        r1 = self.b1 * mp.qd1 + self.j1 * mp.cq1
        r2 = self.b2 * mp.qd2 + self.j2 * mp.cq2
        return (mxx * ax + mxy * ay - self.m * self.gx + mp.kq11 * r1 + mp.kq21 * r2,
                mxy * ax + myy * ay - self.m * self.gy + mp.kq12 * r1 + mp.kq22 * r2)

    @staticmethod
    def torque_for(k11: float, k12: float, k21: float, k22: float, w: tuple[float, float]
                   ) -> tuple[float, float]:
        """Drive torques u with K^T u = W, for a joint set alone (K = K_q or K_phi)."""
        return _solve2_t(k11, k12, k21, k22, w[0], w[1])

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
    def estimate_point(self, q1: float, q2: float, phi1: float, phi2: float, prev_x: float,
                       prev_y: float) -> tuple[float, float]:
        """Output point from both encoder sets (see control.estimate_point)."""
        bx, by = self.dx + self.l1l * math.cos(q1), self.dy + self.l1l * math.sin(q1)
        ex, ey = self.cx + self.l1r * math.cos(q2), self.cy + self.l1r * math.sin(q2)
        rho1_2 = self.l1l ** 2 + self.l2l ** 2 - 2 * self.l1l * self.l2l * math.cos(phi1)
        rho2_2 = self.l1r ** 2 + self.l2r ** 2 - 2 * self.l1r * self.l2r * math.cos(phi2)
        dx, dy, cx, cy = self.dx, self.dy, self.cx, self.cy
        # fast path: the main FK assembly nearest the previous point, if the elbow readings
        # agree with it (they do except within ~1e-7 m of the main type II)
        wx, wy = ex - bx, ey - by
        d2 = wx * wx + wy * wy
        k = (self.l2l ** 2 - self.l2r ** 2 + d2) / (2.0 * d2) if d2 > 0 else 0.0
        h2 = self.l2l ** 2 / d2 - k * k if d2 > 0 else -1.0
        if h2 > 0.0:
            h = math.sqrt(h2)
            up = (bx + k * wx - h * wy, by + k * wy + h * wx)
            down = (bx + k * wx + h * wy, by + k * wy - h * wx)
            if ((up[0] - prev_x) ** 2 + (up[1] - prev_y) ** 2
                    > (down[0] - prev_x) ** 2 + (down[1] - prev_y) ** 2):
                up, down = down, up
            x, y = up
            g1 = rho1_2 - (x - dx) ** 2 - (y - dy) ** 2
            g2 = rho2_2 - (x - cx) ** 2 - (y - cy) ** 2
            x2, y2 = down
            f1 = rho1_2 - (x2 - dx) ** 2 - (y2 - dy) ** 2
            f2 = rho2_2 - (x2 - cx) ** 2 - (y2 - cy) ** 2
            if g1 * g1 + g2 * g2 < 1e-20 < f1 * f1 + f2 * f2:
                return up
        cands = []
        for s in (1.0, -1.0):
            for (ax_, ay_, l_a, bx_, by_, l_b) in (
                    (bx, by, self.l2l ** 2, ex, ey, self.l2r ** 2),
                    (self.dx, self.dy, rho1_2, self.cx, self.cy, rho2_2)):
                wx, wy = bx_ - ax_, by_ - ay_
                d2 = wx * wx + wy * wy
                if d2 == 0.0:
                    continue
                k = (l_a - l_b + d2) / (2.0 * d2)
                h2 = l_a / d2 - k * k
                if h2 < -1e-12:
                    continue
                h = math.sqrt(h2) if h2 > 0 else 0.0
                cands.append((ax_ + k * wx - s * h * wy, ay_ + k * wy + s * h * wx))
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
