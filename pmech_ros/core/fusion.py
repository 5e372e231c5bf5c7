"""The output point from both encoder sets at once: weighted least squares on the loop
constraints, a set that disagrees down-weighted and reported (``control.encoder_sigma_rad``).

Each set alone fixes A: the main encoders put the elbows B, E on their circles and A on
circles of radius l2 about them; the elbow encoders fix |A - D| and |A - C| (rho, from phi).
On a built mechanism the two answers differ by micrometres (compliance, quantisation,
noise), and picking one (``scalar.Model.estimate_point``) throws the other away. Here the four
constraint residuals, in metres,

    r_q,i   = |A - B_i(q_i)| - l2_i              (sensitivity to q_i: l1_i |u_i . t_i|)
    r_phi,i = |A - base_i| - rho_i(phi_i)        (d rho / d phi = l1 l2 sin(phi) / rho)

are each divided by the standard deviation that set's encoder noise gives them, and A is
found by Gauss-Newton from the single-set estimate: the best linear unbiased estimate for
independent readings. A set whose normalised residuals exceed ``OUTLIER_Z`` (a slipped
encoder, a loose coupling) has its weight cut by (OUTLIER_Z / z)^4: it can no longer
pull the point, and the residuals of both sets are reported (``Fused``). Rates are fused the
same way: the least squares [K_q; K_phi] X_dot = [q_dot; phi_dot] with rows so weighted.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .scalar import Maps, Model

OUTLIER_Z = 4.0  # normalised residual beyond which a set is down-weighted
FLOOR_M = 1e-9  # a residual's sigma never below this (a stretched arm senses nothing)
ITERATIONS = 3
# a constraint: centre x, y, radius, q (main set: the elbow's tangent), lever arm, set (0 q, 1 phi)
Row = tuple[float, float, float, float, float, int]


class Fused(NamedTuple):
    """The fused point, each set's RMS constraint residual there (m) and its weight factor
    (1: trusted as configured; < 1: down-weighted as disagreeing)."""

    x: float
    y: float
    residual_q_m: float
    residual_phi_m: float
    weight_q: float
    weight_phi: float


class EncoderFusion:
    """Weighted least squares of both encoder sets (see the module docstring)."""

    def __init__(self, model: Model, sigma_q_rad: float, sigma_phi_rad: float,
                 dt: float = 1e-3):
        if not (sigma_q_rad > 0 and sigma_phi_rad > 0):
            raise ValueError("encoder sigmas must be > 0 (0: no fusion; use estimate_point)")
        self.model = model
        self.sigma_q = float(sigma_q_rad)
        self.sigma_phi = float(sigma_phi_rad)
        self.dt = dt
        self.weights = (1.0, 1.0)  # the last step's set weights, for the rates
        # the last fused point and rate: where the next reading should put the point
        self.last: tuple[float, float, float, float] | None = None
        self.distrusted: int | None = None  # the set (0 q, 1 phi) found disagreeing

    def _rows(self, q1: float, q2: float, phi1: float, phi2: float) -> list[Row]:
        """The four constraints (``Row``): |A - centre| = radius."""
        m = self.model
        rows: list[Row] = []
        for px, py, l1, l2, q in ((m.dx, m.dy, m.l1l, m.l2l, q1), (m.cx, m.cy, m.l1r, m.l2r, q2)):
            rows.append((px + l1 * math.cos(q), py + l1 * math.sin(q), l2, q, l1, 0))
        for px, py, l1, l2, phi in ((m.dx, m.dy, m.l1l, m.l2l, phi1),
                                     (m.cx, m.cy, m.l1r, m.l2r, phi2)):
            r = math.sqrt(max(l1 * l1 + l2 * l2 - 2.0 * l1 * l2 * math.cos(phi), 0.0))
            drho = abs(l1 * l2 * math.sin(phi) / r) if r > 0 else 0.0
            rows.append((px, py, r, 0.0, drho, 1))
        return rows

    def _solve(self, rows: list[Row], x: float, y: float, w_set: tuple[float, float]
               ) -> tuple[float, float, list[float], list[float], bool]:
        """Gauss-Newton on the weighted residuals from (x, y): the point, each set's
        chi^2 and RMS residual (m) there, and whether the normal matrix was regular."""
        chi = [0.0, 0.0]
        rsq = [0.0, 0.0]
        ok = True
        for it in range(ITERATIONS + 1):
            n11 = n12 = n22 = b1 = b2 = 0.0
            chi = [0.0, 0.0]
            rsq = [0.0, 0.0]
            for cx, cy, radius, q, lever, s in rows:
                d = math.hypot(x - cx, y - cy)
                ux, uy = (x - cx) / d, (y - cy) / d
                if s == 0:  # the elbow's tangent t = (-sin q, cos q): d r / d q = -l1 u . t
                    sig = math.hypot(lever * abs(-ux * math.sin(q) + uy * math.cos(q))
                                     * self.sigma_q, FLOOR_M)
                else:
                    sig = math.hypot(lever * self.sigma_phi, FLOOR_M)
                r = d - radius
                chi[s] += (r / sig) ** 2
                rsq[s] += r * r
                w = w_set[s] / (sig * sig)
                n11 += w * ux * ux
                n12 += w * ux * uy
                n22 += w * uy * uy
                b1 -= w * ux * r
                b2 -= w * uy * r
            det = n11 * n22 - n12 * n12
            # regular: not within 1e-6 (relative) of singular
            ok = det > 1e-12 * (n11 + n22) ** 2
            if it == ITERATIONS or not ok:
                break
            x += (n22 * b1 - n12 * b2) / det
            y += (n11 * b2 - n12 * b1) / det
        return x, y, chi, [math.sqrt(v / 2.0) for v in rsq], ok

    def fuse(self, q1: float, q2: float, phi1: float, phi2: float, prev_x: float,
             prev_y: float) -> Fused:
        x0, y0 = self.model.estimate_point(q1, q2, phi1, phi2, prev_x, prev_y)
        rows = self._rows(q1, q2, phi1, phi2)
        x, y, chi, res, _ = self._solve(rows, x0, y0, (1.0, 1.0))
        weights = (1.0, 1.0)
        z = math.sqrt((chi[0] + chi[1]) / 2.0)  # 4 residuals, 2 unknowns
        if z <= 0.5 * OUTLIER_Z:
            self.distrusted = None  # the sets agree again
        if z > OUTLIER_Z:
            # the sets cannot both be right. Each alone fixes the point, so the residuals
            # cannot say which is wrong: the one whose own point is farther from where
            # the last fused point and rate say A is now is (a slip, a glitch). Once
            # chosen it stays distrusted until they agree again (to half the threshold):
            # deciding afresh each step let a steady bias flip the choice back and forth
            bad = self.distrusted
            if bad is None:
                if self.last is not None:
                    lx, ly, lvx, lvy = self.last
                    px, py = lx + lvx * self.dt, ly + lvy * self.dt
                else:
                    px, py = prev_x, prev_y
                far = []
                for alone in ((1.0, 1e-12), (1e-12, 1.0)):
                    ax, ay, _, _, regular = self._solve(rows, x0, y0, alone)
                    far.append(math.hypot(ax - px, ay - py) if regular else -1.0)
                if min(far) >= 0.0:  # both sets alone well posed here (else: the blend)
                    bad = self.distrusted = 0 if far[0] > far[1] else 1
            if bad is not None:
                cut = (OUTLIER_Z / z) ** 4  # redescending: a set far off has no say
                weights = (cut, 1.0) if bad == 0 else (1.0, cut)
                x, y, chi, res, _ = self._solve(rows, x, y, weights)
        self.weights = weights
        return Fused(x, y, res[0], res[1], weights[0], weights[1])

    def velocity(self, mp: Maps, qd1: float, qd2: float, pd1: float, pd2: float
                 ) -> tuple[float, float]:
        """Weighted least squares [K_q; K_phi] X_dot = [q_dot; phi_dot], each set's rows by
        1 / sigma and the set's weight of the last ``fuse``: the model's own least squares
        (``Model.estimate_velocity``) on rows and rates scaled by the square roots."""
        sq = math.sqrt(self.weights[0]) / self.sigma_q
        sp = math.sqrt(self.weights[1]) / self.sigma_phi
        scaled = mp._replace(kq11=sq * mp.kq11, kq12=sq * mp.kq12, kq21=sq * mp.kq21,
                             kq22=sq * mp.kq22, kp11=sp * mp.kp11, kp12=sp * mp.kp12,
                             kp21=sp * mp.kp21, kp22=sp * mp.kp22)
        return self.model.estimate_velocity(scaled, sq * qd1, sq * qd2, sp * pd1, sp * pd2)

    def remember(self, x: float, y: float, vx: float, vy: float) -> None:
        """The step's fused point and rate: the next step's prediction."""
        self.last = (x, y, vx, vy)


def fusion_of(params: object, model: Model) -> EncoderFusion | None:
    """The fusion ``control.encoder_sigma_rad`` asks for (None when it is [0, 0]: the
    single-set estimate, as the paper's exact encoders need)."""
    sq, sp = (float(v) for v in params.control.encoder_sigma_rad)  # type: ignore[attr-defined]
    dt = 1.0 / float(params.simulation.rate_hz)  # type: ignore[attr-defined]
    return EncoderFusion(model, sq, sp, dt) if sq > 0 and sp > 0 else None


class Agreement:
    """How the two sets agreed over a run: the largest RMS residual of each and the steps
    one was down-weighted (summary.json ``encoder_sets``, the controller's diagnostics)."""

    def __init__(self) -> None:
        self.residual_q_max_m = 0.0
        self.residual_phi_max_m = 0.0
        self.downweighted_q = 0
        self.downweighted_phi = 0
        self.steps = 0

    def add(self, f: Fused) -> None:
        self.steps += 1
        self.residual_q_max_m = max(self.residual_q_max_m, f.residual_q_m)
        self.residual_phi_max_m = max(self.residual_phi_max_m, f.residual_phi_m)
        self.downweighted_q += f.weight_q < 1.0
        self.downweighted_phi += f.weight_phi < 1.0

    def as_dict(self) -> dict[str, float | int]:
        return {"residual_q_max_m": self.residual_q_max_m,
                "residual_phi_max_m": self.residual_phi_max_m,
                "downweighted_q_steps": self.downweighted_q,
                "downweighted_phi_steps": self.downweighted_phi, "steps": self.steps}
