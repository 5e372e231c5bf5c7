"""Computed-torque law, gains, error dynamics and the drive supervisor's logic."""

import math

import numpy as np
import pytest

from pmech_ros.core import control as ctl
from pmech_ros.core.kinematics import UnreachableError
from pmech_ros.core import params as P
from pmech_ros.core import simulation as sim
from pmech_ros.core.supervisor import AUX, MAIN, Supervisor


def test_paper_gains_from_zeta_and_settling_time():
    g0, g1 = ctl.gains(math.sqrt(2) / 2, 0.05)
    assert g0 == pytest.approx(7200.0, rel=1e-12)
    assert g1 == pytest.approx(120.0, rel=1e-12)
    tau = 1 / math.sqrt(g0)
    assert tau == pytest.approx(0.011785, abs=1e-6)  # the paper's "tau ~ 0.011 s"


def test_printed_eq5_sign_is_unstable_and_errata_sign_is_stable():
    g0, g1 = ctl.gains(math.sqrt(2) / 2, 0.05)
    # error dynamics D'' = c1 D' + c0 D: printed law gives c = (+g1, +g0), errata (-g1, -g0)
    printed = np.roots([1.0, -g1, -g0])
    stable = np.roots([1.0, g1, g0])
    assert max(printed.real) > 100.0  # right half-plane pole: e^(t/0.0066 s)
    assert max(stable.real) < 0.0


def closed_loop_error(params):
    """q error of the real closed loop (plant + controller + supervisor)."""
    loop = sim.Loop(params)
    errs = []
    for k in range(loop.n_steps + 1):
        ref = loop.reference(k)
        js = loop.plant.sample()
        errs.append(np.subtract(js.q, ref.q))
        _, cmd = loop.control(ref, js)
        loop.plant.step(cmd.main, cmd.aux, loop.dt)
    return np.array(errs)


def offset_params(**extra):
    base = {"simulation.initial_offset": [0.01, -0.008], "simulation.duration_s": 0.25,
            "supervisor.strategy": "main_only", "control.working_mode": "in-in"}
    base.update(extra)
    return P.resolve(base)


def test_error_decays_as_zeta_predicts():
    """From an initial q offset: overshoot exp(-pi zeta / sqrt(1 - zeta^2)) = 4.3 %, settled
    (|error| < 5 % of the start) at 3 tau / zeta = 0.05 s."""
    e = closed_loop_error(offset_params())
    t = np.arange(len(e)) * 1e-3
    for j in range(2):
        d = e[:, j] / e[0, j]
        overshoot = -d.min()
        assert 0.035 < overshoot < 0.055, overshoot
        after = np.abs(d[t >= 0.055])
        assert after.max() < 0.05
        assert np.abs(d[(t > 0.01) & (t < 0.03)]).max() > 0.1  # it did not settle at once
        # the analytic response of eq. 1 sampled at 1 kHz
        zeta, wn = math.sqrt(2) / 2, math.sqrt(7200.0)
        wd = wn * math.sqrt(1 - zeta ** 2)
        ideal = np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2)
                                          * np.sin(wd * t))
        assert np.max(np.abs(d - ideal)) < 0.03


def test_printed_sign_diverges_in_the_closed_loop(monkeypatch):
    """Eq. 5 as printed is the errata law with (gamma0, gamma1) -> (-gamma0, -gamma1)."""
    orig_init = ctl.Controller.__init__

    def init(self, params):
        orig_init(self, params)
        self.gamma0, self.gamma1 = -self.gamma0, -self.gamma1

    monkeypatch.setattr(ctl.Controller, "__init__", init)
    params = offset_params(**{"simulation.duration_s": 0.1,
                              "simulation.initial_offset": [1e-4, -1e-4]})
    try:
        e = closed_loop_error(params)
        grown = np.max(np.abs(e[-1])) / np.max(np.abs(e[0]))
    except (UnreachableError, ZeroDivisionError):  # left the workspace: diverged
        grown = np.inf
    assert grown > 100.0


def meas_at(x, mode="out-out"):
    from pmech_ros.core.scalar import Model
    p = P.resolve({"control.working_mode": mode})
    m = Model(p).maps(x[0], x[1], 0.0, 0.0)
    return ctl.Measured(0.0, (m.q1, m.q2), (0.0, 0.0), (m.phi1, m.phi2), (0.0, 0.0),
                        tuple(x), (0.0, 0.0))


def test_no_handover_to_auxiliary_drives_near_their_own_singularity():
    sup = Supervisor(P.resolve({}))
    big = ctl.Requests(0.0, (100.0, -100.0), (1.0, 1.0), (0.0, 0.0), True, True)
    sup.step(big, meas_at([0.1, 0.001]))  # A almost on DC: aux singular
    assert sup.authority == MAIN and sup.events == []
    sup.step(ctl.Requests(0.1, (100.0, -100.0), (1.0, 1.0), (0.0, 0.0), True, True),
             meas_at([0.0, 0.3]))
    assert sup.authority == AUX
    assert "> 30 N m" in sup.events[0].reason


def test_hysteresis_and_dwell_prevent_chatter():
    sup = Supervisor(P.resolve({}))
    x = meas_at([0.0, 0.3])
    for k in range(200):  # request oscillating around the threshold every step
        m = 31.0 if k % 2 else 29.0
        sup.step(ctl.Requests(k * 1e-3, (m, -m), (1.0, 1.0), (0, 0), True, True), x)
    assert len(sup.events) == 1  # on once; 29 N m is not below the 15 N m return level


def test_a_huge_request_cannot_slow_the_blend():
    """Near type II the main request explodes (the MuJoCo run: -268 N m, in-in 5974 N m):
    the blend runs on what the drives can apply, so it completes within limit / max_step
    steps (6) of the 5 ms ramp, and no step of the applied torque exceeds max_step."""
    sup = Supervisor(P.resolve({}))
    x = meas_at([0.0, 0.3])
    out = []
    for k in range(12):
        out.append(sup.step(ctl.Requests(k * 1e-3, (5000.0, -5000.0), (2.0, 2.0), (0, 0),
                                         True, True), x))
    blends = [c.blend for c in out]
    assert sup.authority == AUX
    # the switch step, then 6 (rounding may need a seventh); the old rate, 10 / 5000 per
    # step, took 500
    assert blends.index(1.0) <= 8, blends
    steps = np.abs(np.diff([c.main + c.aux for c in out], axis=0))
    assert steps.max() <= 10.0 + 1e-9


def test_bumpless_blend_limits_the_torque_step():
    sup = Supervisor(P.resolve({}))
    x = meas_at([0.0, 0.3])
    out = []
    for k in range(30):
        out.append(sup.step(ctl.Requests(k * 1e-3, (40.0, -40.0), (2.0, 2.0), (0, 0), True, True),
                            x))
    steps = np.abs(np.diff([c.main + c.aux for c in out], axis=0))
    assert steps.max() <= 10.0 + 1e-9  # supervisor.max_switch_step_nm
    assert out[-1].main == (0.0, 0.0) and out[-1].aux == (2.0, 2.0)


def test_predictive_handover_finishes_the_blend_before_the_request_climbs():
    """supervisor.handover_lead_s: the feed-forward 10 ms ahead on the reference counts as a
    request. The blend (5 ms) is then complete while the main request is still below the
    handover threshold, the main drives' peak falls from 29.7 to ~22.5 N m, the same two
    handovers happen (earlier), and the tracking is no worse."""
    base = P.resolve({})
    reactive, _ = sim.simulate(base)
    lead = P.override(base, **{"supervisor.handover_lead_s": 0.01})
    summary, series = sim.simulate(lead)
    c = {n: series[:, i] for i, n in enumerate(sim.COLUMNS)}
    assert len(summary["handovers"]) == len(reactive["handovers"]) == 2
    for ours, theirs in zip(summary["handovers"], reactive["handovers"], strict=True):
        assert theirs["t_on"] - 0.012 < ours["t_on"] < theirs["t_on"]
        # at the first step of full auxiliary authority the main request was still low
        done = np.flatnonzero((c["t"] >= ours["t_on"]) & (c["blend"] >= 1.0))[0]
        assert max(abs(c["m1_req"][done]), abs(c["m2_req"][done])) < 30.0
    assert max(summary["peak_main_torque_nm"]) < 0.8 * max(reactive["peak_main_torque_nm"])
    assert summary["max_tracking_error_m"] <= reactive["max_tracking_error_m"]
    assert "ahead" in summary["events"][0]["reason"]
