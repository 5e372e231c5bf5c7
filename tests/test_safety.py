"""The safety state machine (core/safety.py and Supervisor's use of it), table-driven, no
rclpy: every transition and every reason the nodes report."""

import pytest

from pmech_ros.core import cell
from pmech_ros.core import params as P
from pmech_ros.core.control import Measured, Requests
from pmech_ros.core.safety import (ARMED, FAULT, RAMP, DriveGuard, GraphView, SafetyLatch,
                                   Watchdog)
from pmech_ros.core.supervisor import FAULT as AUTH_FAULT
from pmech_ros.core.supervisor import HOLD, MAIN, STOP, Supervisor

OK_GRAPH = GraphView(drive_command_publishers=1, request_publishers=1, plant_publishers=1)
WD = 0.05  # the paper config's supervisor.watchdog_s


@pytest.mark.parametrize("realtime, graph, last_k, age, reason", [
    # fresh requests, one commander: nothing
    (True, OK_GRAPH, 10, 0.01, None),
    (False, OK_GRAPH, 10, 0.01, None),
    # a second commander faults in either timing, even after the run's end
    (True, GraphView(2, 1, 1), 10, 0.01, "2 publishers on drive_command"),
    (False, GraphView(3, 1, 1), 100, None, "3 publishers on drive_command"),
    # realtime: late requests are a dead controller
    (True, OK_GRAPH, 10, 0.2, "torque requests stale for 200 ms (controller gone?)"),
    # lockstep: late requests with the controller still in the graph only slow the loop
    (False, OK_GRAPH, 10, 0.2, None),
    (False, GraphView(1, 0, 1), 10, 0.2, "torque requests stale for 200 ms (controller gone?)"),
    # no plant: nothing to command, no fault
    (True, GraphView(1, 1, 0), 10, 0.2, None),
    # never had a request: nothing is stale yet
    (True, OK_GRAPH, -1, None, None),
    # requests that end at the run's last step (final 100) end the run
    (True, OK_GRAPH, 100, 0.2, None),
    (True, OK_GRAPH, 99, 0.2, None),
    (True, OK_GRAPH, 98, 0.2, "torque requests stale for 200 ms (controller gone?)"),
])
def test_watchdog_decisions(realtime, graph, last_k, age, reason):
    trip = Watchdog(WD, realtime, final_step=100).check(graph, last_k, age)
    assert (trip and trip.reason) == reason
    if trip is not None:  # typed: the policy's cause, never a text to parse back
        assert trip.cause == (cell.SECOND_COMMANDER if "publishers" in reason
                              else cell.CONTROLLER_LOST)


@pytest.mark.parametrize("graph, age, blockers", [
    (OK_GRAPH, 0.01, []),
    (OK_GRAPH, 0.2, ["requests not fresh"]),
    (OK_GRAPH, None, ["requests not fresh"]),
    (GraphView(2, 1, 1), 0.01, ["2 publishers on drive_command"]),
    (GraphView(2, 1, 1), 0.2, ["requests not fresh", "2 publishers on drive_command"]),
])
def test_rearm_blockers(graph, age, blockers):
    assert Watchdog(WD, True, None).rearm_blockers(graph, age) == blockers


def test_latch_transitions_and_ramp():
    latch = SafetyLatch(max_step_nm=10.0)
    assert latch.state == ARMED and latch.scale((40.0, -20.0)) == (40.0, -20.0)
    assert latch.rearm([]) == (False, "not in FAULT: nothing to re-arm")
    assert latch.trip("why", step=5, t_wall=1.0) and latch.state == FAULT
    assert not latch.trip("later", step=6, t_wall=2.0)  # the first reason stands
    assert latch.reason == "why" and [f.reason for f in latch.faults] == ["why"]
    assert latch.scale((40.0, -20.0)) == (0.0, 0.0)  # torque-free, never held
    assert latch.rearm(["requests not fresh"]) == (False, "re-arm refused: requests not fresh")
    assert latch.state == FAULT
    assert latch.rearm([]) == (True, "re-armed after FAULT (why)") and latch.state == RAMP
    # the ramp: at most 10 N m per step on the largest drive, then armed again
    seen = [latch.scale((40.0, -20.0)) for _ in range(5)]
    assert [s[0] for s in seen] == [10.0, 20.0, 30.0, 40.0, 40.0]
    assert all(abs(b[0] - a[0]) <= 10.0 + 1e-12 for a, b in zip(seen, seen[1:], strict=False))
    assert latch.state == ARMED
    assert latch.trip("again", 9, 3.0) and len(latch.faults) == 2  # a new FAULT after a ramp


def test_drive_guard_goes_torque_free_on_stale_commands_and_second_commander():
    guard = DriveGuard(watchdog_steps=50)
    cmd = (7, (1.0, 2.0, 3.0, 4.0))
    assert guard.command(0, None) == (0.0,) * 4  # nothing yet
    assert guard.command(57, cmd) == cmd[1]  # 50 steps old: still held (zero-order hold)
    assert guard.command(58, cmd) == (0.0,) * 4  # older than the watchdog: torque-free
    assert guard.check(1, 10, 0.0) is None
    assert guard.check(2, 10, 0.0) == "2 publishers on drive_command"
    assert guard.check(2, 11, 0.0) is None  # already in FAULT: reported once
    assert guard.command(57, cmd) == (0.0,) * 4
    assert guard.rearm(2) == (False, "re-arm refused: 2 publishers on drive_command")
    assert guard.rearm(1)[0] and guard.command(57, cmd) == cmd[1]  # no ramp at the drive


def request(t, main, aux=(0.0, 0.0)):
    return Requests(t, main, aux, (0.0, 0.0), True, True)


MEAS = Measured(0.0, (1.69, 1.45), (0.0, 0.0), (1.0, 1.0), (0.0, 0.0), (0.0, 0.3), (0.0, 0.0))


def test_supervisor_faults_commands_zero_and_ramps_back_after_rearm():
    """A second commander is FAULT (torque-free: a mix of two commanders' torques cannot be
    trusted); the re-arm brings torque back ramped."""
    p = P.load_file("config/paper.yaml")
    sup = Supervisor(p, final_step=1000)
    dt = p.dt
    assert sup.step(request(0.0, (12.0, -6.0)), MEAS).main == (12.0, -6.0)
    assert sup.watch(GraphView(1, 1, 1), 0, 0.001, 1.0) is None
    trip = sup.watch(GraphView(2, 1, 1), 0, 0.001, 1.0)
    assert trip == (cell.SECOND_COMMANDER, "2 publishers on drive_command")
    assert sup.fault == "2 publishers on drive_command" and sup.stop is None
    assert sup.watch(GraphView(2, 1, 1), 1, 0.001, 1.0) is None  # reported once
    cmd = sup.step(request(dt, (12.0, -6.0)), MEAS)
    assert cmd.authority == AUTH_FAULT and cmd.main == cmd.aux == (0.0, 0.0)
    assert sup.fault_command(2 * dt) == cmd.__class__(2 * dt, (0.0, 0.0), (0.0, 0.0),
                                                      AUTH_FAULT, 0.0, 0.0, 0.0)
    assert sup.rearm(GraphView(2, 1, 1), 0.001) == (
        False, "re-arm refused: 2 publishers on drive_command")
    assert sup.rearm(GraphView(1, 1, 1), 0.2) == (False, "re-arm refused: requests not fresh")
    assert sup.rearm(GraphView(1, 1, 1), 0.001)[0] and sup.fault is None
    out = [sup.step(request((3 + i) * dt, (25.0, -6.0)), MEAS) for i in range(4)]
    # back ramped at max_switch_step_nm (10 N m) per step on the largest drive, then full
    assert [round(c.main[0], 9) for c in out] == [10.0, 20.0, 25.0, 25.0]
    assert out[-1].authority == MAIN


def test_a_lost_controller_is_a_joint_brake_not_torque_free_and_ends_with_a_rearm():
    """Stale requests (lockstep: and the controller gone from the graph) begin no FAULT: the
    policy's joint brake (core/cell.py). Every drive's torque opposes its own joint's rate
    (no power added), the pose is held at rest, and only a re-arm with fresh requests ends
    it, ramped."""
    p = P.load_file("config/paper.yaml")
    sup = Supervisor(p, final_step=1000)
    dt = p.dt
    sup.step(request(0.0, (12.0, -6.0)), MEAS)
    assert sup.watch(GraphView(1, 1, 1), 0, 0.2, 1.0) is None  # lockstep, controller there
    trip = sup.watch(GraphView(1, 0, 1), 0, 0.2, 1.0)
    assert trip == (cell.CONTROLLER_LOST, "torque requests stale for 200 ms (controller gone?)")
    assert sup.fault is None  # not FAULT: nothing torque-free while moving
    sup.begin_stop(trip.cause, trip.reason, 0, (0.0, 0.3))
    assert sup.watch(GraphView(1, 0, 1), 0, 0.3, 1.1) is None  # the stop is under way
    q, phi = (1.69, 1.45), (1.0, 1.0)
    q_dot, phi_dot = (0.4, -0.3), (0.2, 0.1)
    cmd, rest = sup.stop_command(1, q, q_dot, phi, phi_dot)
    assert cmd.authority == STOP and rest == cell.BEGAN
    power = [t * w for t, w in zip((*cmd.main, *cmd.aux), (*q_dot, *phi_dot), strict=True)]
    assert all(x < 0.0 for x in power), power
    cmd, rest = sup.stop_command(2, q, (0.0, 0.0), phi, (0.0, 0.0))
    assert rest == cell.AT_REST and cmd.authority == HOLD and cmd.main == cmd.aux == (0.0, 0.0)
    moved = (q[0] + 0.01, q[1]), (0.0, 0.0), phi, (0.0, 0.0)
    held, _ = sup.stop_command(3, *moved)
    assert held.main[0] < 0.0  # pulled back to the rest pose
    assert sup.rearm(GraphView(1, 0, 1), None) == (False, "re-arm refused: requests not fresh")
    ok, why = sup.rearm(GraphView(1, 1, 1), 0.001)
    assert ok and why.startswith("re-armed after the stop (torque requests stale")
    assert sup.stop is None
    out = [sup.step(request((4 + i) * dt, (25.0, -6.0)), MEAS) for i in range(4)]
    assert [round(c.main[0], 9) for c in out] == [10.0, 20.0, 25.0, 25.0]
    assert sup.rearm(GraphView(1, 1, 1), 0.001) == (False, "not in FAULT: nothing to re-arm")
