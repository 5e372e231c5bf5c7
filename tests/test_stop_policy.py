"""The stop policy (core/cell.py) and faults offline (core/faults.py), on a virtual clock: which
stop follows which cause, the typed stop record on the wire, and for each kind of fault the
stop itself, judged by independent means from the time series (joint power from the
encoder angles' differences, the output point after rest), never by the stop's own figures
alone."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pmech_ros.core import cell
from pmech_ros.core import faults as F
from pmech_ros.core import params as P
from pmech_ros.core import simulation as sim
from pmech_ros.interfaces import cdr
from pmech_ros.interfaces.layouts import BadMessage, StopReport
from tests.conftest import PAPER

ROOT = Path(__file__).resolve().parents[1]
COL = {name: i for i, name in enumerate(sim.COLUMNS)}
BOUND_S = 0.4  # at rest within this of the loss, from the paper's speed (whichever peer)


@pytest.fixture(scope="module")
def paper():
    return P.load_file(PAPER)


def test_every_cause_has_one_rule_and_only_untrusted_drives_go_torque_free():
    causes = [v for k, v in vars(cell).items() if k.isupper() and isinstance(v, str)
              and v in cell.POLICY]
    assert set(causes) == set(cell.POLICY)
    torque_free = {c for c, r in cell.POLICY.items() if r.stop == cell.TORQUE_FREE}
    assert torque_free == {cell.SECOND_COMMANDER, cell.DRIVE_FAULT}
    for lost in (cell.TRAJECTORY_LOST, cell.CONTROLLER_LOST, cell.DEADLINE,
                 cell.FOLLOWING_ERROR):
        assert cell.POLICY[lost].lost_control and cell.POLICY[lost].stop != cell.TORQUE_FREE
    for commanded in (cell.DEACTIVATE, cell.JOB_DONE, cell.JOB_STOPPED):
        assert not cell.POLICY[commanded].lost_control


def test_the_docs_carry_the_policy_table_as_the_code_has_it():
    assert cell.policy_markdown() in (ROOT / "docs" / "cell.md").read_text()


def test_a_joint_brake_is_refused_for_a_cause_whose_stop_is_another(paper):
    with pytest.raises(ValueError, match="path stop, not a joint brake"):
        cell.BrakeStop(paper, "controller_node", cell.TRAJECTORY_LOST, "why", 0, (0.0, 0.3))


def stop_record(**changes):
    r = cell.StopRecord("supervisor_node", cell.CONTROLLER_LOST, cell.JOINT_BRAKE,
                        "torque requests stale for 51 ms", True, 1050, 1.05, (0.0, 0.59), True,
                        1409, 0.359, 0.0189, 8.47, 1.5e-5)
    return cell.StopRecord(**{**r.as_dict(), "start_x": r.start_x, **changes})


@pytest.mark.parametrize("record", [
    stop_record(),
    stop_record(at_rest=False, at_rest_step=None, time_s=None, distance_m=None),
    stop_record(node="controller_node", cause=cell.FOLLOWING_ERROR, carried=False),
])
def test_a_stop_report_decodes_to_the_record_it_was_made_from(record):
    assert StopReport.decode(StopReport(record).encode(1000.0), 1000.0).record == record


def status(cause="controller lost", **values):
    fields = dict(stop="joint brake", reason="r", lost_control="true", carried="true",
                  t_s="1.0", start_x="0.0", start_y="0.3", at_rest="false",
                  at_rest_step="none", time_s="none", distance_m="none",
                  peak_torque_nm="1.0", drift_m="0.0")
    fields.update(values)
    return cdr.encode_status(10**9, 2, "supervisor_node", cause, "pmech_ros",
                             tuple((k, v) for k, v in fields.items() if v is not None))


@pytest.mark.parametrize("data, why", [
    (status(), None),
    (status("bored"), "unknown cause 'bored'"),
    (status(lost_control="yes"), "not true or false"),
    (status(peak_torque_nm="nan"), "not finite"),
    (status(peak_torque_nm="none"), "could not convert"),  # only figures not there yet
    (status(drift_m=None), "drift_m"),
    (b"\x00\x01\x00\x00junk", "malformed stop report"),
])
def test_a_bad_stop_report_is_rejected_naming_why(data, why):
    if why is None:
        assert StopReport.decode(data, 1000.0).record.cause == cell.CONTROLLER_LOST
        return
    with pytest.raises(BadMessage, match=why):
        StopReport.decode(data, 1000.0)


@pytest.mark.parametrize("text, fault", [
    ("controller@1.5", F.Fault("controller", 1.5)),
    ("trajectory@0", F.Fault("trajectory", 0.0)),
    ("late@1+0.25", F.Fault("late", 1.0, 0.25)),
    ("stall@0.5+0.02", F.Fault("stall", 0.5, 0.02)),
])
def test_fault_specs_parse(text, fault):
    assert F.Fault.parse(text) == fault


@pytest.mark.parametrize("text, why", [
    ("controller", "expected KIND@T"), ("cosmic@1", "expected KIND@T"),
    ("controller@x", "T and SPAN are seconds"), ("controller@-1", ">= 0"),
    ("controller@nan", ">= 0"), ("late@1", "needs a span"), ("stall@1+0", "needs a span"),
    ("stall@1+inf", "needs a span"), ("supervisor@1+0.1", "has no span"),
])
def test_bad_fault_specs_are_refused_naming_why(text, why):
    with pytest.raises(ValueError, match=why):
        F.Fault.parse(text)


def test_without_a_fault_the_fault_loop_is_the_offline_loop_bit_for_bit(paper):
    short = P.override(paper, **{"simulation.duration_s": 1.0})
    s0, a = sim.simulate(short)
    s1, b = F.simulate(short, [])
    assert np.array_equal(a, b)
    assert s1["stop"] is None and s1["stops"] == [] and s1["result"] == s0["result"] == "ok"


def joint_power(series, k0, k1):
    """Work each step's applied torques did on their joints, J: torque times the change of
    the (true) joint angle over the step. Independent of the brake's own arithmetic."""
    angles = series[:, [COL["q1"], COL["q2"], COL["phi1"], COL["phi2"]]]
    torques = series[:, [COL["m1"], COL["m2"], COL["m1_aux"], COL["m2_aux"]]]
    return [float(np.dot(torques[k], angles[k + 1] - angles[k])) for k in range(k0, k1)]


# (fault, node carrying the stop, cause, stop). T = 0.05 s: the paper's peak speed (0.7 m/s)
CASES = [
    ("controller@0.05", "supervisor_node", cell.CONTROLLER_LOST, cell.JOINT_BRAKE),
    ("supervisor@0.05", "plant_node", cell.DEADLINE, cell.JOINT_BRAKE),
    ("trajectory@0.05", "controller_node", cell.TRAJECTORY_LOST, cell.PATH_STOP),
    ("stall@0.05+0.5", "plant_node", cell.DEADLINE, cell.JOINT_BRAKE),
    # (the deadline monitor forgives a start: armed once a window was within its limit)
    ("late@1.0+0.5", "plant_node", cell.DEADLINE, cell.JOINT_BRAKE),
    ("controller@1.6", "supervisor_node", cell.CONTROLLER_LOST, cell.JOINT_BRAKE),
    # the slowest places of the paper's run, each within the bound
    ("controller@0.4", "supervisor_node", cell.CONTROLLER_LOST, cell.JOINT_BRAKE),
    ("supervisor@0.35", "plant_node", cell.DEADLINE, cell.JOINT_BRAKE),
    ("trajectory@3.05", "controller_node", cell.TRAJECTORY_LOST, cell.PATH_STOP),
]


@pytest.mark.parametrize("spec, node, cause, kind", CASES)
def test_each_lost_peer_gives_its_stop_at_rest_within_the_bound_then_held(
        paper, spec, node, cause, kind):
    fault = F.Fault.parse(spec)
    summary, series = F.simulate(paper, [fault])
    json.dumps(summary, allow_nan=False)  # valid JSON: no NaN anywhere
    stop = summary["stop"]
    assert (stop["node"], stop["cause"], stop["stop"]) == (node, cause, kind), stop
    assert summary["result"] == f"stopped: {node}: {stop['reason']}"
    assert stop["at_rest"], stop
    rest = stop["at_rest_step"]
    dt = 1.0 / float(paper.simulation.rate_hz)
    assert rest * dt - fault.t_s <= BOUND_S, (rest * dt - fault.t_s, stop)
    if kind == cell.JOINT_BRAKE:
        # no torque adds energy to any joint once the brake began (up to rest: then a spring)
        work = joint_power(series, stop["step"], rest)
        assert max(work) <= 1e-9, max(work)
    xy = series[:, [COL["x"], COL["y"]]]
    drift = np.max(np.linalg.norm(xy[rest:] - xy[rest], axis=1))
    assert drift <= 1e-4 and stop["drift_m"] <= 1e-4, (drift, stop["drift_m"])
    # the output point at rest is where the record says the stop began plus its distance
    assert math.dist(xy[stop["step"]], xy[rest]) == pytest.approx(stop["distance_m"], abs=2e-3)


def test_short_late_or_stalled_spans_are_ridden_through_long_ones_stop(paper):
    short = P.override(paper, **{"simulation.duration_s": 1.5})
    for spec in ("late@1.0+0.05", "stall@1.0+0.02"):
        s, _ = F.simulate(short, [F.Fault.parse(spec)])
        assert s["result"] == "ok" and s["stop"] is None, (spec, s["result"])
    s, _ = F.simulate(short, [F.Fault.parse("late@1.0+0.3")])
    assert s["stop"]["cause"] == cell.DEADLINE and s["stop"]["reason"].startswith("deadline:")


def test_a_fault_run_repeats_exactly(paper):
    short = P.override(paper, **{"simulation.duration_s": 1.0})
    a = F.simulate(short, [F.Fault.parse("controller@0.5")])
    b = F.simulate(short, [F.Fault.parse("controller@0.5")])
    assert a[0] == b[0] and np.array_equal(a[1], b[1])
