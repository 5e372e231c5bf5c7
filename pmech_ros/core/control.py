"""Computed-torque ("compensation") control, paper §3 eq. 1 and 5 in their stable form.

Error dynamics (eq. 1): Delta'' + gamma1 Delta' + gamma0 Delta = 0 with Delta = q - q_p, hence
(ERRATA 1; the printed eq. 5 has "+" signs and a right-half-plane pole)::

    q_ddot = q_ddot_p - gamma1 (q_dot - q_dot_p) - gamma0 (q - q_p)

Gains from the oscillatory link tau^2 D'' + 2 zeta tau D' + D = 0 and t_settle = 3 tau / zeta:
gamma0 = 1 / tau^2, gamma1 = 2 zeta / tau (zeta = sqrt(2)/2, 0.05 s -> 7200, 120).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


from .params import Params
from .kernels import ct_acceleration
from .fusion import Agreement, EncoderFusion, Fused, fusion_of
from .observer import DisturbanceObserver, Effort, RateFilter
from .scalar import Model


def gains(zeta: float, settling_time_s: float) -> tuple[float, float]:
    """(gamma0, gamma1) for damping zeta and transient time t = 3 tau / zeta."""
    if zeta <= 0 or settling_time_s <= 0:
        raise ValueError("zeta and settling time must be > 0")
    tau = zeta * settling_time_s / 3.0
    return 1.0 / tau ** 2, 2.0 * zeta / tau


Vec2 = tuple[float, float]
AHEAD_SINGULAR = 1e9  # N m: main_ahead where the reference ahead is at the main type II


@dataclass(frozen=True)
class Reference:
    """One reference sample: task space and both joint sets, with rates and accelerations."""

    t: float
    x: Vec2
    x_dot: Vec2
    x_ddot: Vec2
    q: Vec2
    q_dot: Vec2
    q_ddot: Vec2
    phi: Vec2
    phi_dot: Vec2
    phi_ddot: Vec2


@dataclass(frozen=True)
class Measured:
    """Measured joint state (what drives' encoders give) and the estimated output point;
    ``effort``: the torques the drives echo as applied (main 1 2, aux 1 2), if they do;
    ``sets``: how the two encoder sets agreed, when they are fused (core/fusion.py)."""

    t: float
    q: Vec2
    q_dot: Vec2
    phi: Vec2
    phi_dot: Vec2
    x: Vec2
    x_dot: Vec2
    effort: Effort | None = None
    sets: Fused | None = None


@dataclass(frozen=True)
class Requests:
    """Torque requests for each way of driving the mechanism.

    ``main``: M if the main drives alone act (CT in q); ``aux``: M* if the auxiliary drives alone
    act, main drives torque-free (CT in phi); ``task_force``: W of a task-space CT law, for the
    redundant allocation. Non-finite requests (at a set's own singularity) are reported as 0
    with ``aux_valid`` / ``main_valid`` False. ``main_ahead``: the largest feed-forward |M|
    of the main drives at the reference ``supervisor.handover_lead_s`` ahead.
    """

    t: float
    main: Vec2
    aux: Vec2
    task_force: Vec2
    main_valid: bool
    aux_valid: bool
    # the main drives' feed-forward |M| at the reference supervisor.handover_lead_s ahead
    # (0: no look-ahead; AHEAD_SINGULAR: singular there), for the predictive handover
    main_ahead: float = 0.0


class Controller:
    """Computes all three torque requests from a reference and a measurement, once per step.

    Runs on the scalar kernels (``scalar.Model``), which tests check against
    ``dynamics.main_torque`` / ``aux_torque`` / ``required_task_force``.
    """

    def __init__(self, params: Params):
        self.model = Model(params)
        self.task_law = params.control.main_law == "task"
        self.gamma0, self.gamma1 = gains(params.control.zeta, params.control.settling_time_s)
        self.delay = int(params.control.measurement_delay_steps)
        self.past: deque[Reference] = deque(maxlen=self.delay + 1)
        dt = 1.0 / float(params.simulation.rate_hz)
        c = params.control
        self.observer = DisturbanceObserver(self.model, float(c.disturbance_observer_hz),
                                            float(c.disturbance_limit_n), dt, self.delay)
        # q1 q2 phi1 phi2 of the reference through the drives' velocity filter
        self.rates = RateFilter(float(c.velocity_filter_hz), dt)
        # both encoder sets fused (control.encoder_sigma_rad; None: the single-set estimate);
        # measured_from_joints is given it, and the reference's rates take the same route
        self.fusion = fusion_of(params, self.model)
        self.agreement = Agreement()  # of the two encoder sets, when they are fused
        # the predictive handover's look-ahead (supervisor.handover_lead_s) in steps: the
        # reference that far ahead is what ``step`` is given as ``ahead``
        self.lead_steps = round(float(params.supervisor.handover_lead_s)
                                * float(params.simulation.rate_hz))

    def retune(self, params: Params) -> None:
        """New gains (the run-time parameters) while running; every other state is kept."""
        self.gamma0, self.gamma1 = gains(params.control.zeta, params.control.settling_time_s)

    @property
    def reading_reference(self) -> Reference:
        """The reference of the step the last reading was taken at (the last step's own
        when there is no measurement delay)."""
        return self.past[0]

    def feed_forward_peak(self, ref: Reference) -> float:
        """max |M| the main drives alone need to follow ``ref`` exactly (inverse dynamics
        at the reference's own state; AHEAD_SINGULAR at their type II)."""
        mdl = self.model
        try:
            mp = mdl.maps(ref.x[0], ref.x[1], ref.x_dot[0], ref.x_dot[1])
            w = mdl.task_force(mp, ref.x_ddot[0], ref.x_ddot[1])
            m = mdl.torque_for(mp.kq11, mp.kq12, mp.kq21, mp.kq22, w)
        except (ZeroDivisionError, ValueError):
            return AHEAD_SINGULAR
        peak = max(abs(m[0]), abs(m[1]))
        return min(peak, AHEAD_SINGULAR) if math.isfinite(peak) else AHEAD_SINGULAR

    def step(self, ref: Reference, meas: Measured, ahead: Reference | None = None
             ) -> Requests:
        """This step's requests; ``ahead``: the reference ``supervisor.handover_lead_s``
        later, if known (the predictive handover)."""
        g0, g1 = self.gamma0, self.gamma1
        mdl = self.model
        # readings d periods old are compared with the reference of their own step (else the
        # true point runs d periods ahead of the path: 0.7 mm at 0.7 m/s, d = 1 at 1 kHz);
        # the feed-forward acceleration is the current step's
        self.past.append(ref)
        then = self.past[0]
        mp = mdl.maps(meas.x[0], meas.x[1], meas.x_dot[0], meas.x_dot[1])
        x_dot, q_dot, phi_dot = then.x_dot, then.q_dot, then.phi_dot
        if self.rates.active:
            # the reference's joint rates through the drives' filter, and its task rate by
            # the same least squares as the reading's (measured_from_joints)
            r = self.rates.update(then.t, (*then.q, *then.phi), (*then.q_dot, *then.phi_dot))
            q_dot, phi_dot = (r[0], r[1]), (r[2], r[3])
            x_dot = (mdl.estimate_velocity(mp, r[0], r[1], r[2], r[3]) if self.fusion is None
                     else self.fusion.velocity(mp, r[0], r[1], r[2], r[3]))

        def law(i: int, pos: Vec2, vel: Vec2, rpos: Vec2, rvel: Vec2, racc: Vec2) -> float:
            return ct_acceleration(pos[i], vel[i], rpos[i], rvel[i], racc[i], g0, g1)

        dx, dy = self.observer.update(mp, meas.x_dot, meas.effort, meas.t)
        if meas.sets is not None:
            self.agreement.add(meas.sets)

        def wrench(ax: float, ay: float) -> Vec2:
            # the model's W for that acceleration, plus what the observer sees beyond it
            w = mdl.task_force(mp, ax, ay)
            return (w[0] + dx, w[1] + dy)

        task = wrench(law(0, meas.x, meas.x_dot, then.x, x_dot, ref.x_ddot),
                      law(1, meas.x, meas.x_dot, then.x, x_dot, ref.x_ddot))
        main_ok = aux_ok = True
        try:
            if self.task_law:
                # M = K_q^-T W: the error feedback is amplified by 1/sigma once near type II
                main = mdl.torque_for(mp.kq11, mp.kq12, mp.kq21, mp.kq22, task)
            else:
                # paper eq. 5 in q: near type II the q feedback maps to X_ddot through
                # K_q^-1 and back to M through K_q^-T, i.e. amplified by 1/sigma^2
                ax, ay = mdl.task_accel(mp.kq11, mp.kq12, mp.kq21, mp.kq22, mp.cq1, mp.cq2,
                                        law(0, meas.q, meas.q_dot, then.q, q_dot, ref.q_ddot),
                                        law(1, meas.q, meas.q_dot, then.q, q_dot, ref.q_ddot))
                main = mdl.torque_for(mp.kq11, mp.kq12, mp.kq21, mp.kq22, wrench(ax, ay))
            main_ok = all(math.isfinite(v) for v in main)
        except ZeroDivisionError:  # exactly at the main drives' type II
            main_ok = False
        try:
            ax, ay = mdl.task_accel(mp.kp11, mp.kp12, mp.kp21, mp.kp22, mp.cp1, mp.cp2,
                                    law(0, meas.phi, meas.phi_dot, then.phi, phi_dot,
                                        ref.phi_ddot),
                                    law(1, meas.phi, meas.phi_dot, then.phi, phi_dot,
                                        ref.phi_ddot))
            aux = mdl.torque_for(mp.kp11, mp.kp12, mp.kp21, mp.kp22, wrench(ax, ay))
            aux_ok = all(math.isfinite(v) for v in aux)
        except ZeroDivisionError:  # exactly at the auxiliary drives' type II
            aux_ok = False
        return Requests(ref.t, main if main_ok else (0.0, 0.0), aux if aux_ok else (0.0, 0.0),
                        task, main_ok, aux_ok,
                        0.0 if ahead is None else self.feed_forward_peak(ahead))


def measured_from_joints(model: Model, t: float, q: Vec2, q_dot: Vec2, phi: Vec2,
                         phi_dot: Vec2, previous_point: Vec2, effort: Effort | None = None,
                         fusion: EncoderFusion | None = None) -> Measured:
    """The controller's view of the plant: joint encoders only (q as read, the zero offsets
    added here), output point estimated (by ``fusion`` from both sets, if given); the
    efforts as the drives echo them."""
    q = model.true_angles(q)
    if fusion is None:
        sets = None
        x, y = model.estimate_point(q[0], q[1], phi[0], phi[1], previous_point[0],
                                    previous_point[1])
        mp = model.maps(x, y, 0.0, 0.0)
        v = model.estimate_velocity(mp, q_dot[0], q_dot[1], phi_dot[0], phi_dot[1])
    else:
        sets = fusion.fuse(q[0], q[1], phi[0], phi[1], previous_point[0], previous_point[1])
        x, y = sets.x, sets.y
        mp = model.maps(x, y, 0.0, 0.0)
        v = fusion.velocity(mp, q_dot[0], q_dot[1], phi_dot[0], phi_dot[1])
        fusion.remember(x, y, v[0], v[1])
    return Measured(t, (q[0], q[1]), (q_dot[0], q_dot[1]), (phi[0], phi[1]),
                    (phi_dot[0], phi_dot[1]), (x, y), v, effort, sets)
