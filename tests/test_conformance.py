"""The judgements of `pmech check-driver` (core/conformance.py) and the cell's effort-echo
monitor (core/monitors.EchoMonitor), without ROS: closed-form poses, synthetic streams."""

import math

import numpy as np
import pytest

from pmech_ros.core import conformance as C
from pmech_ros.core import params as P
from pmech_ros.core.kinematics import Geometry
from pmech_ros.core.monitors import (LATE, MISSING, ON_TIME, TORQUE_FREE, UNMATCHED,
                                     DeadlineMonitor, EchoMonitor)
from pmech_ros.core.scalar import Model

PARAMS = P.load_file("config/paper.yaml")
GEOM = Geometry.from_params(PARAMS)


def reading(x, y):
    """What ideal encoders read at point (x, y) in the paper's working mode."""
    m = Model(PARAMS).maps(x, y, 0.0, 0.0)
    return [m.q1 - GEOM.q_offset[0], m.q2 - GEOM.q_offset[1], m.phi1, m.phi2]


@pytest.mark.parametrize("point", [(0.0, 0.0), (0.05, 0.3), (-0.1, 0.6)])
def test_a_real_pose_closes_the_loop_and_a_swap_or_degrees_does_not(point):
    v = reading(*point)
    assert C.closure_m(GEOM, v[:2], v[2:]) < 1e-9
    swapped = [v[2], v[1], v[0], v[3]]  # q1 and phi1 exchanged
    assert C.closure_m(GEOM, swapped[:2], swapped[2:]) > 1e-3
    assert C.reading_that_closes(GEOM, swapped) == "q1 is what is named phi1, phi1 is what " \
        "is named q1"
    deg = [a * 180 / math.pi for a in v]
    assert C.reading_that_closes(GEOM, deg) == "the order is right in degrees"
    assert C.reading_that_closes(GEOM, v) is None  # nothing to say


def test_units_and_ranges_names_the_swap():
    v = reading(0.05, 0.3)
    good = C.units_and_ranges(GEOM, [v] * 10, [[0.0] * 4] * 10)
    assert good.status == C.PASS
    bad = C.units_and_ranges(GEOM, [[v[2], v[1], v[0], v[3]]] * 10, [[0.0] * 4] * 10)
    assert bad.status == C.FAIL and "phi1 is what is named q1" in bad.summary


def test_stamps_k_over_rate_pass_and_the_wall_clock_fails():
    rate = 1000.0
    k = np.arange(100, 600)
    arrivals = (k - 100) / rate + 5.0
    ok = C.stamps([int(round(i * 1e6)) for i in k], list(arrivals), rate)
    assert ok.status == C.PASS, ok
    wall = C.stamps([1_797_000_000_000_000_000 + int(i * 1e6) + 1234 for i in k],
                    list(arrivals), rate)
    assert wall.status == C.FAIL and "wall clock" in wall.summary
    slow = C.stamps([int(round(i * 1e6)) for i in k], list((k - 100) / 600.0), rate)
    assert slow.status == C.FAIL and "0.6 s per second" in slow.summary


def test_names_need_all_four_with_efforts():
    assert C.names([(["q2", "q1", "phi2", "phi1"], 4, 4, 4)]).status == C.PASS
    assert C.names([(["q1", "q2", "phi1"], 3, 3, 3)]).status == C.FAIL
    no_effort = C.names([(["q1", "q2", "phi1", "phi2"], 4, 4, 0)])
    assert no_effort.status == C.FAIL and "efforts" in no_effort.summary


def test_echo_classes_and_their_verdict():
    m = EchoMonitor()
    for k in range(10):
        m.sent(k, (0.1 * (k + 1), 0.0, 0.0, 0.0))
    assert m.states(1, (0.1, 0.0, 0.0, 0.0)) == [(0, ON_TIME)]
    assert m.states(2, (0.2, 0, 0, 0)) == [(1, ON_TIME)]
    assert m.states(3, (0.2, 0, 0, 0)) == [(2, LATE)]  # held: command 1 again
    assert m.states(4, (0.0, 0, 0, 0)) == [(3, TORQUE_FREE)]
    assert m.states(5, (7.0, 0, 0, 0)) == [(4, UNMATCHED)]
    # states 6 and 7 never came: nothing was sent for steps 6 and 7 (step 5's command went
    # out, but the state that would say how it was applied is lost: not judged)
    del m.commands[6], m.commands[7]
    assert m.states(8, (0.6, 0, 0, 0)) == [(6, MISSING), (7, MISSING)]
    assert m.states(8, (0.7, 0, 0, 0)) == []  # not newer
    held_back = {ON_TIME: 2, LATE: 95, TORQUE_FREE: 0, MISSING: 3, UNMATCHED: 0}
    assert C.effort_echo(held_back, 1.0).status == C.FAIL
    busy = {ON_TIME: 80, LATE: 15, TORQUE_FREE: 0, MISSING: 5, UNMATCHED: 0}
    assert C.effort_echo(busy, 1.0).status == C.PASS  # timing: the round trip's to judge
    milli = {ON_TIME: 0, LATE: 0, TORQUE_FREE: 0, MISSING: 0, UNMATCHED: 100}
    assert "mN m" in C.effort_echo(milli, 1000.0).summary
    fine = {ON_TIME: 99, LATE: 1, TORQUE_FREE: 0, MISSING: 0, UNMATCHED: 0}
    assert C.effort_echo(fine, 1.0).status == C.PASS
    # a checker too busy to answer most states (beside a load: two thirds unanswered)
    # judges the driver on the states it answered: the late one is still late ...
    late_busy = {ON_TIME: 11, LATE: 227, TORQUE_FREE: 0, MISSING: 543, UNMATCHED: 0}
    assert "late: 95%" in C.effort_echo(late_busy, 1.0).summary
    # ... and a good one still good, with the share it answered said
    good_busy = {ON_TIME: 200, LATE: 38, TORQUE_FREE: 0, MISSING: 543, UNMATCHED: 0}
    assert C.effort_echo(good_busy, 1.0).status == C.PASS
    assert "answered 30%" in C.effort_echo(good_busy, 1.0).summary
    # ... and on a handful of answers it does not judge
    few = {ON_TIME: 0, LATE: 5, TORQUE_FREE: 0, MISSING: 700, UNMATCHED: 0}
    assert C.effort_echo(few, 1.0).status == C.WARN


def test_a_late_driver_trips_the_deadline_monitor_through_its_echo():
    """What the supervisor does with watch_drive_echo: every command applied a period late."""
    m, d = EchoMonitor(), DeadlineMonitor(200, 0.5, arm_steps=2000)
    why = None
    for k in range(1, 3000):
        m.sent(k - 1, (0.01 * ((k - 1) % 7), 0.0, 0.0, 0.0))
        applied = (0.01 * ((k - 2) % 7), 0.0, 0.0, 0.0)  # step k-1 ran on command k-2
        for j, c in m.states(k, applied):
            why = why or d.step(j, c == ON_TIME)
        if why:
            break
    # state k judges step k - 1: the 2000th step is the arming limit
    assert why is not None and "never within it" in why and k == 2000


def test_latency_bound_from_the_hold_back_sweep():
    c = C.latency([1e-4] * 10, {0.0: 1.0, 2.5e-4: 0.99, 5e-4: 0.97, 7.5e-4: 0.2}, 1e-3)
    assert c.status == C.PASS
    assert c.figures["round trip p95 at most ms"] == pytest.approx(0.5)
    assert C.latency([1e-4], {0.0: 0.7}, 1e-3).status == C.WARN  # a busy machine
    assert C.latency([1e-4], {0.0: 0.1}, 1e-3).status == C.FAIL


def test_a_state_is_released_from_the_command_when_torque_free_or_braking_only():
    cmd = (0.05, -0.05, 0.05, -0.05)
    assert C.released((0.0,) * 4, (0.1, 0.2, -0.1, 0.0), cmd) == C.FREE
    assert C.released(cmd, (0.1, 0.2, -0.1, 0.0), cmd) is None  # the command held
    # against every joint's motion (or zero where it stands): the drives' own brake
    assert C.released((-3.0, -6.0, 3.0, 0.0), (0.1, 0.2, -0.1, 0.0), cmd) == C.BRAKING
    # a torque that is not the command but drives a joint along its motion: not a stop
    assert C.released((-3.0, 6.0, 3.0, 0.0), (0.1, 0.2, -0.1, 0.0), cmd) is None


def test_stale_command_verdicts():
    assert "braking" in C.stale_command(0.0, 0.052, 0.05, 1e-3, C.BRAKING).summary
    assert C.stale_command(0.0, 0.052, 0.05, 1e-3).status == C.PASS
    assert C.stale_command(0.0, 0.09, 0.05, 1e-3).status == C.PASS  # the checker was late
    assert C.stale_command(0.0, 0.2, 0.05, 1e-3).status == C.FAIL
    assert C.stale_command(0.0, None, 0.05, 1e-3).status == C.FAIL


def test_rearm_is_judged_against_before_and_stamps_gate_the_echo_checks():
    assert C.rearm((False, "not in FAULT"), 0.99, 0.99).status == C.PASS
    assert C.rearm((False, "not in FAULT"), 0.0, 0.0).status == C.PASS  # late all along
    assert C.rearm((False, "not in FAULT"), 0.7, 0.8).status == C.PASS  # a busy machine
    assert C.rearm((False, "not in FAULT"), 0.1, 0.99).status == C.FAIL  # broken by it
    assert C.rearm((False, "not in FAULT"), 0.0, 0.3).status == C.FAIL
    assert C.rearm((False, "not in FAULT"), 0.32, 0.66).status == C.PASS  # a checker beside a load
    assert C.rearm(None, 0.99, 0.99).status == C.WARN
    checks = [C.Check("stamp convention", C.FAIL, "wall"), C.Check("effort echo", C.FAIL, "x"),
              C.Check("units and ranges", C.FAIL, "y")]
    out = {c.name: c.status for c in C.not_judged_without_steps(checks)}
    assert out == {"stamp convention": C.FAIL, "effort echo": C.WARN,
                   "units and ranges": C.FAIL}
