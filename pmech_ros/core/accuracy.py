"""Positioning accuracy: how errors of every geometric parameter move the output point (§4).

With the drives holding their encoder angles (delta q = 0), the total differential of the
constraints F(x, y, p) = 0 gives (derived here, ERRATA 4; the printed delta x, delta y mix
indices and drop a sign)::

    A delta_X + (dF/dp) delta_p = 0   =>   delta_X = -A^-1 (dF/dp) delta_p = S delta_p

for each parameter separately (ERRATA 5): base coordinates of D and C, the four link lengths,
and the two drive zero offsets. With F_1 = l2L^2 - |X - B|^2, B = D + l1L (cos, sin)(q1 + o1):
dF_1/dD = 2 r_1, dF_1/dl1L = 2 r_1 . (cos, sin), dF_1/dl2L = 2 l2L, dF_1/do1 = 2 r_1 . t_1.

The exact deviation re-solves FK with the perturbed geometry (same assembly mode).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import kinematics as kin
from .kinematics import Array, Geometry

PARAMETERS = ("base_left_x", "base_left_y", "base_right_x", "base_right_y", "l1_left",
              "l2_left", "l1_right", "l2_right", "q_offset_left", "q_offset_right")


def nominal_vector(geom: Geometry) -> Array:
    return np.concatenate([geom.bases[0], geom.bases[1], [geom.l1[0], geom.l2[0], geom.l1[1],
                           geom.l2[1]], geom.q_offset])


def constraint_param_jacobian(geom: Geometry, q: ArrayLike, point: ArrayLike) -> Array:
    """dF/dp (..., 2, 10) at encoder angles q (true angles q + offset) and point."""
    q = np.asarray(q, dtype=float) + geom.q_offset
    p = np.asarray(point, dtype=float)
    g0 = Geometry(geom.bases, geom.l1, geom.l2, np.zeros(2), geom.laser_mirror)
    b, e = kin.elbows(g0, q)
    r = np.stack([p - b, p - e], -2)
    t = kin.tangents(g0, q)
    u = np.stack([np.cos(q), np.sin(q)], -1)
    out = np.zeros(p.shape[:-1] + (2, 10))
    for arm in (0, 1):
        ri = r[..., arm, :]
        out[..., arm, 2 * arm: 2 * arm + 2] = 2.0 * ri
        out[..., arm, 4 + 2 * arm] = 2.0 * np.sum(ri * u[..., arm, :], -1)
        out[..., arm, 5 + 2 * arm] = 2.0 * geom.l2[arm]
        out[..., arm, 8 + arm] = 2.0 * np.sum(ri * t[..., arm, :], -1)
    return out


def sensitivity(geom: Geometry, q: ArrayLike, point: ArrayLike) -> Array:
    """S = d(x, y)/dp = -A^-1 dF/dp, shape (..., 2, 10)."""
    qt = np.asarray(q, dtype=float) + geom.q_offset
    a_mat, _ = kin.matrices(Geometry(geom.bases, geom.l1, geom.l2, np.zeros(2),
                                     geom.laser_mirror), qt, point)
    return -kin.inv2(a_mat) @ constraint_param_jacobian(geom, q, point)


def perturbed_point(geom: Geometry, q: ArrayLike, delta: ArrayLike, assembly: ArrayLike,
                    strict: bool = True) -> Array:
    """Exact output point for parameter errors ``delta`` (..., 10) at encoder angles q
    (``strict=False``: NaN where the perturbed mechanism has no assembly)."""
    d = np.asarray(delta, dtype=float)
    p = nominal_vector(geom) + d
    qt = np.asarray(q, dtype=float) + p[..., 8:10]
    base_l, base_r = p[..., 0:2], p[..., 2:4]
    b = base_l + p[..., 4:5] * np.stack([np.cos(qt[..., 0]), np.sin(qt[..., 0])], -1)
    e = base_r + p[..., 6:7] * np.stack([np.cos(qt[..., 1]), np.sin(qt[..., 1])], -1)
    l2 = np.stack([p[..., 5], p[..., 7]], -1)
    return kin.fk_from_elbows(b, e, l2, assembly, strict)


def encoder_angles(geom: Geometry, point: ArrayLike, mode: str) -> Array:
    """Encoder angles that put the nominal mechanism at ``point``."""
    return kin.ik(geom, point, mode) - geom.q_offset


def analyse(geom: Geometry, mode: str, point: ArrayLike, tolerance: ArrayLike,
            samples: int = 100_000, seed: int = 0) -> dict[str, Any]:
    """Sensitivities, per-parameter linear vs exact deviation, worst case, RSS, Monte Carlo.

    ``tolerance``: scalar or (10,) half-widths (m for lengths/coordinates, rad for offsets);
    Monte Carlo samples errors uniformly in +-tolerance.
    """
    x = np.asarray(point, dtype=float)
    tol = np.broadcast_to(np.asarray(tolerance, dtype=float), (10,)).copy()
    q = encoder_angles(geom, x, mode)
    qt = q + geom.q_offset
    assembly = float(kin.assembly_of(geom, qt, x))
    s = sensitivity(geom, q, x)
    per = []
    for j, name in enumerate(PARAMETERS):
        d = np.zeros(10)
        d[j] = tol[j]
        exact = perturbed_point(geom, q, d, assembly, strict=False) - x
        linear = s[:, j] * tol[j]
        per.append({"parameter": name, "tolerance": float(tol[j]), "dx_dp": s[:, j].tolist(),
                    "linear": linear.tolist(), "exact": exact.tolist(),
                    "difference": float(np.linalg.norm(exact - linear))})
    worst = np.sum(np.abs(s) * tol, -1)
    rss = np.sqrt(np.sum((s * tol) ** 2, -1))
    rng = np.random.default_rng(seed)
    deltas = rng.uniform(-1.0, 1.0, (samples, 10)) * tol
    # near a type-II position a perturbed mechanism may not assemble there at all (the
    # distal links too short to meet): counted, not an error; the figures are of the rest
    dev = perturbed_point(geom, q, deltas, assembly, strict=False) - x
    assembled = np.all(np.isfinite(dev), -1)
    if not assembled.any():
        raise kin.UnreachableError(f"no sampled mechanism within +-{tol.max():g} assembles at "
                                   "this point: it is on a type-II position")
    dev = dev[assembled]
    radial = np.linalg.norm(dev, axis=-1)
    return {
        "point": x.tolist(),
        "working_mode": mode,
        "q": qt.tolist(),
        "det_a": float(kin.det_a(geom, qt, x)),
        "parameters": per,
        "worst_case": worst.tolist(),
        "worst_case_radial": float(np.hypot(*worst)),
        "rss": rss.tolist(),
        "monte_carlo": {"samples": samples, "std": dev.std(0).tolist(),
                        "max_abs": np.abs(dev).max(0).tolist(),
                        "radial_p99": float(np.quantile(radial, 0.99)),
                        "radial_max": float(radial.max()),
                        "unassembled_fraction": float(1.0 - assembled.mean())},
    }


def worst_case_map(geom: Geometry, mode: str, points: ArrayLike, tolerance: ArrayLike) -> Array:
    """Linear worst-case radial deviation |(sum |S_x| tol, sum |S_y| tol)| over points (NaN
    outside the workspace)."""
    x = np.asarray(points, dtype=float)
    tol = np.broadcast_to(np.asarray(tolerance, dtype=float), (10,))
    q = kin.ik(geom, x, mode, strict=False) - geom.q_offset
    with np.errstate(all="ignore"):
        s = sensitivity(geom, q, x)
        w = np.sum(np.abs(s) * tol, -1)
        return np.hypot(w[..., 0], w[..., 1])
