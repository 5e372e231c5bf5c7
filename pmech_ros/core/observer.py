"""What the controller learns beyond its model each step: a task-space disturbance observer
and the drives' velocity filter applied to the reference.

Disturbance observer (``control.disturbance_observer_hz``). The model says the drives'
torques M (main) and M* (auxiliary) produce, at the output point,

    W = K_q^T M + K_phi^T M* = M_X X_ddot - m g + K_q^T (b q_dot + J c_q)   (task_force)

A heavier payload, a J or a friction the model does not know, make the torques the drives
echo (``joint_states`` effort: what they applied) larger than the model's W for the
acceleration the encoders saw. The observer low-passes that difference,

    d = LPF( K_q^T M + K_phi^T M*  -  task_force(X_ddot measured) ),

and the controller adds d to every law's W, so the model's equation holds again. In task
space, because K_q and K_phi stay finite through both kinds of singular position (a joint
space observer would divide by det A). The acceleration is the difference of two velocity
estimates; the efforts are taken from the step the reading describes (readings
``measurement_delay_steps`` old are compared with the torques of their own period). The
estimate is bounded by ``control.disturbance_limit_n`` per axis, so a wrong reading (an end
stop, a glitch) cannot make it push without limit.

Reference rate filter (``control.velocity_filter_hz``). A drive computes its velocity from
differentiated counts through a first-order low-pass: the reading lags the true rate (at the
paper's 0.7 m/s, a 300 Hz filter is 0.4 mm/s behind, and gamma1 turns that into a constant
pull). The controller passes the reference's rates through the same filter, so reading and
reference lag alike and the error is the mechanism's, not the filter's.
"""

from __future__ import annotations

import math
from collections import deque

from .scalar import Maps, Model

Vec2 = tuple[float, float]
Effort = tuple[float, float, float, float]


def low_pass_gain(cutoff_hz: float, dt: float) -> float:
    """alpha of y += alpha (u - y), the discrete first-order low-pass (0: off)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt) if cutoff_hz > 0 else 0.0


class DisturbanceObserver:
    """Task-space disturbance estimate d (N, x and y): see the module docstring."""

    def __init__(self, model: Model, bandwidth_hz: float, limit_n: float, dt: float,
                 delay_steps: int):
        self.model = model
        self.alpha = low_pass_gain(bandwidth_hz, dt)
        self.limit = float(limit_n)
        self.dt = dt
        # efforts echoed at steps k-d .. k: the oldest is the torque of the reading's period
        self.efforts: deque[Effort] = deque(maxlen=delay_steps + 1)
        self.previous_velocity: Vec2 | None = None
        self.previous_maps: Maps | None = None
        self.previous_t: float | None = None
        self.estimate: Vec2 = (0.0, 0.0)
        self.updates = 0

    @property
    def active(self) -> bool:
        return self.alpha > 0.0

    def update(self, mp: Maps, velocity: Vec2, effort: Effort | None, t: float) -> Vec2:
        """One step at time t: maps and velocity at the measured point, the efforts echoed
        this step (None: the drives report none; the estimate is kept as it is). A reading
        that is not the next period's (a realtime loop that skipped states) only re-anchors:
        the difference of two rates that far apart is no period's acceleration."""
        if not self.active or effort is None:
            return self.estimate
        consecutive = self.previous_t is not None and abs(t - self.previous_t - self.dt) < (
            0.25 * self.dt)
        self.previous_t = t
        if not consecutive:
            self.efforts.clear()
        self.efforts.append(effort)
        before, self.previous_velocity = self.previous_velocity, velocity
        then, self.previous_maps = self.previous_maps, mp
        if (not consecutive or before is None or then is None
                or len(self.efforts) < self.efforts.maxlen):  # type: ignore[operator]
            return self.estimate
        # the torques held over the period between the two readings against the mean
        # acceleration over it: both sides at the period's two ends, averaged (trapezoid),
        # else the estimate is off by dW/dt dt/2 on an ideal mechanism
        m1, m2, a1, a2 = self.efforts[0]
        ax = (velocity[0] - before[0]) / self.dt
        ay = (velocity[1] - before[1]) / self.dt
        applied_x = applied_y = wx = wy = 0.0
        for end in (then, mp):
            applied_x += end.kq11 * m1 + end.kq21 * m2 + end.kp11 * a1 + end.kp21 * a2
            applied_y += end.kq12 * m1 + end.kq22 * m2 + end.kp12 * a1 + end.kp22 * a2
            fx, fy = self.model.task_force(end, ax, ay)
            wx, wy = wx + fx, wy + fy
        applied_x, applied_y, wx, wy = 0.5 * applied_x, 0.5 * applied_y, 0.5 * wx, 0.5 * wy
        if not (math.isfinite(wx) and math.isfinite(wy)
                and math.isfinite(applied_x) and math.isfinite(applied_y)):
            return self.estimate
        a, lim = self.alpha, self.limit
        dx = self.estimate[0] + a * (applied_x - wx - self.estimate[0])
        dy = self.estimate[1] + a * (applied_y - wy - self.estimate[1])
        self.estimate = (min(lim, max(-lim, dx)), min(lim, max(-lim, dy)))
        self.updates += 1
        return self.estimate


class RateFilter:
    """A drive's velocity filter: the rate of differenced samples, low-passed (the first
    sample starts it at its own analytic rate). The simulated encoders (core/imperfect.py)
    compute their rates with it, and the controller passes its reference through it."""

    def __init__(self, cutoff_hz: float, dt: float):
        self.alpha = low_pass_gain(cutoff_hz, dt)
        self.dt = dt
        self.previous: tuple[float, ...] | None = None
        self.rates: tuple[float, ...] = ()
        self.t: float | None = None

    @property
    def active(self) -> bool:
        return self.alpha > 0.0

    def update(self, t: float, positions: tuple[float, ...], rates: tuple[float, ...]
               ) -> tuple[float, ...]:
        """The filtered rates of the sample at time t (the same sample again: unchanged;
        with a measurement delay the first steps see the first sample more than once)."""
        if not self.active:
            return rates
        if t == self.t:
            return self.rates
        self.t = t
        if self.previous is None:
            self.rates = rates
        else:
            a, dt = self.alpha, self.dt
            # remainder: an angle that wraps at +-pi still moves by its small step
            self.rates = tuple(v + a * (math.remainder(p - p0, math.tau) / dt - v) for v, p, p0
                               in zip(self.rates, positions, self.previous, strict=True))
        self.previous = positions
        return self.rates
