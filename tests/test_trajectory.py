import math

import numpy as np
import pytest

from pmech_ros.core import params as P
from pmech_ros.core import trajectory as traj
from pmech_ros.core.kinematics import Geometry


def laws(paper_params):
    geom = Geometry.from_params(paper_params)
    sine = traj.SineLaw((0.0, 0.0), (0.0, 0.7), 1.0)
    return {
        "sine": sine,
        "retimed": traj.RetimedSine(geom, "out-out", sine, np.zeros(2), np.pi),
        "path": traj.SegmentPath.parse("L 0.1 0.2; A 0.0 0.2 1.2; P 0.0 0.35 0.7; M 0 0.3",
                                       [0.0, 0.2], 0.1),
    }


@pytest.mark.parametrize("name", ["sine", "retimed", "path"])
def test_rates_are_derivatives_of_positions(paper_params, name):
    law = laws(paper_params)[name]
    t_end = law.duration or np.pi
    t = np.linspace(0.01, t_end - 0.01, 400)
    h = 1e-5
    x, v, a = law.sample(t)
    xp, vp, _ = law.sample(t + h)
    xm, vm, _ = law.sample(t - h)
    assert np.allclose(v, (xp - xm) / (2 * h), atol=1e-6)
    assert np.allclose(a, (vp - vm) / (2 * h), atol=1e-4)


def test_segments_join_and_stop_at_corners(paper_params):
    law = laws(paper_params)["path"]
    ends = [s.t0 + s.duration for s in law.segments]
    for t_end in ends[:-1]:
        x, v, _ = law.sample([t_end - 1e-9, t_end + 1e-9])
        assert np.allclose(x[0], x[1], atol=1e-8) and np.allclose(v, 0.0, atol=1e-6)
    # a line at the feed rate peaks at it
    seg = law.segments[0]
    _, v, _ = law.sample(np.linspace(seg.t0, seg.t0 + seg.duration, 1001))
    assert np.linalg.norm(v, axis=-1).max() == pytest.approx(0.1, rel=1e-4)
    # the point-to-point segment takes its given time
    assert law.segments[2].duration == pytest.approx(0.7)
    x, v, a = law.sample([law.duration + 1.0])
    assert np.allclose(x, [0.0, 0.3]) and not v.any() and not a.any()


def test_path_check_reports_every_crossing_kind(paper_params):
    geom = Geometry.from_params(paper_params)
    law = traj.from_params(paper_params)
    report = traj.check_path(geom, "out-out", law, np.pi, 1000.0)
    t_star = math.asin(math.sqrt(0.24) / 0.7)  # y = sqrt(0.24): distal links lined up
    kinds = [(round(c["t"], 3), c["kind"]) for c in report["singular_crossings"]]
    # aux type II where A is on the line DC (y = 0): t = 0 and pi
    assert kinds == [(0.0, "aux_type2"), (round(t_star, 3), "main_type2"),
                     (round(math.pi - t_star, 3), "main_type2"), (round(math.pi, 3), "aux_type2")]
    p = P.override(paper_params, **{"trajectory.amplitude": [0.0, 0.91651508]})
    with pytest.raises(traj.PathError, match="type-I singular"):
        traj.check_path(geom, "out-out", traj.from_params(p), np.pi, 1000.0)


def test_scalar_sine_sample_equals_vectorised():
    law = traj.SineLaw((0.1, -0.05), (0.02, 0.7), 1.3)
    for t in (0.0, 0.4, 2.9):
        assert np.allclose(np.array(law.sample1(t)), np.array(law.sample(t)), atol=1e-15)


def test_brake_law_stops_along_the_path_within_its_deceleration(paper_params):
    """The controlled stop: continuous position and velocity, |a| = decel until at rest
    after |v0| / decel, stop distance |v0|^2 / (2 decel), then still; the joint-space
    reference it gives matches finite differences of its own position."""
    from pmech_ros.core.scalar import Model
    law = traj.BrakeLaw(1.0, (0.1, 0.5), (0.3, -0.4), 2.0)  # |v0| = 0.5 m/s
    assert law.stop_time() == pytest.approx(0.25)
    stop = np.array(law.stop_point())
    assert np.linalg.norm(stop - [0.1, 0.5]) == pytest.approx(0.5 ** 2 / 4.0)
    t = np.linspace(0.9, 1.6, 7001)
    x, v, a = law.sample(t)
    assert np.allclose(x[t <= 1.0], [0.1, 0.5]) and np.allclose(v[t <= 1.0], [0.3, -0.4])
    assert np.max(np.linalg.norm(np.diff(x, axis=0), axis=1)) < 0.5 * 1e-4 * 1.01  # continuous
    assert np.max(np.linalg.norm(a, axis=1)) == pytest.approx(2.0)
    assert np.allclose(x[t >= 1.25], stop) and np.allclose(v[t >= 1.25], 0.0)
    on = t >= 1.0 + 1e-3  # the law starts at t0 (before it the caller's reference runs)
    assert np.allclose(np.gradient(x[on, 1], t[on]), v[on, 1], atol=2e-3)
    # direction: along v0 the whole way
    moved = x[-1] - x[0]
    assert moved[0] * -0.4 - moved[1] * 0.3 == pytest.approx(0.0, abs=1e-12)  # parallel
    model = Model(paper_params)
    r0, r1 = traj.reference(model, law, 1.1), traj.reference(model, law, 1.1 + 1e-6)
    assert np.allclose((np.array(r1.q) - r0.q) / 1e-6, r0.q_dot, rtol=1e-4, atol=1e-7)
    still = traj.BrakeLaw(0.0, (0.0, 0.4), (0.0, 0.0), 2.0)
    assert still.sample1(3.0) == ((0.0, 0.4), (0.0, 0.0), (0.0, 0.0))
