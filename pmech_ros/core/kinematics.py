"""Kinematics of the five-bar RR-RR (paper §2-3, eq. 3, 4, 6), derived afresh (ERRATA 3-5).

Symbols (paper -> code)::

         A (x, y)  output point, mass m
        / \\
   l2L /   \\ l2R        distal links BA, EA  (paper L2)
      B     E            elbows: auxiliary drives, angles phi1, phi2
  l1L  \\   /  l1R        proximal links DB, CE (paper L1)
        D   C            main drives, angles q1, q2 (counter-clockwise from +x)

Constraint equations, **left arm first** (the paper pairs F1 with C and q2; we pair F_1 with
D and q1, so B = dF/dq is diagonal and det A changes sign only)::

    F_i = l2_i^2 - |A - P_i(q_i)|^2 = 0,   P_1 = B, P_2 = E
    A = dF/d(x, y) = -2 [r_1^T; r_2^T],  r_i = A - P_i
    B = dF/dq = diag(2 r_i . t_i),       t_i = dP_i/dq_i = l1_i (-sin q_i, cos q_i)
    A V = -B q_dot                        (eq. 4), so V = jac q_dot, jac = -A^-1 B

Type II (det A = 0): the distal links line up. Type I (det B = 0): an arm is stretched or
folded. Auxiliary drives (eq. 6 with ERRATA 3): |A - base_i|^2 = l1^2 + l2^2 - 2 l1 l2 cos phi_i,
phi_i in (0, pi) the interior elbow angle; their type II is A, D, C collinear (ERRATA 7).

Working modes name the elbow side, left arm first, for the arm as seen with A above the
bases: ``out`` puts the elbow away from the centre line (the usual Lambda posture is
``out-out``). In signs: the left elbow B is ``out`` when (A - D) x (B - D) > 0, the right
elbow E is ``out`` when (A - C) x (E - C) < 0; the sign persists wherever the arm is not
stretched. Assembly mode = sign of (A - B) x (A - E), i.e. sign(det A) (+1: A above BE).

Every function is vectorised: points (..., 2), angles (..., 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .kernels import ARRAY, circle_intersection
from .kernels import UnreachableError as UnreachableError  # re-exported: IK and FK raise it
from .params import MODES, Params

Array = NDArray[np.float64]

# sign sigma of the elbow for IK: B = P + a u + sigma h u_perp (u_perp = u rotated +90 deg)
_MODE_SIGMA = {
    "out-out": (1.0, -1.0),
    "in-in": (-1.0, 1.0),
    "out-in": (1.0, 1.0),
    "in-out": (-1.0, -1.0),
}


@dataclass(frozen=True)
class Geometry:
    """The validated geometry: bases D, C; link lengths per arm [left, right]."""

    bases: Array  # (2, 2): rows D, C
    l1: Array  # (2,): DB, CE
    l2: Array  # (2,): BA, EA
    q_offset: Array  # (2,)
    laser_mirror: Array  # (2,): F

    @classmethod
    def from_params(cls, p: Params) -> Geometry:
        return cls(
            bases=np.array([p.geometry.base_left, p.geometry.base_right], dtype=float),
            l1=np.array([p.geometry.l1_left, p.geometry.l1_right], dtype=float),
            l2=np.array([p.geometry.l2_left, p.geometry.l2_right], dtype=float),
            q_offset=np.array(p.geometry.q_offset, dtype=float),
            laser_mirror=np.array(p.geometry.laser_mirror, dtype=float),
        )


def mode_sigma(mode: str) -> tuple[float, float]:
    if mode not in _MODE_SIGMA:
        raise ValueError(f"unknown working mode '{mode}': expected one of {', '.join(MODES)}")
    return _MODE_SIGMA[mode]


def _cross(ax: Array, ay: Array, bx: Array, by: Array) -> Array:
    return ax * by - ay * bx


def _elbow(base: Array, l1: float, l2: float, px: Array, py: Array, sigma: float,
           strict: bool, arm: str) -> tuple[Array, Array]:
    """Elbow of one arm for output point p: circle(base, l1) meets circle(p, l2)."""
    wx, wy = px - base[0], py - base[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        bx, by = circle_intersection(base[0], base[1], wx, wy, l1 * l1, l2 * l2, sigma,
                                     ARRAY.root)
    bad = ~np.isfinite(bx)  # no intersection, or A on the base
    if strict and np.any(bad):
        d2 = wx * wx + wy * wy
        i = int(np.flatnonzero(np.ravel(bad))[0])
        x, y = float(np.ravel(px * np.ones_like(d2))[i]), float(np.ravel(py * np.ones_like(d2))[i])
        d = float(np.sqrt(np.ravel(d2)[i]))
        reach, inner = l1 + l2, abs(l1 - l2)
        if d > reach:
            why = f"{d - reach:.6g} m beyond the reach {reach:g} m of the {arm} arm"
        else:
            why = f"{inner - d:.6g} m inside the {arm} arm's dead zone (radius {inner:g} m)"
        raise UnreachableError(f"point ({x:.6g}, {y:.6g}) is unreachable: {why} "
                               f"(distance to its base {d:.6g} m)")
    return bx, by


def elbows_from_point(geom: Geometry, point: ArrayLike, mode: str,
                      strict: bool = True) -> tuple[Array, Array]:
    """Elbows B, E (each (..., 2)) for output point A in a working mode."""
    p = np.asarray(point, dtype=float)
    s_l, s_r = mode_sigma(mode)
    bx, by = _elbow(geom.bases[0], geom.l1[0], geom.l2[0], p[..., 0], p[..., 1], s_l, strict,
                    "left")
    ex, ey = _elbow(geom.bases[1], geom.l1[1], geom.l2[1], p[..., 0], p[..., 1], s_r, strict,
                    "right")
    return np.stack([bx, by], -1), np.stack([ex, ey], -1)


def ik(geom: Geometry, point: ArrayLike, mode: str, strict: bool = True) -> Array:
    """Inverse position problem: q (..., 2) for output point A in a working mode.

    These are the true link angles; the encoder reads q - q_offset.
    """
    b, e = elbows_from_point(geom, point, mode, strict)
    q1 = np.arctan2(b[..., 1] - geom.bases[0, 1], b[..., 0] - geom.bases[0, 0])
    q2 = np.arctan2(e[..., 1] - geom.bases[1, 1], e[..., 0] - geom.bases[1, 0])
    return np.stack([q1, q2], -1)


def ik_with_det_a(geom: Geometry, point: ArrayLike, mode: str, strict: bool = True
                  ) -> tuple[Array, Array]:
    """IK and det A in one pass: det A from the IK's elbows, with no extra trigonometry
    (what workspace maps need; 2x faster than ``ik`` then ``det_a``)."""
    p = np.asarray(point, dtype=float)
    b, e = elbows_from_point(geom, p, mode, strict)
    q1 = np.arctan2(b[..., 1] - geom.bases[0, 1], b[..., 0] - geom.bases[0, 0])
    q2 = np.arctan2(e[..., 1] - geom.bases[1, 1], e[..., 0] - geom.bases[1, 0])
    det = 4.0 * _cross(p[..., 0] - b[..., 0], p[..., 1] - b[..., 1], p[..., 0] - e[..., 0],
                       p[..., 1] - e[..., 1])
    return np.stack([q1, q2], -1), det


def elbows(geom: Geometry, q: ArrayLike) -> tuple[Array, Array]:
    """Elbows B, E from drive angles q."""
    q = np.asarray(q, dtype=float)
    b = geom.bases[0] + geom.l1[0] * np.stack([np.cos(q[..., 0]), np.sin(q[..., 0])], -1)
    e = geom.bases[1] + geom.l1[1] * np.stack([np.cos(q[..., 1]), np.sin(q[..., 1])], -1)
    return b, e


def fk_from_elbows(b: Array, e: Array, l2: Array, assembly: ArrayLike = 1.0,
                   strict: bool = True) -> Array:
    """Output point from the elbows: circle(B, l2_left) meets circle(E, l2_right), on the side
    ``assembly`` of BE: (A - B) x (A - E) has the sign of (E - B) x (A - B) = +h d^2.

    ``strict=False`` returns NaN where no assembly exists (for maps) instead of raising."""
    wx, wy = e[..., 0] - b[..., 0], e[..., 1] - b[..., 1]
    l2l, l2r = l2[..., 0], l2[..., 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        ax, ay = circle_intersection(b[..., 0], b[..., 1], wx, wy, l2l * l2l, l2r * l2r,
                                     np.asarray(assembly, dtype=float), ARRAY.root)
    bad = ~np.isfinite(ax)
    if strict and np.any(bad):
        d2 = wx * wx + wy * wy
        i = int(np.flatnonzero(np.ravel(bad))[0])
        d = float(np.sqrt(np.ravel(d2 * np.ones_like(ax))[i]))
        lsum = np.ravel(l2l + l2r + 0 * d2)[i]
        ldiff = np.ravel(np.abs(l2l - l2r) + 0 * d2)[i]
        why = (f"elbow distance |BE| = {d:.6g} m > {lsum:g} m (distal links too short by "
               f"{d - lsum:.6g} m)" if d > lsum else
               f"elbow distance |BE| = {d:.6g} m < {ldiff:g} m")
        raise UnreachableError(f"no assembly for these drive angles: {why}")
    return np.stack([ax, ay], -1)


def fk(geom: Geometry, q: ArrayLike, assembly: ArrayLike = 1.0, strict: bool = True) -> Array:
    """Forward position problem: output point A for drive angles q in an assembly mode."""
    b, e = elbows(geom, q)
    return fk_from_elbows(b, e, geom.l2, assembly, strict)


def fk_track(geom: Geometry, q: ArrayLike, previous_point: ArrayLike) -> Array:
    """FK by continuation: of the two assemblies, the one nearest the previous solution."""
    up, down = fk(geom, q, 1.0), fk(geom, q, -1.0)
    prev = np.asarray(previous_point, dtype=float)
    pick_up = np.sum((up - prev) ** 2, -1) <= np.sum((down - prev) ** 2, -1)
    return np.where(pick_up[..., None], up, down)


def assembly_of(geom: Geometry, q: ArrayLike, point: ArrayLike) -> Array:
    """Assembly sign (+1 / -1) of a configuration: sign of det A."""
    return np.sign(det_a(geom, q, point))


def constraints(geom: Geometry, q: ArrayLike, point: ArrayLike) -> Array:
    """F (..., 2): eq. 3 in left-first order; zero on a valid configuration."""
    b, e = elbows(geom, q)
    p = np.asarray(point, dtype=float)
    f1 = geom.l2[0] ** 2 - np.sum((p - b) ** 2, -1)
    f2 = geom.l2[1] ** 2 - np.sum((p - e) ** 2, -1)
    return np.stack([f1, f2], -1)


def matrices(geom: Geometry, q: ArrayLike, point: ArrayLike) -> tuple[Array, Array]:
    """A = dF/d(x, y) and B = dF/dq, each (..., 2, 2) (eq. 4)."""
    q = np.asarray(q, dtype=float)
    p = np.asarray(point, dtype=float)
    b, e = elbows(geom, q)
    r = np.stack([p - b, p - e], -2)  # (..., 2, 2) rows r_1, r_2
    t = tangents(geom, q)
    a_mat = -2.0 * r
    b_diag = 2.0 * np.sum(r * t, -1)
    b_mat = np.zeros(b_diag.shape + (2,))
    b_mat[..., 0, 0] = b_diag[..., 0]
    b_mat[..., 1, 1] = b_diag[..., 1]
    return a_mat, b_mat


def tangents(geom: Geometry, q: ArrayLike) -> Array:
    """t_i = dP_i/dq_i, rows (..., 2, 2)."""
    q = np.asarray(q, dtype=float)
    s, c = np.sin(q), np.cos(q)
    return np.stack([-s, c], -1) * geom.l1[:, None]


def det2(m: Array) -> Array:
    return m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]


def inv2(m: Array) -> Array:
    """Closed-form 2x2 inverse, vectorised."""
    d = det2(m)
    out = np.empty_like(m)
    out[..., 0, 0] = m[..., 1, 1]
    out[..., 1, 1] = m[..., 0, 0]
    out[..., 0, 1] = -m[..., 0, 1]
    out[..., 1, 0] = -m[..., 1, 0]
    return out / d[..., None, None]


def det_a(geom: Geometry, q: ArrayLike, point: ArrayLike) -> Array:
    """det A = 4 (A - B) x (A - E): zero at type-II singularities (distal links lined up)."""
    b, e = elbows(geom, q)
    p = np.asarray(point, dtype=float)
    return 4.0 * _cross(p[..., 0] - b[..., 0], p[..., 1] - b[..., 1],
                        p[..., 0] - e[..., 0], p[..., 1] - e[..., 1])


def det_b(geom: Geometry, q: ArrayLike, point: ArrayLike) -> Array:
    """det B = prod 2 r_i . t_i: zero at type-I singularities (an arm stretched or folded)."""
    _, b_mat = matrices(geom, q, point)
    return b_mat[..., 0, 0] * b_mat[..., 1, 1]


def jacobian(geom: Geometry, q: ArrayLike, point: ArrayLike) -> Array:
    """Output-point Jacobian dA/dq = -A^-1 B (..., 2, 2)."""
    a_mat, b_mat = matrices(geom, q, point)
    return -inv2(a_mat) @ b_mat


def point_velocity(geom: Geometry, q: ArrayLike, q_dot: ArrayLike, point: ArrayLike) -> Array:
    """V = (x_dot, y_dot) from eq. 4."""
    return (jacobian(geom, q, point) @ np.asarray(q_dot, dtype=float)[..., None])[..., 0]


def accel_bias(geom: Geometry, q: ArrayLike, q_dot: ArrayLike, point: ArrayLike) -> Array:
    """jac_dot q_dot: the output acceleration at q_ddot = 0 (eq. 4 differentiated).

    From r_i . r_i = l2_i^2 twice differentiated: r_i . a = (r_i . t_i) q_ddot_i - h_i with
    h_i = (r_i . n_i) q_dot_i^2 + |r_dot_i|^2, n_i = l1_i (cos q_i, sin q_i).
    """
    q = np.asarray(q, dtype=float)
    qd = np.asarray(q_dot, dtype=float)
    p = np.asarray(point, dtype=float)
    b, e = elbows(geom, q)
    r = np.stack([p - b, p - e], -2)
    t = tangents(geom, q)
    n = np.stack([np.cos(q), np.sin(q)], -1) * geom.l1[:, None]
    v = point_velocity(geom, q, qd, p)
    r_dot = v[..., None, :] - t * qd[..., :, None]
    h = np.sum(r * n, -1) * qd ** 2 + np.sum(r_dot ** 2, -1)
    return -(inv2(r) @ h[..., None])[..., 0]


def sigma_ratio(m: Array) -> Array:
    """sigma_min / sigma_max of 2x2 matrices: a scale-free distance to singularity in [0, 1]."""
    fro2 = np.sum(m * m, axis=(-2, -1))
    d = np.abs(det2(m))
    disc = np.sqrt(np.maximum(fro2 * fro2 - 4.0 * d * d, 0.0))
    s_max2 = 0.5 * (fro2 + disc)
    # sigma_min sigma_max = |det|: no cancellation near a singularity
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s_max2 > 0, d / s_max2, 0.0)


def type2_measure(geom: Geometry, q: ArrayLike, point: ArrayLike) -> Array:
    """sin of the angle between the distal links (signed, = normalised det A)."""
    b, e = elbows(geom, q)
    p = np.asarray(point, dtype=float)
    return det_a(geom, q, p) / (4.0 * geom.l2[0] * geom.l2[1])


def type1_measure(geom: Geometry, q: ArrayLike, point: ArrayLike) -> Array:
    """Per arm, sin of the angle between proximal and distal link (0 when stretched/folded)."""
    _, b_mat = matrices(geom, q, point)
    diag = np.stack([b_mat[..., 0, 0], b_mat[..., 1, 1]], -1)
    return diag / (2.0 * geom.l1 * geom.l2)


# -- auxiliary drives at the elbows (eq. 6, ERRATA 3, 7) -------------------------------------

def phi(geom: Geometry, point: ArrayLike) -> Array:
    """Interior elbow angles phi (..., 2): cos phi = (l1^2 + l2^2 - |A - base|^2) / (2 l1 l2)."""
    p = np.asarray(point, dtype=float)
    rho2 = np.sum((p[..., None, :] - geom.bases) ** 2, -1)
    c = (geom.l1 ** 2 + geom.l2 ** 2 - rho2) / (2.0 * geom.l1 * geom.l2)
    return np.arccos(np.clip(c, -1.0, 1.0))


def aux_matrices(geom: Geometry, point: ArrayLike) -> tuple[Array, Array]:
    """A* = dF*/d(x, y), B* = dF*/dphi for
    F*_i = l1^2 + l2^2 - 2 l1 l2 cos phi_i - |A - base_i|^2."""
    p = np.asarray(point, dtype=float)
    rho = p[..., None, :] - geom.bases
    ph = phi(geom, p)
    a_mat = -2.0 * rho
    diag = 2.0 * geom.l1 * geom.l2 * np.sin(ph)
    b_mat = np.zeros(diag.shape + (2,))
    b_mat[..., 0, 0] = diag[..., 0]
    b_mat[..., 1, 1] = diag[..., 1]
    return a_mat, b_mat


def det_a_aux(geom: Geometry, point: ArrayLike) -> Array:
    """det A* = 4 (A - D) x (A - C): zero when A, D, C are collinear."""
    a_mat, _ = aux_matrices(geom, point)
    return det2(a_mat)


def aux_type2_measure(geom: Geometry, point: ArrayLike) -> Array:
    """sin of the angle DAC (signed): scale-free distance of the aux drives to their type II."""
    p = np.asarray(point, dtype=float)
    rho = p[..., None, :] - geom.bases
    norms = np.linalg.norm(rho, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return _cross(rho[..., 0, 0], rho[..., 0, 1], rho[..., 1, 0], rho[..., 1, 1]) / (
            norms[..., 0] * norms[..., 1])


def aux_jacobian(geom: Geometry, point: ArrayLike) -> Array:
    """dA/dphi = -A*^-1 B*."""
    a_mat, b_mat = aux_matrices(geom, point)
    return -inv2(a_mat) @ b_mat


# -- the laser chain AF (paper §2, Fig. 1) ---------------------------------------------------

def laser_chain(geom: Geometry, point: ArrayLike, velocity: ArrayLike | None = None
                ) -> dict[str, Array]:
    """Beam angle at the fixed mirror F and |AF| (translational pair), with their rates.

    ``beam_angle`` is measured counter-clockwise from +x; ``length`` changes the focus.
    """
    p = np.asarray(point, dtype=float)
    w = p - geom.laser_mirror
    length = np.linalg.norm(w, axis=-1)
    out = {"beam_angle": np.arctan2(w[..., 1], w[..., 0]), "length": length}
    if velocity is not None:
        v = np.asarray(velocity, dtype=float)
        out["length_rate"] = np.sum(w * v, -1) / length
        out["beam_angle_rate"] = _cross(w[..., 0], w[..., 1], v[..., 0], v[..., 1]) / length ** 2
    return out


def crossings(t: ArrayLike, values: ArrayLike) -> list[float]:
    """Times where a sampled signal changes sign (linear interpolation)."""
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    s = np.sign(v)
    idx = np.flatnonzero((s[:-1] * s[1:] < 0) | ((s[1:] == 0) & (s[:-1] != 0)))
    out = []
    for i in idx:
        v0, v1 = v[i], v[i + 1]
        out.append(float(t[i] + (t[i + 1] - t[i]) * v0 / (v0 - v1)) if v0 != v1 else float(t[i]))
    return out
