"""The paper's scenario through the offline loop: acceptance of the closed-loop issue."""

import json

import math

import numpy as np
import pytest

from pmech_ros.core import params as P
from pmech_ros.core import simulation as sim
from pmech_ros.core import trajectory as traj
from pmech_ros.core.kinematics import Geometry
from tests.conftest import PAPER, ROOT


@pytest.fixture(scope="module")
def runs():
    base = P.load_file(PAPER)
    out = {}
    for strategy in ("handover", "main_only", "redundant"):
        out[strategy] = sim.simulate(P.override(base, **{"supervisor.strategy": strategy}))
    return out


def columns(series):
    return {n: series[:, i] for i, n in enumerate(sim.COLUMNS)}


def test_paper_config_crosses_type2_of_the_main_drives(runs):
    summary, _ = runs["handover"]
    main = [c["t"] for c in summary["singular_crossings"] if c["kind"] == "main_type2"]
    assert summary["working_mode"] == "out-out"
    # closed form: out-out with D, C = (-+0.4, 0), L1 = L2 = 0.5 and A = (0, y) has its distal
    # links lined up (horizontal) where B = (-0.5, y): 0.1^2 + y^2 = 0.5^2, y = sqrt(0.24);
    # y = 0.7 sin t reaches it at asin(sqrt(0.24) / 0.7) and pi minus that
    t_star = math.asin(math.sqrt(0.24) / 0.7)
    assert np.allclose(main, [t_star, math.pi - t_star], atol=1e-4)


def test_handover_tracks_and_keeps_main_torque_under_the_limit(runs):
    summary, series = runs["handover"]
    c = columns(series)
    assert summary["max_tracking_error_m"] < 1e-4
    limit = summary["torque_limit_nm"]
    assert np.max(np.abs(c["m1"])) <= limit and np.max(np.abs(c["m2"])) <= limit
    # requested main torque explodes; what is applied does not
    assert max(summary["peak_requested_main_torque_nm"]) > 10 * limit
    crossings = [x["t"] for x in summary["singular_crossings"] if x["kind"] == "main_type2"]
    for tc in crossings:
        assert any(h["t_on"] < tc < h["t_off"] for h in summary["handovers"]), tc
    assert len(summary["handovers"]) == len(crossings)  # no chatter
    assert 0.1 < max(summary["peak_aux_torque_nm"]) < 3.0  # the paper: about 1 N m
    # main drives are torque-free while the auxiliary drives hold authority (after the blend)
    on = c["blend"] == 1.0
    assert on.sum() > 100 and np.all(c["m1"][on] == 0.0)


def test_main_only_saturates_and_tracks_much_worse(runs):
    good, _ = runs["handover"]
    bad, series = runs["main_only"]
    c = columns(series)
    assert np.max(np.abs(c["m1"])) == pytest.approx(bad["torque_limit_nm"])
    assert bad["max_tracking_error_m"] > 20 * good["max_tracking_error_m"]
    assert bad["handovers"] == []


def test_redundant_tracks_without_any_handover(runs):
    summary, series = runs["redundant"]
    assert summary["handovers"] == []
    assert summary["max_tracking_error_m"] < 1e-5
    assert set(columns(series)["authority"]) == {2.0}
    assert max(summary["peak_main_torque_nm"]) < 5.0


def test_retimed_paper_law_passes_on_the_main_drives_alone():
    p = P.load_file(ROOT / "config" / "paper_retimed.yaml")
    summary, series = sim.simulate(p)
    assert summary["strategy"] == "main_only" and summary["handovers"] == []
    assert max(summary["peak_main_torque_nm"]) < 20.0  # bounded: no saturation at 60 N m
    assert summary["max_tracking_error_m"] < 5e-6
    # and the same timing with the untimed law saturates
    untimed, _ = sim.simulate(P.override(p, **{"trajectory.retime": False}))
    assert max(untimed["peak_main_torque_nm"]) == pytest.approx(60.0)


def test_retimed_law_has_no_normal_acceleration_at_the_crossing(paper_params):
    geom = Geometry.from_params(paper_params)
    law = traj.from_params(P.override(paper_params, **{"trajectory.retime": True}))
    assert len(law.crossings) == 2
    for sc in law.crossings:
        tc = float(np.interp(sc, law._s, law._t))
        _, _, a = law.sample(tc)
        assert abs(a[1]) < 1e-6  # n is vertical there: distal links horizontal
    del geom


def test_two_runs_give_identical_summaries(tmp_path):
    p = P.override(P.load_file(PAPER), **{"simulation.duration_s": 1.0})
    a, _ = sim.simulate(p)
    b, _ = sim.simulate(p)
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_unreachable_path_is_refused_with_the_point_named(paper_params):
    p = P.override(paper_params, **{"trajectory.kind": "path", "trajectory.center": [0.0, 0.3],
                                    "trajectory.path": "L 0.0 0.5; L 0.9 0.9"})
    with pytest.raises(traj.PathError) as e:
        sim.Loop(p)
    msg = str(e.value)
    assert "path refused at t =" in msg and "unreachable" in msg and "beyond the reach" in msg


def test_bad_path_text_is_refused_with_the_command_named(paper_params):
    for text, words in (("L 0.1", "L takes 2"), ("Q 1 2", "unknown op 'Q'"),
                        ("L a b", "must be numbers"), ("P 0.1 0.3 -1", "T must be > 0")):
        with pytest.raises(traj.PathError, match=words):
            traj.SegmentPath.parse(text, [0.0, 0.3], 0.1)


def test_contour_runs_with_quintic_segments(tmp_path):
    p = P.load_file(ROOT / "config" / "contour.yaml")
    summary, series = sim.simulate(p)
    assert summary["max_tracking_error_m"] < 1e-5
    c = columns(series)
    assert c["x_ref"][0] == pytest.approx(0.0) and c["y_ref"][-1] == pytest.approx(0.2)
    assert summary["handovers"] == []


def test_torque_free_plant_stops_at_the_workspace_boundary(paper_params):
    """Coasting up the centre line at 0.7 m/s, an arm stretches (type I at y = 0.9165 m):
    the plant refuses the step, zeroes the velocity and keeps running."""
    from pmech_ros.core.plant import Plant
    plant = Plant(paper_params, [0.0, 0.85], [0.0, 0.7])
    for _ in range(400):
        plant.step((0.0, 0.0), (0.0, 0.0), 1e-3)
    assert plant.end_stops >= 1
    s = plant.sample()
    assert s.x_dot == (0.0, 0.0) and 0.85 < s.x[1] < 0.9166
