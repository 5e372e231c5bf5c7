"""Dynamics of the five-bar: inverse (main and auxiliary drives) and forward, from virtual work.

Model (paper eq. 2; distal links massless as in the paper): a point mass m at A, rotor +
proximal-link inertia J_i about each main drive axis, viscous friction b_i at the main drives,
gravity g in the plane.

Sign convention (ERRATA 2): a drive torque is positive when it does positive work, i.e. the
power delivered is M . q_dot + M* . phi_dot, with M* conjugate to the interior elbow angle phi.
Power balance that the tests check:  M . q_dot + M* . phi_dot = dT/dt + dV/dt + b q_dot^2,
T = 1/2 q_dot^T J q_dot + 1/2 m |V|^2,  V_pot = -m g . A.

Generalized coordinates: the output point X = A. Both joint sets are functions of X in a fixed
working mode: q_dot = K_q X_dot and q_ddot = K_q X_ddot + c_q (likewise phi). K_q stays finite
through a type-II singularity of the main drives (only its inverse, the Jacobian, blows up),
so forward dynamics in X stays valid there; it breaks only at type I (an arm stretched).
Virtual work in X gives::

    M_X X_ddot = m g + K_q^T (M - b q_dot - J c_q) + K_phi^T M*,   M_X = m I + K_q^T J K_q

The paper's auxiliary equation carries "- J q_ddot dq/dphi"; the derivation gives "+" (the rotor
inertia resists like the mass does), see ``aux_torque``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from . import kernels as K
from . import kinematics as kin
from .kinematics import Array, Geometry, inv2
from .params import Params


@dataclass(frozen=True)
class Inertia:
    """Dynamic parameters: m (kg), J (kg m^2, per main drive), g (m/s^2), b (N m s/rad)."""

    mass: float
    rotor_inertia: Array
    gravity: Array
    friction: Array
    coulomb: Array  # F_c (N m), as F_c tanh(q_dot / COULOMB_RATE)

    @classmethod
    def from_params(cls, p: Params) -> Inertia:
        return cls(mass=float(p.dynamics.mass),
                   rotor_inertia=np.array(p.dynamics.rotor_inertia, dtype=float),
                   gravity=np.array(p.dynamics.gravity, dtype=float),
                   friction=np.array(p.dynamics.viscous_friction, dtype=float),
                   coulomb=np.array(p.dynamics.coulomb_friction, dtype=float))

    def friction_torque(self, q_dot: Array) -> Array:
        """b q_dot + F_c tanh(q_dot / COULOMB_RATE): what the main drives lose to friction."""
        return self.friction * q_dot + self.coulomb * np.tanh(q_dot / K.COULOMB_RATE)


@dataclass(frozen=True)
class JointMaps:
    """Joint positions, rates and their affine maps from the task acceleration, at (X, X_dot)."""

    q: Array
    q_dot: Array
    k_q: Array  # (..., 2, 2)  q_dot = k_q X_dot
    c_q: Array  # (..., 2)     q_ddot = k_q X_ddot + c_q
    phi: Array
    phi_dot: Array
    k_phi: Array
    c_phi: Array


def links_of(geom: Geometry, mode: str) -> K.Links:
    """The geometry and working mode as the kernels' plain floats."""
    sl, sr = kin.mode_sigma(mode)
    (dx, dy), (cx, cy) = geom.bases
    return K.Links(float(dx), float(dy), float(cx), float(cy), float(geom.l1[0]),
                   float(geom.l2[0]), float(geom.l1[1]), float(geom.l2[1]), sl, sr)


def joint_maps(geom: Geometry, mode: str, point: ArrayLike, velocity: ArrayLike) -> JointMaps:
    """Both joint sets as functions of the output point (in the working mode): the kernels of
    the per-step path (kernels.py) applied to arrays."""
    x = np.asarray(point, dtype=float)
    v = np.asarray(velocity, dtype=float)
    links = links_of(geom, mode)
    with np.errstate(divide="ignore", invalid="ignore"):
        arms = K.arms(links, x[..., 0], x[..., 1], K.ARRAY)
    if not np.all(np.isfinite(arms.nx1) & np.isfinite(arms.nx2)):
        kin.ik(geom, x, mode)  # raises UnreachableError naming the point and why
    q1, q2 = K.angles(arms, K.ARRAY)
    phi1, phi2, s1, s2 = K.phi_sines(arms, K.ARRAY)
    vx, vy = v[..., 0], v[..., 1]
    m = K.main_rates(arms, vx, vy)
    p = K.aux_rates(links, arms, s1, s2, vx, vy)

    def rows(r: K.Rates) -> Array:
        return np.stack([np.stack([r.k11, r.k12], -1), np.stack([r.k21, r.k22], -1)], -2)
    return JointMaps(np.stack([q1, q2], -1), np.stack([m.qd1, m.qd2], -1), rows(m),
                     np.stack([m.cq1, m.cq2], -1), np.stack([phi1, phi2], -1),
                     np.stack([p.qd1, p.qd2], -1), rows(p), np.stack([p.cq1, p.cq2], -1))


def _t(m: Array) -> Array:
    return np.swapaxes(m, -1, -2)


def _mv(m: Array, v: Array) -> Array:
    return (m @ v[..., None])[..., 0]


def task_mass(inertia: Inertia, maps: JointMaps) -> Array:
    """M_X = m I + K_q^T J K_q (positive definite wherever K_q is finite)."""
    jk = inertia.rotor_inertia[:, None] * maps.k_q
    return inertia.mass * np.eye(2) + _t(maps.k_q) @ jk


def required_task_force(inertia: Inertia, maps: JointMaps, x_ddot: ArrayLike) -> Array:
    """W: the generalized force in X that the drives must supply for X_ddot.

    K_q^T M + K_phi^T M* = W = M_X X_ddot - m g + K_q^T (b q_dot + J c_q).
    """
    a = np.asarray(x_ddot, dtype=float)
    rotor = inertia.friction_torque(maps.q_dot) + inertia.rotor_inertia * maps.c_q
    return _mv(task_mass(inertia, maps), a) - inertia.mass * inertia.gravity + _mv(
        _t(maps.k_q), rotor)


def forward(geom: Geometry, inertia: Inertia, mode: str, point: ArrayLike, velocity: ArrayLike,
            torque_main: ArrayLike, torque_aux: ArrayLike) -> Array:
    """X_ddot for applied main torques M and auxiliary torques M* (both may act together)."""
    maps = joint_maps(geom, mode, point, velocity)
    m_main = np.asarray(torque_main, dtype=float)
    m_aux = np.asarray(torque_aux, dtype=float)
    rotor = m_main - inertia.friction_torque(maps.q_dot) - inertia.rotor_inertia * maps.c_q
    rhs = inertia.mass * inertia.gravity + _mv(_t(maps.k_q), rotor) + _mv(_t(maps.k_phi), m_aux)
    return _mv(inv2(task_mass(inertia, maps)), rhs)


def main_torque(geom: Geometry, inertia: Inertia, q: ArrayLike, q_dot: ArrayLike,
                q_ddot: ArrayLike, point: ArrayLike, x_ddot: ArrayLike | None = None
                ) -> Array:
    """Inverse dynamics of the main drives (aux torque-free), eq. 2 with ERRATA 2::

        M = J q_ddot + b q_dot + jac^T m (a - g),   a = jac q_ddot + jac_dot q_dot

    with jac = dX/dq = -A^-1 B. Given the task acceleration ``x_ddot`` (a reference has it)
    a is not re-derived through A^-1, and jac^T F = -B (A^T)^-1 F is one solve: near a
    type-II position the form without it divides by det A twice (in-in, 1 us before its
    crossing: -791 N m for a true -0.2934), this one once, which a consistent path (its F
    within the range of A^T) keeps finite (1e-9 of the value 0.1 us before the crossing)."""
    q = np.asarray(q, dtype=float)
    qd = np.asarray(q_dot, dtype=float)
    qdd = np.asarray(q_ddot, dtype=float)
    if x_ddot is None:
        jac = kin.jacobian(geom, q, point)
        a = _mv(jac, qdd) + kin.accel_bias(geom, q, qd, point)
        return (inertia.rotor_inertia * qdd + inertia.friction_torque(qd)
                + inertia.mass * _mv(_t(jac), a - inertia.gravity))
    a_mat, b_mat = kin.matrices(geom, q, point)
    f = inertia.mass * (np.asarray(x_ddot, dtype=float) - inertia.gravity)
    y = _mv(inv2(_t(a_mat)), f)  # (A^T)^-1 F
    jtf = -np.stack([b_mat[..., 0, 0] * y[..., 0], b_mat[..., 1, 1] * y[..., 1]], -1)
    return inertia.rotor_inertia * qdd + inertia.friction_torque(qd) + jtf


def aux_torque(inertia: Inertia, maps: JointMaps, phi_ddot: ArrayLike) -> Array:
    """Inverse dynamics of the auxiliary drives with the main drives torque-free::

        X_ddot = K_phi^-1 (phi_ddot - c_phi),   M* = K_phi^-T W(X_ddot)
        i.e. M*_j = sum_i dq_i/dphi_j (J_i q_ddot_i + b_i q_dot_i) + m (X_ddot - g) . dX/dphi_j
    """
    jac_phi = inv2(maps.k_phi)
    a = _mv(jac_phi, np.asarray(phi_ddot, dtype=float) - maps.c_phi)
    return _mv(_t(jac_phi), required_task_force(inertia, maps, a))


def kinetic_energy(inertia: Inertia, q_dot: ArrayLike, velocity: ArrayLike) -> Array:
    qd = np.asarray(q_dot, dtype=float)
    v = np.asarray(velocity, dtype=float)
    return 0.5 * np.sum(inertia.rotor_inertia * qd ** 2, -1) + 0.5 * inertia.mass * np.sum(
        v * v, -1)


def potential_energy(inertia: Inertia, point: ArrayLike) -> Array:
    return -inertia.mass * np.sum(inertia.gravity * np.asarray(point, dtype=float), -1)
