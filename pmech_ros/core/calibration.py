"""Kinematic calibration: the ten geometric parameters (bases D, C; the four links; the two
drive zero offsets) from output points measured by a laser tracker or a camera, with the
encoder angles read at each.

The model is the exact forward position problem of the perturbed mechanism
(`accuracy.perturbed_point`), its Jacobian the sensitivity S = -A^-1 dF/dp of §4
(`accuracy.sensitivity`, checked there against finite differences). Levenberg-Marquardt
(scipy's MINPACK) fits the parameters in scaled units: an offset in rad times the mean link
length is a length, so a singular value compares lengths with lengths. Directions the data
cannot separate (tiny singular values) are named and kept at the nominal; the fit moves only
in the identifiable subspace, so an unidentifiable combination never absorbs noise.

Each point's assembly mode (which of the two FK solutions the mechanism was in) is the one
nearest the measured point under the nominal geometry, so points of any working or assembly
mode can be mixed.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import accuracy as acc
from . import kinematics as kin
from .kinematics import Array, Geometry
from .params import MODES

PARAMETERS = acc.PARAMETERS
# each parameter's config key, and the element of a [x, y] / [left, right] list
CONFIG_KEYS: dict[str, tuple[str, int | None]] = {
    "base_left_x": ("geometry.base_left", 0), "base_left_y": ("geometry.base_left", 1),
    "base_right_x": ("geometry.base_right", 0), "base_right_y": ("geometry.base_right", 1),
    "l1_left": ("geometry.l1_left", None), "l2_left": ("geometry.l2_left", None),
    "l1_right": ("geometry.l1_right", None), "l2_right": ("geometry.l2_right", None),
    "q_offset_left": ("geometry.q_offset", 0), "q_offset_right": ("geometry.q_offset", 1),
}
# below this fraction of the largest singular value a direction is not identifiable:
# 10 um of noise would move it by more than 10 um / 1e-6 = 10 m
IDENTIFIABLE = 1e-6
REQUIRED = ("q1", "q2", "x", "y")
OPTIONAL = ("phi1", "phi2", "mode")


class CalibrationError(ValueError):
    """Bad measurement data: the message names the line or the reason."""


@dataclass(frozen=True)
class Points:
    """Measurements: encoder angles q (n, 2) rad, measured output points x (n, 2) m; the
    elbow encoders phi (n, 2) rad and the working mode where recorded."""

    q: Array
    x: Array
    phi: Array | None = None
    mode: tuple[str, ...] | None = None

    def __len__(self) -> int:
        return len(self.q)

    def subset(self, idx: Array) -> Points:
        return Points(self.q[idx], self.x[idx], None if self.phi is None else self.phi[idx],
                      None if self.mode is None else tuple(self.mode[i] for i in idx))


def parse_points(text: str, source: str = "points") -> Points:
    """A CSV with a header: columns q1, q2, x, y (rad, m), optional phi1, phi2 (rad) and
    mode; any order, other columns ignored. Errors name the line and the column."""
    reader = csv.DictReader(io.StringIO(text))
    header = [h.strip() for h in (reader.fieldnames or [])]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise CalibrationError(f"{source}: line 1: the header needs columns "
                               f"{', '.join(REQUIRED)} (missing {', '.join(missing)})")
    reader.fieldnames = header
    has_phi = "phi1" in header and "phi2" in header
    has_mode = "mode" in header
    rows: list[list[float]] = []
    modes: list[str] = []
    for n, row in enumerate(reader, start=2):
        if not any((v or "").strip() for v in row.values()):
            continue  # a blank line
        values = []
        for col in REQUIRED + (("phi1", "phi2") if has_phi else ()):
            raw = (row.get(col) or "").strip()
            try:
                v = float(raw)
            except ValueError:
                raise CalibrationError(f"{source}: line {n}: column {col}: {raw!r} is not a "
                                       "number") from None
            if not math.isfinite(v):
                raise CalibrationError(f"{source}: line {n}: column {col}: {raw!r} is not a "
                                       "finite number")
            values.append(v)
        if has_mode:
            mode = (row.get("mode") or "").strip()
            if mode not in MODES:
                raise CalibrationError(f"{source}: line {n}: column mode: {mode!r} is not one "
                                       f"of {', '.join(MODES)}")
            modes.append(mode)
        rows.append(values)
    if not rows:
        raise CalibrationError(f"{source}: no measurements after the header")
    a = np.array(rows, dtype=float)
    return Points(a[:, 0:2], a[:, 2:4], a[:, 4:6] if has_phi else None,
                  tuple(modes) if has_mode else None)


def points_csv(points: Points) -> str:
    """The CSV `parse_points` reads (what `pmech calibrate --plan` and tests write)."""
    cols = ["q1", "q2", "x", "y"] + (["phi1", "phi2"] if points.phi is not None else []) + (
        ["mode"] if points.mode is not None else [])
    lines = [",".join(cols)]
    for i in range(len(points)):
        phi = points.phi
        v = [*points.q[i], *points.x[i]] + ([*phi[i]] if phi is not None else [])
        cells = [f"{x:.12g}" for x in v] + ([points.mode[i]] if points.mode is not None else [])
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def geometry_of(nominal: Geometry, vector: Array) -> Geometry:
    """The geometry with parameter vector ``vector`` (10,), in `PARAMETERS` order."""
    p = np.asarray(vector, dtype=float)
    return Geometry(np.array([p[0:2], p[2:4]]), np.array([p[4], p[6]]),
                    np.array([p[5], p[7]]), p[8:10].copy(), nominal.laser_mirror)


def scales(geom: Geometry) -> Array:
    """Per parameter, the length one unit stands for (1 for lengths, the mean link length
    for an offset in rad): the fit's and the SVD's units."""
    return np.array([1.0] * 8 + [float(np.mean([*geom.l1, *geom.l2]))] * 2)


def assemblies(geom: Geometry, points: Points) -> Array:
    """Per point, the assembly mode (+1 / -1) whose FK is nearest the measured point."""
    qt = points.q + geom.q_offset
    up, down = kin.fk(geom, qt, 1.0, strict=False), kin.fk(geom, qt, -1.0, strict=False)
    d_up = np.nan_to_num(np.sum((up - points.x) ** 2, -1), nan=np.inf)
    d_down = np.nan_to_num(np.sum((down - points.x) ** 2, -1), nan=np.inf)
    if np.any(np.isinf(np.minimum(d_up, d_down))):
        i = int(np.flatnonzero(np.isinf(np.minimum(d_up, d_down)))[0])
        raise CalibrationError(f"measurement {i + 1}: the nominal mechanism has no assembly "
                               f"for q = {points.q[i].tolist()} (far from the config?)")
    return np.where(d_up <= d_down, 1.0, -1.0)


def predict(nominal: Geometry, vector: Array, points: Points, assembly: Array,
            strict: bool = True) -> Array:
    """Output points of the mechanism with parameters ``vector`` at the measured q (NaN
    where it has no assembly, with ``strict=False``)."""
    return acc.perturbed_point(nominal, points.q, np.asarray(vector) -
                               acc.nominal_vector(nominal), assembly, strict)


def jacobian(nominal: Geometry, vector: Array, points: Points, assembly: Array,
             strict: bool = True) -> Array:
    """d(predicted points)/d(parameters), (2 n, 10)."""
    geom = geometry_of(nominal, vector)
    x = predict(nominal, vector, points, assembly, strict)
    with np.errstate(invalid="ignore"):
        return acc.sensitivity(geom, points.q, x).reshape(-1, 10)


def name_combination(v: Array) -> str:
    """A right singular vector in words: its components above 0.2, e.g. '0.71 l1_left - 0.71
    base_left_x'."""
    order = np.argsort(-np.abs(v))
    terms = [(float(v[j]), PARAMETERS[j]) for j in order if abs(v[j]) > 0.2]
    if terms and terms[0][0] < 0:
        terms = [(-c, n) for c, n in terms]
    text = " ".join(f"{'-' if c < 0 else '+'} {abs(c):.2f} {n}" for c, n in terms)
    return text.lstrip("+ ")


@dataclass
class Result:
    """What `calibrate` found (m and rad; errors are distances |measured - predicted|)."""

    parameters: dict[str, float]
    change: dict[str, float]
    std: dict[str, float]
    unidentifiable: list[str]
    singular_values: list[float]
    condition_number: float
    n_fit: int
    n_held_back: int
    rms_before_m: float
    rms_after_m: float
    max_before_m: float
    max_after_m: float
    fit_rms_m: float
    phi_rms_before_rad: float | None = None
    phi_rms_after_rad: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "extra"} | self.extra


def held_back(n: int, fraction: float) -> Any:
    """Indices of the held-back points: every k-th, k = round(1 / fraction), the last of each
    group (deterministic, spread over the data as it was measured)."""
    if fraction <= 0.0:
        return np.zeros(0, dtype=int)
    k = max(2, int(round(1.0 / fraction)))
    return np.arange(k - 1, n, k)


def _errors(x: Array, y: Array) -> tuple[float, float]:
    d = np.linalg.norm(x - y, axis=-1)
    return (float(math.sqrt(np.mean(d ** 2))), float(d.max())) if len(d) else (math.nan,
                                                                               math.nan)


def calibrate(nominal: Geometry, points: Points, holdout: float = 0.25) -> Result:
    """Fit the ten parameters to ``points``; judge them on the held-back part."""
    from scipy.optimize import least_squares  # MINPACK's LM; imported only where used

    n = len(points)
    held = held_back(n, holdout)
    fit_idx = np.setdiff1d(np.arange(n), held)
    if 2 * len(fit_idx) < len(PARAMETERS):
        raise CalibrationError(f"{len(fit_idx)} points to fit (after holding back "
                               f"{len(held)}) give {2 * len(fit_idx)} equations for 10 "
                               "parameters: measure at least 5 (better 20 or more)")
    fit, test = points.subset(fit_idx), points.subset(held)
    p0 = acc.nominal_vector(nominal)
    asm_fit, asm_test = assemblies(nominal, fit), assemblies(nominal, test)
    s = scales(nominal)
    j0 = jacobian(nominal, p0, fit, asm_fit) * s
    _, sv, vt = np.linalg.svd(j0, full_matrices=False)
    keep = sv > IDENTIFIABLE * sv[0]
    basis = vt[keep].T  # (10, r): identifiable directions, scaled units
    unidentifiable = [name_combination(v) for v in vt[~keep]]

    def vector(z: Array) -> Array:
        return p0 + s * (basis @ z)

    def residual(z: Array) -> Array:
        # a trial step that disassembles a pose (a weakly identified direction, far out)
        # reads as a 1 m miss there, so LM rejects the step instead of failing
        x = predict(nominal, vector(z), fit, asm_fit, strict=False)
        return np.nan_to_num(x - fit.x, nan=1.0).ravel()

    def jac(z: Array) -> Array:
        j = jacobian(nominal, vector(z), fit, asm_fit, strict=False)
        return (np.nan_to_num(j, nan=0.0) * s) @ basis

    sol = least_squares(residual, np.zeros(basis.shape[1]), jac=jac, method="lm",
                        xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
    p = vector(sol.x)
    r = sol.fun
    dof = max(len(r) - basis.shape[1], 1)
    jr = sol.jac
    cov_z = float(r @ r / dof) * np.linalg.pinv(jr.T @ jr)
    cov = (s[:, None] * basis) @ cov_z @ (s[:, None] * basis).T
    before, max_before = _errors(predict(nominal, p0, test, asm_test), test.x)
    after, max_after = _errors(predict(nominal, p, test, asm_test), test.x)
    fit_rms, _ = _errors(predict(nominal, p, fit, asm_fit), fit.x)
    result = Result(
        parameters=dict(zip(PARAMETERS, map(float, p), strict=True)),
        change=dict(zip(PARAMETERS, map(float, p - p0), strict=True)),
        std=dict(zip(PARAMETERS, map(float, np.sqrt(np.maximum(np.diag(cov), 0.0))),
                     strict=True)),
        unidentifiable=unidentifiable, singular_values=(sv / sv[0]).tolist(),
        condition_number=float(sv[0] / sv[keep][-1]), n_fit=len(fit_idx),
        n_held_back=len(held), rms_before_m=before, rms_after_m=after,
        max_before_m=max_before, max_after_m=max_after, fit_rms_m=fit_rms)
    measured_phi = points.phi
    if measured_phi is not None:
        # the elbow encoders are not in the fit: how well they agree with each geometry
        def phi_rms(g: Geometry) -> float:
            return float(np.sqrt(np.mean((kin.phi(g, points.x) - measured_phi) ** 2)))
        result.phi_rms_before_rad = phi_rms(nominal)
        result.phi_rms_after_rad = phi_rms(geometry_of(nominal, p))
    return result


def overlay_yaml(result: Result) -> str:
    """A ROS params file with the calibrated geometry only: a second ``--params-file`` (or
    `pmech --config C --config this`) over the config."""
    grouped: dict[str, Any] = {}
    for name, (key, index) in CONFIG_KEYS.items():
        v = result.parameters[name]
        leaf = key.split(".", 1)[1]
        if index is None:
            grouped[leaf] = v
        else:
            grouped.setdefault(leaf, [0.0, 0.0])[index] = v
    lines = ["# pmech calibrate: the calibrated geometry, an overlay over the config",
             f"# held-back RMS {result.rms_before_m * 1e6:.1f} um -> "
             f"{result.rms_after_m * 1e6:.1f} um", "/**:", "  ros__parameters:", "    geometry:"]
    for leaf, v in grouped.items():
        text = f"[{v[0]:.9f}, {v[1]:.9f}]" if isinstance(v, list) else f"{v:.9f}"
        lines.append(f"      {leaf}: {text}")
    return "\n".join(lines) + "\n"


def plan(nominal: Geometry, n: int, mode: str, grid: int = 40, margin: float = 0.35
         ) -> Points:
    """``n`` measurement poses in a working mode that make the fit well conditioned: greedy
    D-optimal (each pose adds the most log det of the scaled J^T J) over a grid of the
    reachable workspace above the bases' line (where the paper's jobs run: the laser's
    mirror F is below it), keeping ``margin`` of the largest |det A| and |det B| away from
    both kinds of singular position (D-optimal design drives poses to the edges; 0.35 keeps
    the distal links 17 degrees from stretched, so link errors of millimetres still leave
    every pose assembled)."""
    if n < 5:
        raise CalibrationError(f"--plan {n}: 10 parameters need at least 5 poses")
    reach = float(max(nominal.l1 + nominal.l2))
    lo = nominal.bases.min(0) - reach
    lo[1] = nominal.bases[:, 1].max() + 0.05 * reach
    hi = nominal.bases.max(0) + reach
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], grid), np.linspace(lo[1], hi[1], grid))
    x = np.stack([gx.ravel(), gy.ravel()], -1)
    q, det_a = kin.ik_with_det_a(nominal, x, mode, strict=False)
    ok = np.all(np.isfinite(q), -1)
    x, q, det_a = x[ok], q[ok], det_a[ok]
    det_b = kin.det_b(nominal, q, x)
    ok = (np.abs(det_a) > margin * np.abs(det_a).max()) & (
        np.abs(det_b) > margin * np.abs(det_b).max())
    x, q = x[ok], q[ok] - nominal.q_offset
    if len(x) < n:
        raise CalibrationError(f"only {len(x)} poses of mode {mode} are clear of singular "
                               f"positions; ask for fewer than {n}")
    cand = Points(q, x)
    s = scales(nominal)
    j = (acc.sensitivity(nominal, q, x) * s)  # (m, 2, 10)
    info = 1e-9 * np.eye(10)
    chosen: list[int] = []
    for _ in range(n):
        inv = np.linalg.inv(info)
        # det(I + J_c inv J_c^T) per candidate (2 x 2): the gain of adding it
        gain = np.linalg.det(np.eye(2) + j @ inv @ np.swapaxes(j, -1, -2))
        gain[chosen] = -np.inf
        best = int(np.argmax(gain))
        chosen.append(best)
        info = info + j[best].T @ j[best]
    idx = np.array(chosen)
    return Points(cand.q[idx], cand.x[idx], kin.phi(nominal, cand.x[idx]),
                  tuple([mode] * len(idx)))


def simulate_points(nominal: Geometry, true_vector: Array, poses: Sequence[Array] | Array,
                    mode: str, noise_m: float, seed: int = 0) -> Points:
    """What an instrument would measure on the true mechanism: at each commanded nominal
    pose (output point), the encoders read the true mechanism's angles there (minus its true
    offsets) and the point is measured with Gaussian noise ``noise_m`` per axis."""
    truth = geometry_of(nominal, np.asarray(true_vector, dtype=float))
    x_true = np.asarray(poses, dtype=float)
    q = kin.ik(truth, x_true, mode) - truth.q_offset
    rng = np.random.default_rng(seed)
    x = x_true + rng.normal(0.0, noise_m, x_true.shape)
    return Points(q, x, kin.phi(truth, x_true), tuple([mode] * len(x)))
