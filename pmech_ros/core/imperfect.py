"""The imperfect mechanism (``plant.*``): true dynamics apart from the controller's model,
encoders that quantise, add noise, differentiate and lag, compliant joints, and drives that
delay and lag their torque. Every effect is off by default, and then each function here is
the identity (the paper's ideal, bit for bit); config/realistic.yaml turns them on.

The plant (core/plant.py) integrates the *true* model and reads its state through
``Encoders``; commands reach it through ``Drives``. The controller keeps the config's model.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from .observer import RateFilter
from .params import Params, override

if TYPE_CHECKING:  # plant.py imports this module
    from .plant import JointSample

def ideal(params: Params) -> bool:
    """No effect of ``plant.*`` is on."""
    return params.plant == type(params.plant)()


def true_params(params: Params) -> Params:
    """The parameters of the mechanism as built: the config's plus ``plant.*``'s errors."""
    pl, g, d = params.plant, params.geometry, params.dynamics
    if ideal(params):
        return params
    e = [float(v) for v in pl.geometry_error]
    return override(params, **{
        "dynamics.mass": d.mass + pl.mass_error_kg,
        "dynamics.rotor_inertia": [a + b for a, b in zip(d.rotor_inertia,
                                                         pl.rotor_inertia_error, strict=True)],
        "dynamics.viscous_friction": [a + b for a, b in zip(
            d.viscous_friction, pl.viscous_friction_error, strict=True)],
        "dynamics.coulomb_friction": [a + b for a, b in zip(
            d.coulomb_friction, pl.coulomb_friction_error, strict=True)],
        "geometry.base_left": [g.base_left[0] + e[0], g.base_left[1] + e[1]],
        "geometry.base_right": [g.base_right[0] + e[2], g.base_right[1] + e[3]],
        "geometry.l1_left": g.l1_left + e[4], "geometry.l2_left": g.l2_left + e[5],
        "geometry.l1_right": g.l1_right + e[6], "geometry.l2_right": g.l2_right + e[7],
    })


class Encoders:
    """What the drives' encoders report of a true joint sample, one call per loop step.

    In order: the main joints' compliance (the motor-side encoder leads the link by
    ``compliance * torque``), the zero-offset error (the encoder reads q - offset error),
    quantisation to ``2 pi / counts``, Gaussian noise, rates from differentiated readings
    through a first-order low-pass (``velocity_filter_hz``), and the measurement delay. The
    true output point travels along unchanged: it is the simulator's ground truth (what a
    laser tracker would see), used for the tracking error, never by the controller."""

    def __init__(self, params: Params, dt: float):
        pl = params.plant
        self.dt = dt
        # the encoder reads q - (the config's offset + its error): the controller adds the
        # config's back, so the error is what remains (and what calibration finds)
        self.offset = (float(params.geometry.q_offset[0] + pl.geometry_error[8]),
                       float(params.geometry.q_offset[1] + pl.geometry_error[9]))
        self.resolution = tuple(2.0 * math.pi / c if c > 0 else 0.0 for c in pl.encoder_counts)
        self.noise = tuple(float(v) for v in pl.encoder_noise_rad)
        self.compliance = float(pl.compliance_rad_per_nm)
        # rates from the differenced readings through the drive's first-order low-pass: the
        # filter the controller applies to its reference too (control.velocity_filter_hz)
        self.rate_filter = RateFilter(float(pl.velocity_filter_hz), dt)
        self.delay = int(pl.measurement_delay_steps)
        self.rng = np.random.default_rng(int(pl.seed))
        self.active = (any(self.offset) or any(self.resolution) or any(self.noise) or
                       self.compliance > 0 or self.rate_filter.active or self.delay > 0)
        self.queue: deque[JointSample] = deque()

    def _read(self, value: float, which: int) -> float:
        res, sigma = self.resolution[which], self.noise[which]
        if res > 0.0:
            value = round(value / res) * res
        if sigma > 0.0:
            value += float(self.rng.normal(0.0, sigma))
        return value

    def read(self, true: JointSample) -> JointSample:
        if not self.active:
            return true
        c = self.compliance
        q = (true.q[0] + c * true.effort_main[0] - self.offset[0],
             true.q[1] + c * true.effort_main[1] - self.offset[1])
        readings = (self._read(q[0], 0), self._read(q[1], 0), self._read(true.phi[0], 1),
                    self._read(true.phi[1], 1))
        # (off: the true rates; the first reading: the drive starts at the true rate)
        rates = self.rate_filter.update(true.t, readings, (*true.q_dot, *true.phi_dot))
        measured = replace(true, q=(readings[0], readings[1]), phi=(readings[2], readings[3]),
                           q_dot=(rates[0], rates[1]), phi_dot=(rates[2], rates[3]))
        self.queue.append(measured)
        if len(self.queue) > self.delay + 1:
            self.queue.popleft()
        old = self.queue[0]  # ``delay`` steps old once the queue is full
        return replace(old, t=true.t, x=true.x, x_dot=true.x_dot,
                       effort_main=true.effort_main, effort_aux=true.effort_aux)


class Drives:
    """The drives between a command and the torque on the joint: ``actuation_delay_steps``
    periods late, then a first-order lag of time constant ``torque_lag_s`` (the current
    loop). ``apply`` is called once per loop step with that step's (saturated) command."""

    def __init__(self, params: Params, dt: float):
        pl = params.plant
        self.delay = int(pl.actuation_delay_steps)
        tau = float(pl.torque_lag_s)
        self.beta = 1.0 - math.exp(-dt / tau) if tau > 0 else 1.0
        self.queue: deque[tuple[float, ...]] = deque()
        self.torque: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    def apply(self, command: tuple[float, ...]) -> tuple[float, ...]:
        if self.delay == 0 and self.beta == 1.0:
            return command
        self.queue.append(command)
        late = self.queue.popleft() if len(self.queue) > self.delay else (0.0,) * 4
        self.torque = tuple(t + self.beta * (c - t)
                            for t, c in zip(self.torque, late, strict=True))
        return self.torque
