"""The supervisor's controlled stop (core/stop.py) on the simulated mechanism, at the worst
places: on a type-II crossing of the main drives, where they alone cannot stop the output
point along one direction. Judged by independent means: the kinetic energy from the task-space
mass matrix (never the brake's own figures), the drive limits, the pose after the stop."""

import json
import math

import pytest

from pmech_ros.core import params as P
from pmech_ros.core import trajectory as traj
from pmech_ros.core.plant import Plant
from pmech_ros.core.scalar import Model
from pmech_ros.core.stop import JointBrake
from tests.conftest import PAPER

DT = 1e-3


def kinetic(model, state):
    x, y, vx, vy = state
    mxx, mxy, myy = model.task_mass(model.maps(x, y, vx, vy))
    return 0.5 * (mxx * vx * vx + 2 * mxy * vx * vy + myy * vy * vy)


def brake_from(params, t0, seconds=3.0):
    """Start on the paper's reference at t0 (full speed) and brake; per step: the state,
    the torques, the brake's authority."""
    model = Model(params)
    ref = traj.reference(model, traj.from_params(params), t0)
    plant = Plant(params, ref.x, ref.x_dot)
    brake = JointBrake.from_params(params)
    out = []
    for _ in range(int(seconds / DT)):
        js = plant.sample()
        main, aux = brake.command(js.q, js.q_dot, js.phi, js.phi_dot)
        out.append((plant.state, main, aux, brake.at_rest))
        plant.step(main, aux, DT)
    return model, out


# (mode, t0): the paper's type-II crossings of the main drives, and a regular place
CASES = [("out-out", 0.7752), ("out-out", 2.3664), ("in-in", 2.8518), ("out-out", 0.4)]


@pytest.mark.parametrize("mode,t0", CASES)
def test_the_stop_comes_to_rest_within_the_limits_and_holds(mode, t0):
    params = P.override(P.load_file(PAPER), **{"control.working_mode": mode})
    model, run = brake_from(params, t0)
    speed0 = math.hypot(*run[0][0][2:])
    assert speed0 > 0.1  # a real stop: the paper's speed there
    if t0 != 0.4:  # on the crossing indeed
        assert abs(model.det_a(*run[0][0][:2])) < 2e-3
    limit, aux_limit = params.supervisor.torque_limit_nm, params.supervisor.aux_torque_limit_nm
    assert max(abs(v) for _, m, _, _ in run for v in m) <= limit
    assert max(abs(v) for _, _, a, _ in run for v in a) <= aux_limit
    rest = next(i for i, (_, _, _, at_rest) in enumerate(run) if at_rest)
    assert rest * DT < 1.5
    # the kinetic energy only falls while braking (to rounding), whatever det A does
    energy = [kinetic(model, s) for s, _, _, _ in run[:rest + 1]]
    assert all(b <= a * (1 + 1e-9) + 1e-15 for a, b in zip(energy, energy[1:], strict=False))
    assert energy[rest] < 1e-5 * energy[0]
    # then it holds: the output point moves less than 0.1 mm until the end
    x_rest = run[rest][0][:2]
    drift = max(math.dist(s[:2], x_rest) for s, _, _, _ in run[rest:])
    assert drift < 1e-4
    stop_distance = math.dist(run[0][0][:2], x_rest)
    assert stop_distance < 0.1  # from ~0.5 m/s at 10 N m s/rad on each drive


def test_on_the_crossing_the_auxiliary_drives_carry_the_stop():
    """At det A = 0 the main drives' damping leaves one direction of motion undamped: the
    auxiliary drives take all the braking power there, a small part far from it."""
    params = P.load_file(PAPER)

    def aux_share(t0):
        model, run = brake_from(params, t0, seconds=0.02)
        state, main, aux, _ = run[0]
        x, y, vx, vy = state
        m = model.maps(x, y, vx, vy)
        p_main = -(main[0] * m.qd1 + main[1] * m.qd2)
        p_aux = -(aux[0] * m.pd1 + aux[1] * m.pd2)
        assert p_main >= 0 and p_aux >= 0  # both only take energy out
        return p_aux / (p_main + p_aux)

    assert aux_share(0.7752) > 0.999 and aux_share(0.2) < 0.2


def test_a_brake_without_stiffness_still_stops_and_a_reset_brakes_again():
    params = P.override(P.load_file(PAPER), **{"supervisor.hold_stiffness_nm_rad": 0.0})
    _, run = brake_from(params, 0.7752, seconds=1.5)
    assert run[-1][3]
    brake = JointBrake.from_params(params)
    brake.command((0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert brake.at_rest
    brake.reset()
    assert not brake.at_rest
    main, aux = brake.command((0.0, 0.0), (1.0, -1.0), (0.0, 0.0), (0.5, 0.0))
    assert main == (-30.0, 30.0) and aux == (-15.0, 0.0)  # -d * rate, d = 30 N m s/rad


def record(node, cause, step, reason="why", carried=True, rest=None):
    from pmech_ros.core.cell import POLICY, StopRecord
    rule = POLICY[cause]
    return StopRecord(node, cause, rule.stop, reason, rule.lost_control, step, step * 1e-3,
                      (0.0, 0.3), rest is not None, rest,
                      None if rest is None else round((rest - step) * 1e-3, 9),
                      None if rest is None else 0.0448, 10.04, 0.0, carried)


def test_the_summary_takes_the_stop_that_carried_the_mechanism():
    """summary.json's ``stop``: the supervisor's figures over the controller's report of the
    cause, which has none; a stop not yet at rest has no time (None, valid JSON); no stop:
    None."""
    from pmech_ros.core import cell
    from pmech_ros.core.simulation import stop_summary
    seen = record("controller_node", cell.FOLLOWING_ERROR, 700, "following error",
                  carried=False)
    carried = record("supervisor_node", cell.FOLLOWING_ERROR, 700, rest=1269)
    s = stop_summary([seen, carried])
    assert s is not None
    assert (s["node"], s["time_s"], s["distance_m"], s["peak_torque_nm"], s["at_rest"]) == (
        "supervisor_node", 0.569, 0.0448, 10.04, True)
    s = stop_summary([record("supervisor_node", cell.CONTROLLER_LOST, 700)])
    assert s is not None and not s["at_rest"] and s["time_s"] is None
    assert s["distance_m"] is None and json.loads(json.dumps(s)) == s
    assert stop_summary([]) is None


def test_the_result_names_the_stop_that_caused_the_others():
    """summary.json's result: the supervisor's brake that only followed the controller's
    following error is never the cause, in whichever order the two reports came; a stop of
    the deadline monitor 9 steps before the following error its braking caused is; a
    commanded stop is no cause."""
    from pmech_ros.core import cell
    from pmech_ros.core.simulation import first_cause, stopped
    window = record("controller_node", cell.FOLLOWING_ERROR, 1155, "following error 0.121 mm",
                    carried=False)
    followed = record("supervisor_node", cell.FOLLOWING_ERROR, 1155)
    deadline = record("plant_node", cell.DEADLINE, 1146, "deadline: 101 of the last 200 steps")
    commanded = record("supervisor_node", cell.DEACTIVATE, 500)
    assert first_cause([followed, window]) is window
    assert first_cause([window, followed]) is window
    assert first_cause([commanded, deadline, followed, window]) is deadline
    assert first_cause([commanded]) is None and first_cause([]) is None
    assert stopped(window) == "stopped: controller_node: following error 0.121 mm"
