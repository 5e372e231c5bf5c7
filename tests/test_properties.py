"""Property-based tests of the core (hypothesis, derandomized so CI is repeatable): round trips
and consistency on generated input."""

import numpy as np
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from pmech_ros.core import accuracy as acc
from pmech_ros.core import dynamics as dyn
from pmech_ros.core import kinematics as kin
from pmech_ros.core import params as P
from pmech_ros.core.kinematics import Geometry
from pmech_ros.core.params import MODES

PARAMS = P.resolve({"geometry.l1_right": 0.47, "geometry.l2_left": 0.53,
                    "dynamics.rotor_inertia": [0.02, 0.015], "dynamics.gravity": [0.0, -9.81]})
GEOM = Geometry.from_params(PARAMS)
INERTIA = dyn.Inertia.from_params(PARAMS)

points = st.tuples(st.floats(-0.6, 0.6), st.floats(-0.3, 0.9))
modes = st.sampled_from(MODES)


def regular(p, mode):
    """Reachable and away from type I / type II (where the round trips are ill-posed)."""
    q = kin.ik(GEOM, p, mode, strict=False)
    if not np.all(np.isfinite(q)):
        return None
    if abs(kin.type2_measure(GEOM, q, p)) < 0.05 or \
            np.min(np.abs(kin.type1_measure(GEOM, q, p))) < 0.05:
        return None
    return q


@settings(max_examples=300, deadline=None, derandomize=True)
@given(points, modes)
def test_ik_fk_round_trip(p, mode):
    p = np.array(p)
    q = regular(p, mode)
    assume(q is not None)
    back = kin.fk(GEOM, q, kin.assembly_of(GEOM, q, p))
    assert np.allclose(back, p, atol=1e-10)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(points, modes, st.tuples(st.floats(-1, 1), st.floats(-1, 1)),
       st.tuples(st.floats(-5, 5), st.floats(-5, 5)))
def test_inverse_then_forward_dynamics(p, mode, v, a):
    p, v, a = np.array(p), np.array(v), np.array(a)
    assume(regular(p, mode) is not None)
    m = dyn.joint_maps(GEOM, mode, p, v)
    torque = dyn.main_torque(GEOM, INERTIA, m.q, m.q_dot, m.k_q @ a + m.c_q, p)
    back = dyn.forward(GEOM, INERTIA, mode, p, v, torque, np.zeros(2))
    assert np.allclose(back, a, atol=1e-7 * (1 + np.abs(torque).max()))


@settings(max_examples=100, deadline=None, derandomize=True)
@given(points, st.integers(0, 9), st.floats(1e-7, 1e-5))
@example(p=(0.0, 0.5), j=0, size=8.956332760489382e-06)  # near type II: once failed 1e-3
@example(p=(0.5, 0.5), j=8, size=8.374656204229873e-06)  # near the reach: once failed 1e-4
def test_accuracy_linear_matches_exact_for_small_errors(p, j, size):
    p = np.array(p)
    q = regular(p, "out-out")
    assume(q is not None)
    asm = float(kin.assembly_of(GEOM, q, p))
    linear_unit = acc.sensitivity(GEOM, q, p)[:, j]

    def remainder(h):
        d = np.zeros(10)
        d[j] = h
        return np.linalg.norm(acc.perturbed_point(GEOM, q, d, asm) - p - linear_unit * h)

    # second order: the remainder is small against the first-order term (near a type II
    # singularity the curvature is large, so the bound grows as 1/measure^2; near the reach's
    # edge it is large too: (0.5, 0.5), the left drive's zero offset, needed 1.4e-4, so this
    # is a sanity bound, and the quadratic check below is the precise statement) ...
    measure = abs(kin.type2_measure(GEOM, q, p))
    full = remainder(size)
    assert full <= 1e-3 / measure**2 * np.linalg.norm(linear_unit * size) + 1e-13
    # ... and it is quadratic: halving the error quarters it (above round-off)
    if full > 1e-12:
        assert 0.15 < remainder(size / 2) / full < 0.35
