import numpy as np
import pytest

from pmech_ros.core import accuracy as acc
from pmech_ros.core import kinematics as kin
from pmech_ros.core.kinematics import Geometry
from tests.conftest import random_points


@pytest.fixture(params=["paper", "skewed"])
def any_geom(request, paper_params, skewed_params):
    return Geometry.from_params(paper_params if request.param == "paper" else skewed_params)


def test_sensitivity_against_finite_differences_of_exact_fk(any_geom):
    for x in random_points(any_geom, "out-out", 10, seed=11):
        q = acc.encoder_angles(any_geom, x, "out-out")
        asm = float(kin.assembly_of(any_geom, q + any_geom.q_offset, x))
        s = acc.sensitivity(any_geom, q, x)
        h = 1e-7
        for j in range(10):
            d = np.zeros(10)
            d[j] = h
            fd = (acc.perturbed_point(any_geom, q, d, asm)
                  - acc.perturbed_point(any_geom, q, -d, asm)) / (2 * h)
            assert np.allclose(s[:, j], fd, atol=1e-6), acc.PARAMETERS[j]


def test_linear_matches_exact_to_second_order(geom):
    x = np.array([0.1, 0.35])
    big = acc.analyse(geom, "out-out", x, 1e-4, samples=1000)
    small = acc.analyse(geom, "out-out", x, 0.5e-4, samples=1000)
    for b, s in zip(big["parameters"], small["parameters"], strict=False):
        assert b["difference"] < 1e-2 * np.linalg.norm(b["exact"]) + 1e-15
        # halving the error quarters the linearisation error (second order)
        if b["difference"] > 1e-12:
            assert s["difference"] / b["difference"] == pytest.approx(0.25, abs=0.03)


def test_monte_carlo_within_worst_case_and_rss_consistent(geom):
    r = acc.analyse(geom, "out-out", [0.0, 0.3], 1e-4, samples=100_000)
    mc = r["monte_carlo"]
    assert all(m <= w * 1.001 for m, w in zip(mc["max_abs"], r["worst_case"], strict=False))
    # uniform errors: std = RSS of (S tol) / sqrt(3)
    assert np.allclose(mc["std"], np.array(r["rss"]) / np.sqrt(3), rtol=0.02)


def test_symmetry_on_the_centre_line(geom):
    r = acc.analyse(geom, "out-out", [0.0, 0.3], 1e-4, samples=10)
    per = {p["parameter"]: np.array(p["linear"]) for p in r["parameters"]}
    assert np.allclose(per["l1_left"] * [-1, 1], per["l1_right"])
    assert np.allclose(per["l2_left"] * [-1, 1], per["l2_right"])
    # a longer distal link pushes A sideways by mirrored amounts
    assert per["l2_left"][0] == pytest.approx(-per["l2_right"][0])


def test_accuracy_degrades_towards_the_type2_singularity(geom):
    far = acc.worst_case_map(geom, "out-out", np.array([[0.0, 0.2]]), 1e-4)[0]
    near = acc.worst_case_map(geom, "out-out", np.array([[0.0, 0.47]]), 1e-4)[0]
    assert near > 5 * far


def test_next_to_type_ii_the_unassembled_samples_are_counted_not_an_error(geom):
    """(0, 0.5) in out-out is 4 % of det A's range from a type-II position: with ±0.1 mm some
    sampled mechanisms cannot assemble there (the distal links do not meet). `pmech
    accuracy` failed on the first such sample; now they are counted and the rest analysed."""
    x = np.array([0.0, 0.5])
    q = acc.encoder_angles(geom, x, "out-out")
    assert abs(kin.det_a(geom, q + geom.q_offset, x)) < 0.05
    r = acc.analyse(geom, "out-out", x, 1e-4, samples=5000)
    mc = r["monte_carlo"]
    assert 0.0 < mc["unassembled_fraction"] < 0.5
    assert np.isfinite(mc["radial_max"]) and mc["radial_max"] <= r["worst_case_radial"] * 1.5
    far = acc.analyse(geom, "out-out", [0.0, 0.3], 1e-4, samples=5000)
    assert far["monte_carlo"]["unassembled_fraction"] == 0.0
