"""Dynamic identification: payload mass, J, viscous and Coulomb friction per main drive from
joint states (positions, rates and efforts of all four drives), e.g. of any bag that follows
msg_docs/.

The model (dynamics.py, derived from the Lagrangian of m at A and J_i on each main drive, as
``forward`` integrates it) is linear in theta = (m, J1, J2, b1, b2, Fc1, Fc2)::

    K_q^T M + K_phi^T M* = m (X_ddot - g) + sum_i K_q,i^T (J_i q_ddot_i + b_i q_dot_i
                                                           + Fc_i tanh(q_dot_i / rate))

two rows per sample, in task space: no inverse of K_q, so samples next to a type-II position
are as usable as any (only K_q^T appears). X from both encoder sets (the supervisor's point
estimate), X_dot from the rates, accelerations by central differences; regressor and target
go through the same zero-phase moving average (a filtered regression: the filter cancels on
both sides, the differentiation noise does not survive it). These seven are the base
parameters of this model: each column is independent of the others on an exciting
trajectory. Bounds keep the result physical (no negative mass, inertia or friction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import dynamics as dyn
from . import kernels as K
from . import kinematics as kin
from .kinematics import Array, Geometry
from .params import Params
from .scalar import Model

NAMES = ("mass_kg", "rotor_inertia_kg_m2", "viscous_friction_nms", "coulomb_friction_nm")


class IdentificationError(ValueError):
    """Data that cannot identify the model (the message says why)."""


@dataclass(frozen=True)
class Samples:
    """Joint states at a fixed period: (n,) times and (n, 2) per quantity (SI, rad)."""

    t: Array
    q: Array
    q_dot: Array
    phi: Array
    phi_dot: Array
    effort_main: Array
    effort_aux: Array

    def __len__(self) -> int:
        return len(self.t)

    def part(self, sl: slice) -> Samples:
        return Samples(*(getattr(self, f)[sl] for f in self.__dataclass_fields__))


def smooth(a: Array, width: int) -> Array:
    """Zero-phase moving average along axis 0 (edges: the shorter window there)."""
    if width <= 1:
        return a
    kernel = np.ones(width) / width
    flat = a.reshape(len(a), -1)
    pad = width // 2
    padded = np.pad(flat, ((pad, width - 1 - pad), (0, 0)), mode="edge")
    out = np.stack([np.convolve(padded[:, j], kernel, mode="valid")
                    for j in range(flat.shape[1])], -1)
    return out.reshape(a.shape)


def start_point(params: Params, q: Array) -> tuple[float, float]:
    """The output point for link angles q in the config's working mode: of the two
    assemblies, the one whose IK in that mode gives q back."""
    geom = Geometry.from_params(params)
    mode = str(params.control.working_mode)
    best, err = None, math.inf
    for assembly in (1.0, -1.0):
        c = kin.fk(geom, q, assembly, strict=False)
        if np.all(np.isfinite(c)):
            e = float(np.nanmax(np.abs(kin.ik(geom, c, mode, strict=False) - q)))
            if e < err:
                best, err = c, e
    if best is None:
        raise IdentificationError(f"the first joint state q = {list(q)} has no assembly in "
                                  "the config's geometry (another mechanism's bag?)")
    return float(best[0]), float(best[1])


def points(params: Params, s: Samples) -> tuple[Array, Array]:
    """The output point and its velocity per sample, from both encoder sets (the estimate
    the controller uses, continued from sample to sample)."""
    from .control import measured_from_joints
    model = Model(params)
    x = np.empty((len(s), 2))
    v = np.empty((len(s), 2))
    prev = start_point(params, s.q[0] + np.asarray(params.geometry.q_offset, dtype=float))
    for i in range(len(s)):
        m = measured_from_joints(model, 0.0, tuple(s.q[i]), tuple(s.q_dot[i]),
                                 tuple(s.phi[i]), tuple(s.phi_dot[i]), prev)
        x[i], v[i] = m.x, m.x_dot
        prev = m.x
    return x, v


def regressor(params: Params, x: Array, v: Array, x_ddot: Array, q_dot: Array,
              q_ddot: Array, effort_main: Array, effort_aux: Array
              ) -> tuple[Array, Array]:
    """(Y (n, 2, 7), target (n, 2)) of the model above at each sample."""
    geom = Geometry.from_params(params)
    maps = dyn.joint_maps(geom, str(params.control.working_mode), x, v)
    kq, kp = maps.k_q, maps.k_phi  # rows: d q_i / d X
    g = np.asarray(params.dynamics.gravity, dtype=float)
    y = np.zeros(x.shape[:-1] + (2, 7))
    y[..., :, 0] = x_ddot - g
    for i in (0, 1):
        row = kq[..., i, :]
        y[..., :, 1 + i] = row * q_ddot[..., i, None]
        y[..., :, 3 + i] = row * q_dot[..., i, None]
        y[..., :, 5 + i] = row * np.tanh(q_dot[..., i, None] / K.COULOMB_RATE)
    target = (np.swapaxes(kq, -1, -2) @ effort_main[..., None])[..., 0] + (
        np.swapaxes(kp, -1, -2) @ effort_aux[..., None])[..., 0]
    return y, target


def rows_from_samples(params: Params, s: Samples, width: int) -> tuple[Array, Array, Array]:
    """Filtered regressor and target from measured samples, and the estimated points.

    Rates and accelerations are central differences of the positions (zero phase), not the
    drives' own rates, which lag behind their filter. A message's effort is the torque held
    over the period before it (zero-order hold), so the central difference at a reading sees
    the mean of that torque and the next one; and a reading is ``control.
    measurement_delay_steps`` periods older than its message."""
    dt = float(np.median(np.diff(s.t)))
    d = int(params.control.measurement_delay_steps)
    n = len(s) - d - 1

    def mid(e: Array) -> Array:
        return 0.5 * (e[:n] + e[1:n + 1])
    s = Samples(s.t[d:d + n], s.q[d:d + n], s.q_dot[d:d + n], s.phi[d:d + n],
                s.phi_dot[d:d + n], mid(s.effort_main), mid(s.effort_aux))
    x, _ = points(params, s)
    v = np.gradient(x, dt, axis=0)
    q_dot = np.gradient(s.q, dt, axis=0)
    y, target = regressor(params, x, v, np.gradient(v, dt, axis=0), q_dot,
                          np.gradient(q_dot, dt, axis=0), s.effort_main, s.effort_aux)
    return smooth(y, width), smooth(target, width), x


@dataclass
class Result:
    """Identified parameters with standard deviations; figures of the fit."""

    mass_kg: float
    rotor_inertia_kg_m2: list[float]
    viscous_friction_nms: list[float]
    coulomb_friction_nm: list[float]
    mass_kg_std: float
    rotor_inertia_kg_m2_std: list[float]
    viscous_friction_nms_std: list[float]
    coulomb_friction_nm_std: list[float]
    condition_number: float
    validation_rms_nm: float
    validation_rms_before_nm: float
    samples_fit: int
    samples_validation: int
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "extra"} | self.extra

    @property
    def theta(self) -> Array:
        return np.array([self.mass_kg, *self.rotor_inertia_kg_m2, *self.viscous_friction_nms,
                         *self.coulomb_friction_nm])


def theta_of(params: Params) -> Array:
    d = params.dynamics
    return np.array([d.mass, *d.rotor_inertia, *d.viscous_friction, *d.coulomb_friction],
                    dtype=float)


def identify(params: Params, s: Samples, validation: float = 0.25,
             smooth_s: float = 0.04) -> Result:
    """Fit theta to ``s`` (the last ``validation`` fraction held back to judge it).

    ``smooth_s``: the filter's width. 40 ms: on the realistic profile's excitation (23-bit
    encoders, 1 kHz) 10 ms left J off by 17 %, 40 ms by 1.7 %; the trajectory's third
    harmonic (1.5 Hz) passes it unchanged."""
    from scipy.optimize import lsq_linear  # bounded least squares; imported only here

    if len(s) < 200:
        raise IdentificationError(f"{len(s)} joint states: at least 200 are needed (0.2 s at "
                                  "1 kHz; an exciting trajectory of seconds is better)")
    steps = np.diff(s.t)
    dt = float(np.median(steps))
    if dt <= 0 or np.any(np.abs(steps - dt) > 0.01 * dt):
        i = int(np.argmax(np.abs(steps - dt)))
        raise IdentificationError(f"joint states are not evenly spaced: {steps[i] * 1e3:.3g} "
                                  f"ms after t = {s.t[i]:.4f} s against {dt * 1e3:.3g} ms (a "
                                  "gap; record a run without missed steps, e.g. lockstep)")
    width = max(1, int(round(smooth_s / dt)))
    y, target, x = rows_from_samples(params, s, width)
    geom = Geometry.from_params(params)
    maps = dyn.joint_maps(geom, str(params.control.working_mode), x, np.zeros_like(x))
    kq = maps.k_q
    det = np.linalg.det(kq)
    n = len(s)
    edge = width + 2  # the differences and the filter spoil the first and last samples
    cut = int(round(n * (1.0 - validation)))
    fit = slice(edge, cut - width)
    val = slice(cut + width, n - edge)
    a = y[fit].reshape(-1, 7)
    b = target[fit].reshape(-1)
    scale = np.linalg.norm(a, axis=0)
    if np.any(scale == 0):
        missing = [i for i in range(7) if scale[i] == 0]
        raise IdentificationError(f"the data do not excite parameter(s) {missing} at all "
                                  "(e.g. a drive that never moved): use `pmech excite`")
    a_s = a / scale
    sv = np.linalg.svd(a_s, compute_uv=False)
    cond = float(sv[0] / sv[-1])
    sol = lsq_linear(a_s, b, bounds=(0.0, np.inf), method="bvls")
    theta = sol.x / scale
    r = b - a @ theta
    dof = max(len(b) - 7, 1)
    cov = float(r @ r / dof) * np.linalg.pinv(a_s.T @ a_s) / np.outer(scale, scale)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))

    def main_torque_rms(th: Array) -> float:
        # the drives' torque residual: K_q^-T of the task-space residual, where |det K_q|
        # is above a tenth of its median (K_q^-T blows up where K_q is singular, type I)
        rv = target[val] - y[val] @ th
        kv = kq[val]
        good = np.abs(det[val]) > 0.1 * np.median(np.abs(det[val]))
        m = np.linalg.solve(np.swapaxes(kv[good], -1, -2), rv[good][..., None])[..., 0]
        return float(np.sqrt(np.mean(m ** 2))) if len(m) else math.nan

    return Result(
        mass_kg=float(theta[0]), rotor_inertia_kg_m2=theta[1:3].tolist(),
        viscous_friction_nms=theta[3:5].tolist(), coulomb_friction_nm=theta[5:7].tolist(),
        mass_kg_std=float(std[0]), rotor_inertia_kg_m2_std=std[1:3].tolist(),
        viscous_friction_nms_std=std[3:5].tolist(), coulomb_friction_nm_std=std[5:7].tolist(),
        condition_number=cond, validation_rms_nm=main_torque_rms(theta),
        validation_rms_before_nm=main_torque_rms(theta_of(params)),
        samples_fit=cut - width - edge, samples_validation=n - edge - cut - width)


def overlay_yaml(result: Result) -> str:
    """A ROS params file with the identified dynamics only (an overlay over the config)."""
    def pair(v: list[float]) -> str:
        return f"[{v[0]:.6g}, {v[1]:.6g}]"
    return "\n".join([
        "# pmech identify: the identified dynamics, an overlay over the config",
        f"# validation torque RMS {result.validation_rms_before_nm:.4g} -> "
        f"{result.validation_rms_nm:.4g} N m, condition number {result.condition_number:.3g}",
        "/**:", "  ros__parameters:", "    dynamics:",
        f"      mass: {result.mass_kg:.6g}",
        f"      rotor_inertia: {pair(result.rotor_inertia_kg_m2)}",
        f"      viscous_friction: {pair(result.viscous_friction_nms)}",
        f"      coulomb_friction: {pair(result.coulomb_friction_nm)}", ""])
