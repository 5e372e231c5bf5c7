"""Dynamics proven by energy balance, inverse/forward consistency and symmetry."""

import numpy as np
import pytest

from pmech_ros.core import dynamics as dyn
from pmech_ros.core import kinematics as kin
from pmech_ros.core import supervisor as sup
from pmech_ros.core.kinematics import Geometry
from pmech_ros.core.params import MODES
from tests.conftest import random_points


def path(t):
    """A smooth task-space path inside every mode's regular region (t in [0, 1])."""
    x = np.stack([0.08 * np.sin(3 * t), 0.30 + 0.06 * np.cos(2 * t)], -1)
    v = np.stack([0.24 * np.cos(3 * t), -0.12 * np.sin(2 * t)], -1)
    a = np.stack([-0.72 * np.sin(3 * t), -0.24 * np.cos(2 * t)], -1)
    return x, v, a


def energy_rate(geom, inertia, mode, t, h=1e-5):
    """d(T + V)/dt along ``path`` by central differences: independent of the torque code."""
    def energy(tt):
        x, v, _ = path(tt)
        m = dyn.joint_maps(geom, mode, x, v)
        return dyn.kinetic_energy(inertia, m.q_dot, v) + dyn.potential_energy(inertia, x)
    return (energy(t + h) - energy(t - h)) / (2 * h)


@pytest.fixture(params=["paper", "skewed"])
def model(request, paper_params, skewed_params):
    p = paper_params if request.param == "paper" else skewed_params
    return Geometry.from_params(p), dyn.Inertia.from_params(p)


@pytest.mark.parametrize("mode", ["out-out", "in-in"])
def test_energy_balance_main_drives(model, mode):
    """M . q_dot - b q_dot^2 = dT/dt + dV/dt along a trajectory (central differences)."""
    geom, inertia = model
    t = np.linspace(0.05, 0.95, 40)
    x, v, a = path(t)
    m = dyn.joint_maps(geom, mode, x, v)
    q_ddot = np.einsum("...ij,...j->...i", m.k_q, a) + m.c_q
    torque = dyn.main_torque(geom, inertia, m.q, m.q_dot, q_ddot, x)
    power = np.sum(torque * m.q_dot, -1) - np.sum(inertia.friction * m.q_dot ** 2, -1)
    assert np.allclose(power, energy_rate(geom, inertia, mode, t), rtol=1e-6, atol=1e-6)
    assert np.max(np.abs(power)) > 0.01  # the check is not vacuous


@pytest.mark.parametrize("mode", ["out-out", "in-in"])
def test_energy_balance_aux_drives(model, mode):
    """Main drives torque-free: M* . phi_dot = dT/dt + dV/dt + b q_dot^2."""
    geom, inertia = model
    t = np.linspace(0.05, 0.95, 40)
    x, v, a = path(t)
    m = dyn.joint_maps(geom, mode, x, v)
    phi_ddot = np.einsum("...ij,...j->...i", m.k_phi, a) + m.c_phi
    torque = dyn.aux_torque(inertia, m, phi_ddot)
    power = np.sum(torque * m.phi_dot, -1)
    loss = np.sum(inertia.friction * m.q_dot ** 2, -1)
    assert np.allclose(power, energy_rate(geom, inertia, mode, t) + loss, rtol=1e-6, atol=1e-6)


def test_joint_maps_against_finite_differences(model):
    geom, _ = model
    t, h = np.linspace(0.1, 0.9, 9), 1e-5
    x, v, a = path(t)
    m = dyn.joint_maps(geom, "out-out", x, v)
    q = lambda tt: kin.ik(geom, path(tt)[0], "out-out")  # noqa: E731
    ph = lambda tt: kin.phi(geom, path(tt)[0])  # noqa: E731
    assert np.allclose(m.q_dot, (q(t + h) - q(t - h)) / (2 * h), atol=1e-7)
    assert np.allclose(m.phi_dot, (ph(t + h) - ph(t - h)) / (2 * h), atol=1e-7)
    h = 1e-4
    q_ddot = (q(t + h) - 2 * q(t) + q(t - h)) / h ** 2
    phi_ddot = (ph(t + h) - 2 * ph(t) + ph(t - h)) / h ** 2
    assert np.allclose(np.einsum("...ij,...j->...i", m.k_q, a) + m.c_q, q_ddot, atol=1e-4)
    assert np.allclose(np.einsum("...ij,...j->...i", m.k_phi, a) + m.c_phi, phi_ddot, atol=1e-4)


@pytest.mark.parametrize("mode", MODES)
def test_inverse_then_forward_returns_the_acceleration(model, mode):
    geom, inertia = model
    rng = np.random.default_rng(2)
    for x in random_points(geom, mode, 15, seed=7):
        v, a = rng.normal(size=2) * 0.3, rng.normal(size=2)
        m = dyn.joint_maps(geom, mode, x, v)
        torque = dyn.main_torque(geom, inertia, m.q, m.q_dot, m.k_q @ a + m.c_q, x)
        assert np.allclose(dyn.forward(geom, inertia, mode, x, v, torque, np.zeros(2)), a,
                           atol=1e-9)
        aux = dyn.aux_torque(inertia, m, m.k_phi @ a + m.c_phi)
        assert np.allclose(dyn.forward(geom, inertia, mode, x, v, np.zeros(2), aux), a,
                           atol=1e-9)
        # both sets at once: half of each
        both = dyn.forward(geom, inertia, mode, x, v, 0.5 * torque, 0.5 * aux)
        assert np.allclose(both, a, atol=1e-9)


def test_forward_dynamics_finite_through_a_type2_singularity(geom, paper_params):
    """At the out-out crossing (distal links lined up) the task mass matrix stays regular."""
    inertia = dyn.Inertia.from_params(paper_params)
    x = np.array([0.0, np.sqrt(0.24)])
    a = dyn.forward(geom, inertia, "out-out", x, np.array([0.0, 0.5]), np.zeros(2),
                    np.array([0.3, -0.2]))
    assert np.all(np.isfinite(a))
    m = dyn.joint_maps(geom, "out-out", x, np.zeros(2))
    assert np.linalg.cond(dyn.task_mass(inertia, m)) < 1e3
    assert abs(np.linalg.det(m.k_q)) < 1e-9  # the main drives' map has lost rank


def test_mirror_torques_on_the_centre_line(geom, paper_params):
    """x = 0 in out-out is mirror symmetric: M1 = -M2 (q counter-clockwise at both drives)."""
    inertia = dyn.Inertia.from_params(paper_params)
    for y, vy, ay in ((0.3, 0.4, -0.3), (0.6, -0.2, -0.6)):
        x, v, a = np.array([0.0, y]), np.array([0.0, vy]), np.array([0.0, ay])
        m = dyn.joint_maps(geom, "out-out", x, v)
        torque = dyn.main_torque(geom, inertia, m.q, m.q_dot, m.k_q @ a + m.c_q, x)
        assert torque[0] == pytest.approx(-torque[1], rel=1e-12)
        assert abs(torque[0]) > 1e-3


def test_redundant_allocation_is_exact_and_minimum_norm(geom):
    m = dyn.joint_maps(geom, "out-out", np.array([0.05, 0.35]), np.zeros(2))
    w = np.array([3.0, -2.0])
    weights = np.array([1.0, 4.0])
    main, aux = sup.allocate(m.k_q, m.k_phi, w, weights)
    assert np.allclose(m.k_q.T @ main + m.k_phi.T @ aux, w)
    # weighted minimum norm = lstsq on scaled variables
    g = np.hstack([m.k_q.T, m.k_phi.T])
    s = np.repeat(1 / np.sqrt(weights), 2)
    u = s * np.linalg.lstsq(g * s, w, rcond=None)[0]
    assert np.allclose(np.concatenate([main, aux]), u)


def test_in_in_inverse_dynamics_stay_finite_through_the_type_ii_crossing(paper_params):
    """The paper's path in in-in crosses its type-II position at t* ~ 2.851841 s with a
    finite torque. Given x_ddot, main_torque divides by det A once, and the consistent path
    keeps the ratio finite: 1 us and 0.1 us before t* (where the q_ddot form gave -791 and
    -5974 N m) it matches the limit extrapolated from samples 1-4 ms away to 1e-6, and the
    two drives' torques are opposite (the scenario is symmetric) to 1e-8."""
    from pmech_ros.core import params as P
    from pmech_ros.core import trajectory as traj
    p = P.override(paper_params, **{"control.working_mode": "in-in"})
    geom, inertia = Geometry.from_params(p), dyn.Inertia.from_params(p)
    law = traj.from_params(p)

    def torque(t):
        x, v, a = law.sample(np.atleast_1d(t))
        maps = dyn.joint_maps(geom, "in-in", x, v)
        qdd = (maps.k_q @ a[..., None])[..., 0] + maps.c_q
        return dyn.main_torque(geom, inertia, maps.q, maps.q_dot, qdd, x, a)

    t_star = 2.851841
    x, v, _ = law.sample(np.array([t_star]))
    assert abs(kin.type2_measure(geom, kin.ik(geom, x, "in-in"), x)[0]) < 1e-6
    far = np.array([-4e-3, -3e-3, -2e-3, -1e-3, 1e-3, 2e-3, 3e-3, 4e-3])
    samples = torque(t_star + far)[:, 0]
    limit = np.polyval(np.polyfit(far, samples, 7), 0.0)
    assert limit == pytest.approx(-0.2934, abs=1e-4)
    for dt in (-1e-6, -1e-7, 1e-7, 1e-6):
        m = torque(t_star + dt)[0]
        slope = (samples[4] - samples[3]) / 2e-3  # M changes this much over dt itself
        assert abs(m[0] - (limit + slope * dt)) <= 1e-6 * abs(limit), (dt, m, limit)
        assert abs(m[0] + m[1]) <= 1e-8 * abs(m[0])
    # the q_ddot form, for the record of why: it is off by orders of magnitude there
    x, v, a = law.sample(np.array([t_star - 1e-6]))
    maps = dyn.joint_maps(geom, "in-in", x, v)
    qdd = (maps.k_q @ a[..., None])[..., 0] + maps.c_q
    assert abs(dyn.main_torque(geom, inertia, maps.q, maps.q_dot, qdd, x)[0, 0]) > 10.0


def test_both_forms_of_main_torque_agree_off_type_ii(paper_params):
    geom, inertia = Geometry.from_params(paper_params), dyn.Inertia.from_params(paper_params)
    t = np.linspace(0.0, 1.0, 11)
    x, v, a = path(t)
    maps = dyn.joint_maps(geom, "out-out", x, v)
    qdd = (maps.k_q @ a[..., None])[..., 0] + maps.c_q
    plain = dyn.main_torque(geom, inertia, maps.q, maps.q_dot, qdd, x)
    task = dyn.main_torque(geom, inertia, maps.q, maps.q_dot, qdd, x, a)
    assert np.allclose(plain, task, rtol=1e-9, atol=1e-9)
