"""The controller's observer (core/observer.py): the disturbance observer finds a payload
the model lacks and removes the error it causes (closed form), sees nothing on the ideal
mechanism; the reference rate filter is the drives' own filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pmech_ros.core import params as P
from pmech_ros.core import simulation as sim
from pmech_ros.core.imperfect import Encoders
from pmech_ros.core.observer import RateFilter
from pmech_ros.core.plant import JointSample
from pmech_ros.core.scalar import Model
from tests.conftest import PAPER

BASE = P.load_file(PAPER)
G = 9.81
DM = 0.35  # the payload 5 % heavier than the model's


def hold(**extra: object) -> P.Params:
    """At rest at (0, 0.3) m on a vertical table (gravity -y), the payload heavier than the
    controller's model; the main drives alone (holding it takes 38 N m, above the handover
    threshold, and the auxiliary drives' 20 N m could not)."""
    return P.override(BASE, **{
        "trajectory.center": [0.0, 0.3], "trajectory.amplitude": [0.0, 0.0],
        "trajectory.omega": 0.0, "simulation.duration_s": 0.6,
        "dynamics.gravity": [0.0, -G], "plant.mass_error_kg": DM,
        "control.main_law": "task", "supervisor.strategy": "main_only", **extra})


def final_state(p: P.Params) -> tuple[np.ndarray, tuple[float, float], Model]:
    loop = sim.Loop(p)
    for k in range(loop.n_steps + 1):
        js = loop.plant.measure()
        _, cmd = loop.control(loop.reference(k), js)
        loop.plant.step(cmd.main, cmd.aux, loop.dt)
    err = np.subtract(loop.plant.sample().x, loop.reference(loop.n_steps).x)
    return err, loop.controller.observer.estimate, loop.model


def test_without_the_observer_the_payload_error_is_the_closed_form_offset():
    """At rest the law's W = -M_X gamma0 e - m g must hold the true -(m + dm) g, so
    e = M_X^-1 dm g / gamma0 (M_X of the model at the point): the setup is what it says."""
    p = hold()
    err, _, model = final_state(p)
    mp = model.maps(0.0, 0.3, 0.0, 0.0)
    mxx, mxy, myy = model.task_mass(mp)
    gamma0 = 7200.0
    expected = np.linalg.solve([[mxx, mxy], [mxy, myy]], [0.0, -DM * G]) / gamma0
    assert np.allclose(err, expected, rtol=0.01, atol=1e-9), (err, expected)
    assert np.linalg.norm(expected) > 3e-5  # tens of micrometres: worth removing


def test_the_observer_finds_the_payload_and_removes_its_error():
    """The estimate is the missing force -dm g; the offset shrinks a thousandfold."""
    err_off, _, _ = final_state(hold())
    err, estimate, _ = final_state(hold(**{"control.disturbance_observer_hz": 40.0}))
    assert estimate[0] == pytest.approx(0.0, abs=1e-3)
    assert estimate[1] == pytest.approx(DM * G, rel=1e-3)
    assert np.linalg.norm(err) < 1e-3 * np.linalg.norm(err_off)


def test_the_observer_sees_nothing_on_the_ideal_mechanism():
    """The paper's path, plant = model: the estimate stays at the numerical floor and the
    tracking is the observer-free one to a few nanometres."""
    p = P.override(BASE, **{"control.main_law": "task"})
    plain, _ = sim.simulate(p)
    loop = sim.Loop(P.override(p, **{"control.disturbance_observer_hz": 40.0}))
    worst = 0.0
    for k in range(loop.n_steps + 1):
        _, cmd = loop.control(loop.reference(k), loop.plant.measure())
        loop.plant.step(cmd.main, cmd.aux, loop.dt)
        worst = max(worst, math.hypot(*loop.controller.observer.estimate))
    assert worst < 0.02  # N, against 100 N and more of task force on this path
    observed, _ = sim.simulate(P.override(p, **{"control.disturbance_observer_hz": 40.0}))
    assert abs(observed["max_tracking_error_m"] - plain["max_tracking_error_m"]) < 5e-8


def test_the_bound_holds_whatever_the_readings():
    p = hold(**{"control.disturbance_observer_hz": 40.0, "control.disturbance_limit_n": 1.0})
    _, estimate, _ = final_state(p)
    assert estimate[1] == pytest.approx(1.0, abs=1e-12)


def test_the_reference_rate_filter_is_the_drives_filter():
    """The same positions through a drive's velocity pipeline (imperfect.Encoders: counts
    differenced, first-order low-pass) and through RateFilter give the same rates."""
    p = P.override(BASE, **{"plant.velocity_filter_hz": 300.0})
    enc = Encoders(p, 1e-3)
    rf = RateFilter(300.0, 1e-3)
    for k in range(200):
        t = k * 1e-3
        q = (1.7 + 0.5 * math.sin(3 * t), 1.4 - 0.2 * t * t)
        phi = (1.2 + 0.1 * math.cos(5 * t), 3.1 + 0.3 * t)  # phi2 wraps past pi
        rates = (1.5 * math.cos(3 * t), -0.4 * t, -0.5 * math.sin(5 * t), 0.3)
        true = JointSample(t, q, rates[:2], phi, rates[2:], (0.0, 0.3), (0.0, 0.0),
                           (0.0, 0.0), (0.0, 0.0))
        m = enc.read(true)
        ours = rf.update(t, (*q, *(math.remainder(v, math.tau) for v in phi)), rates)
        assert np.allclose(ours, (*m.q_dot, *m.phi_dot), rtol=0, atol=1e-9), k
    assert rf.update(t, (0.0,) * 4, (0.0,) * 4) == ours  # the same sample again: unchanged


@pytest.mark.parametrize("hz", [0.0, 300.0])
def test_the_filter_on_the_reference_removes_the_rate_filters_lag(hz):
    """Rates from counts through a 300 Hz filter: 11.5 um on the paper's path with exact
    reference rates, under 1 um once the reference passes the same filter."""
    p = P.override(BASE, **{"plant.velocity_filter_hz": 300.0, "control.main_law": "task",
                            "control.velocity_filter_hz": hz})
    s, _ = sim.simulate(p)
    if hz:
        assert s["max_tracking_error_m"] < 1.0e-6
    else:
        assert s["max_tracking_error_m"] > 1.0e-5


def test_a_skipped_state_re_anchors_instead_of_reading_a_false_acceleration():
    """A realtime loop that answers the newest state may skip some: the difference of two
    rates 5 periods apart is not one period's acceleration. The observer skips that pair
    (the estimate unchanged), then goes on from the new reading."""
    from pmech_ros.core.observer import DisturbanceObserver
    model = Model(BASE)
    obs = DisturbanceObserver(model, 40.0, 20.0, 1e-3, 0)
    mp = model.maps(0.0, 0.3, 0.1, 0.0)
    effort = (1.0, -1.0, 0.0, 0.0)
    for k in range(5):
        obs.update(mp, (0.1, 0.0), effort, k * 1e-3)
    before = obs.estimate
    updates = obs.updates
    obs.update(mp, (0.6, 0.0), effort, 9e-3)  # 5 periods later, moved on meanwhile
    assert obs.estimate == before and obs.updates == updates
    obs.update(mp, (0.6, 0.0), effort, 10e-3)  # the next period: used again
    assert obs.updates == updates + 1
