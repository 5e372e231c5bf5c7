"""The plant simulator: forward dynamics in the output point, RK4 at a fixed step.

State (x, x_dot) of the output point; the joint states q, phi and their rates follow from it in
the working mode. Inputs are held over a step (zero-order hold) and saturated at each drive's
limit, as a drive amplifier would. Valid through type-II singularities of the main drives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import imperfect
from . import kinematics as kin
from .control import Vec2
from .kinematics import Array, Geometry, UnreachableError
from .params import Params
from .scalar import Model


@dataclass(frozen=True)
class JointSample:
    """What the plant reports: the joints of both drive sets, the true output point, efforts."""

    t: float
    q: Vec2
    q_dot: Vec2
    phi: Vec2
    phi_dot: Vec2
    x: Vec2
    x_dot: Vec2
    effort_main: Vec2
    effort_aux: Vec2


def saturate(values: Any, limit: float) -> Vec2:
    """Clip to +-limit; a non-finite command becomes 0 (torque-free), never a held torque."""
    a, b = float(values[0]), float(values[1])
    a = (limit if a > limit else (-limit if a < -limit else a)) if math.isfinite(a) else 0.0
    b = (limit if b > limit else (-limit if b < -limit else b)) if math.isfinite(b) else 0.0
    return a, b


class Plant:
    """RK4 on ``scalar.Model.forward`` (checked against ``dynamics.forward`` in tests) of the
    mechanism as built (``plant.*``: core/imperfect.py; by default the config's own model).
    ``sample()`` is the true state, ``measure()`` what the encoders report of it."""

    def __init__(self, params: Params, x0: Any, x_dot0: Any, t0: float = 0.0):
        self.params = imperfect.true_params(params)
        self.model = Model(self.params)
        self.limit = float(params.supervisor.torque_limit_nm)
        self.aux_limit = float(params.supervisor.aux_torque_limit_nm)
        self.substeps = int(params.simulation.substeps)
        dt = 1.0 / float(params.simulation.rate_hz)
        self.encoders = imperfect.Encoders(params, dt)
        self.drives = imperfect.Drives(params, dt)
        self._measured: tuple[int, JointSample] | None = None
        self.t0 = t0
        self.steps = 0  # time is t0 + steps * dt, exactly, so stamps never drift
        self.t = t0
        self.state = (float(x0[0]), float(x0[1]), float(x_dot0[0]), float(x_dot0[1]))
        self.effort_main: Vec2 = (0.0, 0.0)
        self.effort_aux: Vec2 = (0.0, 0.0)
        self.end_stops = 0  # steps refused at the workspace boundary

    def step(self, main: Any, aux: Any, dt: float) -> None:
        """Advance by dt with the torques held (zero-order hold), saturated at the limits."""
        applied = self.drives.apply(saturate(main, self.limit) + saturate(aux, self.aux_limit))
        self.effort_main = (applied[0], applied[1])
        self.effort_aux = (applied[2], applied[3])
        torques = self.effort_main + self.effort_aux
        h = dt / self.substeps
        s = self.state
        try:
            for _ in range(self.substeps):
                s = self.model.rk4(*s, torques, h)
            self.model.check_reachable(s[0], s[1])  # still inside the workspace?
        except (UnreachableError, ZeroDivisionError):
            # an arm reached full stretch (the workspace boundary, type I): the real linkage
            # stops on it; model an inelastic end stop: stay, velocity to zero, count it
            s = (self.state[0], self.state[1], 0.0, 0.0)
            self.end_stops += 1
        self.state = s
        self.steps += 1
        self.t = self.t0 + self.steps * dt

    def sample(self) -> JointSample:
        """The true state of the mechanism now."""
        x, y, vx, vy = self.state
        m = self.model.maps(x, y, vx, vy)
        return JointSample(self.t, (m.q1, m.q2), (m.qd1, m.qd2), (m.phi1, m.phi2),
                           (m.pd1, m.pd2), (x, y), (vx, vy), self.effort_main, self.effort_aux)

    def measure(self) -> JointSample:
        """What the encoders report now (once per step: asking again gives the same
        reading, so a repeated publish draws no new noise); ``x`` stays the true point."""
        if self._measured is None or self._measured[0] != self.steps:
            self._measured = (self.steps, self.encoders.read(self.sample()))
        return self._measured[1]


def initial_state(params: Params, x_ref: ArrayLike, x_dot_ref: ArrayLike
                  ) -> tuple[Array, Array]:
    """Start on the reference, displaced by ``simulation.initial_offset`` in q, with the
    reference's velocity (``simulation.start_at_rest``: none)."""
    geom = Geometry.from_params(params)
    mode = str(params.control.working_mode)
    offset = np.asarray(params.simulation.initial_offset, dtype=float)
    v0 = np.zeros(2) if params.simulation.start_at_rest else np.asarray(x_dot_ref, float)
    if not np.any(offset):
        return np.asarray(x_ref, float), v0
    q0 = kin.ik(geom, x_ref, mode) + offset
    return kin.fk_track(geom, q0, x_ref), v0
