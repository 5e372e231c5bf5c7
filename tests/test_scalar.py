"""The scalar hot-path kernels equal the vectorised reference implementation."""

import numpy as np
import pytest

from pmech_ros.core import dynamics as dyn
from pmech_ros.core import kinematics as kin
from pmech_ros.core import params as P
from pmech_ros.core.kinematics import Geometry
from pmech_ros.core.params import MODES
from pmech_ros.core.scalar import Model, sigma_ratio
from tests.conftest import random_points


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("which", ["paper", "skewed"])
def test_scalar_kernels_match_vectorised(mode, which, paper_params, skewed_params):
    p = P.override(paper_params if which == "paper" else skewed_params,
                   **{"control.working_mode": mode})
    geom, inertia, model = Geometry.from_params(p), dyn.Inertia.from_params(p), Model(p)
    rng = np.random.default_rng(5)
    for x in random_points(geom, mode, 10, seed=9):
        v, a = rng.normal(size=2) * 0.3, rng.normal(size=2)
        m = dyn.joint_maps(geom, mode, x, v)
        s = model.maps(*x, *v)
        assert np.allclose([s.q1, s.q2], m.q, atol=1e-12)
        assert np.allclose([s.qd1, s.qd2], m.q_dot, atol=1e-12)
        assert np.allclose([[s.kq11, s.kq12], [s.kq21, s.kq22]], m.k_q, atol=1e-11)
        assert np.allclose([s.cq1, s.cq2], m.c_q, atol=1e-11)
        assert np.allclose([s.phi1, s.phi2, s.pd1, s.pd2], [*m.phi, *m.phi_dot], atol=1e-12)
        assert np.allclose([[s.kp11, s.kp12], [s.kp21, s.kp22]], m.k_phi, atol=1e-11)
        assert np.allclose([s.cp1, s.cp2], m.c_phi, atol=1e-11)
        torque, aux = rng.normal(size=2), rng.normal(size=2)
        assert np.allclose(model.forward(*x, *v, *torque, *aux),
                           dyn.forward(geom, inertia, mode, x, v, torque, aux), atol=1e-10)
        qdd = m.k_q @ a + m.c_q
        assert np.allclose(model.main_torque(s, *qdd),
                           dyn.main_torque(geom, inertia, m.q, m.q_dot, qdd, x), rtol=1e-9)
        pdd = m.k_phi @ a + m.c_phi
        assert np.allclose(model.aux_torque(s, *pdd), dyn.aux_torque(inertia, m, pdd), rtol=1e-9)
        assert np.allclose(model.task_force(s, *a), dyn.required_task_force(inertia, m, a),
                           rtol=1e-10)
        a_mat, _ = kin.matrices(geom, m.q, x)
        assert model.sigmas(*x, *m.q)[0] == pytest.approx(float(kin.sigma_ratio(a_mat)))
        # measurement: point and velocity back from the joints alone
        est = model.estimate_point(*m.q, *m.phi, *(x + 0.01))
        assert np.allclose(est, x, atol=1e-12)
        assert np.allclose(model.estimate_velocity(model.maps(*x, 0, 0), *m.q_dot, *m.phi_dot), v,
                           atol=1e-10)


def test_point_estimate_is_unambiguous_at_both_singularities(paper_params):
    model = Model(paper_params)
    for x in ([0.0, np.sqrt(0.24)], [0.2, 0.0]):  # main type II, aux type II
        s = model.maps(*x, 0.0, 0.0)
        for prev in ([0.0, 0.0], [0.3, 0.9], [-0.3, -0.4]):
            assert np.allclose(model.estimate_point(s.q1, s.q2, s.phi1, s.phi2, *prev), x,
                               atol=1e-7)


def test_rk4_is_fourth_order(paper_params):
    """Halving the step divides the one-step error (against a fine reference) by ~32."""
    model = Model(paper_params)
    s0 = (0.05, 0.3, 0.2, -0.1)
    torques = (0.4, -0.3, 0.05, 0.02)

    def run(h, n):
        s = s0
        for _ in range(n):
            s = model.rk4(*s, torques, h)
        return np.array(s)

    ref = run(1e-4, 100)
    e1 = np.abs(run(1e-2, 1) - ref).max()
    e2 = np.abs(run(5e-3, 2) - ref).max()
    assert 10 < e1 / e2 < 40


def test_sigma_ratio_scalar_matches_svd():
    rng = np.random.default_rng(0)
    for _ in range(50):
        m = rng.normal(size=(2, 2))
        sv = np.linalg.svd(m, compute_uv=False)
        assert sigma_ratio(*m.ravel()) == pytest.approx(sv[1] / sv[0])
