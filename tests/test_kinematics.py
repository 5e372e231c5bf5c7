"""Position, velocity and acceleration problems, proven by round trips and finite differences."""

import math

import numpy as np
import pytest

from pmech_ros.core import kinematics as kin
from pmech_ros.core.kinematics import Geometry
from pmech_ros.core.params import MODES
from tests.conftest import random_points

H = 1e-6


@pytest.fixture(params=["paper", "skewed"])
def any_geom(request, paper_params, skewed_params):
    return Geometry.from_params(paper_params if request.param == "paper" else skewed_params)


@pytest.mark.parametrize("mode", MODES)
def test_fk_of_ik_returns_the_point_in_every_mode(any_geom, mode):
    pts = random_points(any_geom, mode, 400)
    assert len(pts) > 100
    q = kin.ik(any_geom, pts, mode)
    assert np.max(np.abs(kin.constraints(any_geom, q, pts))) < 1e-12
    back = kin.fk(any_geom, q, kin.assembly_of(any_geom, q, pts))
    assert np.max(np.abs(back - pts)) < 1e-11


def test_working_mode_names_match_elbow_sides(geom):
    # A above the bases on the centre line: 'out' puts an elbow away from x = 0
    p = np.array([0.0, 0.6])
    for mode in MODES:
        b, e = kin.elbows(geom, kin.ik(geom, p, mode))
        left, right = mode.split("-")
        assert (b[0] < -0.4) == (left == "out") or (b[0] < -0.2) == (left == "out")
        assert (e[0] > 0.4) == (right == "out") or (e[0] > 0.2) == (right == "out")
    # the usual Lambda posture: both elbows outside, mirror images
    b, e = kin.elbows(geom, kin.ik(geom, p, "out-out"))
    assert b[0] < 0 < e[0] and math.isclose(b[0], -e[0]) and math.isclose(b[1], e[1])


def test_both_assembly_modes_satisfy_the_constraints(any_geom):
    q = np.array([1.2, 1.9])
    for s in (1, -1):
        p = kin.fk(any_geom, q, s)
        assert np.max(np.abs(kin.constraints(any_geom, q, p))) < 1e-12
        assert kin.assembly_of(any_geom, q, p) == s


def test_fk_track_follows_the_branch(geom):
    t = np.linspace(0.1, 1.4, 300)
    pts = np.stack([0.1 * np.cos(t), 0.25 + 0.15 * np.sin(t)], -1)
    q = kin.ik(geom, pts, "out-out")
    prev = pts[0]
    for qi, pi in zip(q, pts, strict=False):
        prev = kin.fk_track(geom, qi, prev)
        assert np.allclose(prev, pi, atol=1e-11)


def test_unreachable_point_raises_with_where_and_how_far(geom):
    with pytest.raises(kin.UnreachableError) as e:
        kin.ik(geom, [0.0, 1.2], "out-out")
    msg = str(e.value)
    assert "(0, 1.2)" in msg and "beyond the reach 1 m" in msg
    assert "0.26491" in msg  # |(0.4, 1.2)| - 1 = 0.264911 m outside
    with pytest.raises(kin.UnreachableError, match="distal links too short"):
        kin.fk(geom, [math.pi, 0.0])  # elbows 1.8 m apart, distal links reach 1.0 m
    # vectorised: the first bad point is named
    with pytest.raises(kin.UnreachableError, match=r"\(2, 0\)"):
        kin.ik(geom, [[0.0, 0.3], [2.0, 0.0], [3.0, 0.0]], "in-in")


def fd(f, x, h=H):
    """Central differences of f: R^2 -> R^k, columns per input component."""
    cols = []
    for j in range(2):
        d = np.zeros(2)
        d[j] = h
        cols.append((f(x + d) - f(x - d)) / (2 * h))
    return np.stack(cols, -1)


@pytest.mark.parametrize("mode", MODES)
def test_matrices_a_b_against_finite_differences(any_geom, mode):
    for p in random_points(any_geom, mode, 20, seed=3):
        q = kin.ik(any_geom, p, mode)
        a_mat, b_mat = kin.matrices(any_geom, q, p)
        assert np.allclose(a_mat, fd(lambda x, q=q: kin.constraints(any_geom, q, x), p), atol=1e-8)
        fd_b = fd(lambda qq, p=p: kin.constraints(any_geom, qq, p), q)
        assert np.allclose(b_mat, fd_b, atol=1e-8)


@pytest.mark.parametrize("mode", MODES)
def test_jacobian_and_its_derivative_against_finite_differences(any_geom, mode):
    rng = np.random.default_rng(1)
    for p in random_points(any_geom, mode, 20, seed=4):
        q = kin.ik(any_geom, p, mode)
        asm = kin.assembly_of(any_geom, q, p)
        jac = kin.jacobian(any_geom, q, p)
        assert np.allclose(jac, fd(lambda qq, asm=asm: kin.fk(any_geom, qq, asm), q), atol=1e-7)
        # acceleration: A(t) = FK(q + q_dot t + q_ddot t^2 / 2); d2A/dt2 at 0
        qd, qdd = rng.normal(size=2), rng.normal(size=2)
        h = 2e-5
        path = [kin.fk(any_geom, q + qd * s + 0.5 * qdd * s * s, asm) for s in (-h, 0.0, h)]
        a_fd = (path[0] - 2 * path[1] + path[2]) / h ** 2
        a = jac @ qdd + kin.accel_bias(any_geom, q, qd, p)
        assert np.allclose(a, a_fd, rtol=1e-4, atol=1e-4)


def test_type2_crossings_of_the_paper_law(geom):
    """x = 0, y = 0.7 sin t: out-out lines the distal links up at y = sqrt(0.24) (closed form:
    B = (-0.5, y) with |B - D| = 0.5), in-in at y = 0.2 (B = E = (0, -0.3))."""
    t = np.linspace(0.0, math.pi, 31417)
    pts = np.stack([0 * t, 0.7 * np.sin(t)], -1)
    found = {}
    for mode in MODES:
        q = kin.ik(geom, pts, mode)
        found[mode] = kin.crossings(t, kin.det_a(geom, q, pts))
    tc = math.asin(math.sqrt(0.24) / 0.7)
    assert np.allclose(found["out-out"], [tc, math.pi - tc], atol=1e-6)
    tc = math.asin(0.2 / 0.7)
    assert np.allclose(found["in-in"], [tc, math.pi - tc], atol=1e-6)
    assert found["in-out"] == []


def test_singularity_measures_vanish_where_they_should(geom):
    y = math.sqrt(0.24)
    q = kin.ik(geom, [0.0, y], "out-out")
    assert abs(kin.det_a(geom, q, [0.0, y])) < 1e-12
    assert kin.sigma_ratio(kin.matrices(geom, q, [0.0, y])[0]) < 1e-9
    assert abs(kin.det_a_aux(geom, [0.1, 0.0])) < 1e-12  # A on the line DC
    # stretched left arm: type I
    p = geom.bases[0] + np.array([0.6, 0.8])  # |A - D| = 1 = l1 + l2
    q = kin.ik(geom, p, "out-out")
    assert abs(kin.det_b(geom, q, p)) < 1e-6
    assert kin.sigma_ratio(np.eye(2)) == pytest.approx(1.0)


def test_aux_matrices_and_phi_against_finite_differences(any_geom):
    for p in random_points(any_geom, "out-out", 10, seed=5):
        ph = kin.phi(any_geom, p)
        a_aux, b_aux = kin.aux_matrices(any_geom, p)

        def f_star(x, ph=ph):
            rho2 = np.sum((x - any_geom.bases) ** 2, -1)
            return (any_geom.l1 ** 2 + any_geom.l2 ** 2
                    - 2 * any_geom.l1 * any_geom.l2 * np.cos(ph)) - rho2

        assert np.allclose(a_aux, fd(f_star, p), atol=1e-8)
        jac_phi = kin.aux_jacobian(any_geom, p)
        # dphi/dX is the inverse of dX/dphi
        assert np.allclose(fd(lambda x: kin.phi(any_geom, x), p) @ jac_phi, np.eye(2), atol=1e-6)
        # phi is the interior elbow angle of the IK configuration
        q = kin.ik(any_geom, p, "out-out")
        b, e = kin.elbows(any_geom, q)
        for elbow, base, k in ((b, any_geom.bases[0], 0), (e, any_geom.bases[1], 1)):
            u, w = base - elbow, p - elbow
            ang = math.acos(u @ w / np.linalg.norm(u) / np.linalg.norm(w))
            assert ang == pytest.approx(ph[k], abs=1e-9)
        del b_aux


def test_laser_chain_rates_against_finite_differences(geom):
    p, v = np.array([0.05, 0.4]), np.array([0.2, -0.1])
    h = 1e-6
    lc = kin.laser_chain(geom, p, v)
    ahead, behind = kin.laser_chain(geom, p + h * v), kin.laser_chain(geom, p - h * v)
    assert lc["length_rate"] == pytest.approx((ahead["length"] - behind["length"]) / (2 * h))
    assert lc["beam_angle_rate"] == pytest.approx(
        (ahead["beam_angle"] - behind["beam_angle"]) / (2 * h))
    assert lc["length"] == pytest.approx(math.hypot(0.05, 0.7))


def test_symmetry_mirror_points_give_mirror_angles(geom):
    p = np.array([0.13, 0.41])
    q = kin.ik(geom, p, "out-out")
    qm = kin.ik(geom, p * [-1, 1], "out-out")
    assert qm[0] == pytest.approx(math.pi - q[1]) and qm[1] == pytest.approx(math.pi - q[0])


def test_ik_with_det_a_equals_ik_then_det_a(geom):
    pts = random_points(geom, "in-out", 200)
    q, d = kin.ik_with_det_a(geom, pts, "in-out")
    assert np.allclose(q, kin.ik(geom, pts, "in-out"), atol=1e-14)
    assert np.allclose(d, kin.det_a(geom, q, pts), atol=1e-12)
