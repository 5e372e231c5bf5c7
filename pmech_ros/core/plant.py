"""The plant simulator: forward dynamics in the output point, RK4 at a fixed step.

State (x, x_dot) of the output point; the joint states q, phi and their rates follow from it in
the working mode. Inputs are held over a step (zero-order hold) and saturated at each drive's
limit, as a drive amplifier would. Valid through type-II singularities of the main drives.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from . import dynamics as dyn
from . import kinematics as kin
from .kinematics import Array, Geometry


@dataclass(frozen=True)
class JointSample:
    """What the plant reports: the joints of both drive sets, the true output point, efforts."""

    t: float
    q: Array
    q_dot: Array
    phi: Array
    phi_dot: Array
    x: Array
    x_dot: Array
    effort_main: Array
    effort_aux: Array


class Plant:
    def __init__(self, params: Mapping[str, Any], x0: Array, x_dot0: Array, t0: float = 0.0):
        self.geom = Geometry.from_params(params)
        self.inertia = dyn.Inertia.from_params(params)
        self.mode = str(params["control.working_mode"])
        self.limit = float(params["supervisor.torque_limit_nm"])
        self.aux_limit = float(params["supervisor.aux_torque_limit_nm"])
        self.substeps = int(params["simulation.substeps"])
        self.t0 = t0
        self.steps = 0  # time is t0 + steps * dt, exactly, so stamps never drift
        self.t = t0
        self.x = np.asarray(x0, dtype=float).copy()
        self.x_dot = np.asarray(x_dot0, dtype=float).copy()
        self.effort_main = np.zeros(2)
        self.effort_aux = np.zeros(2)

    def saturate(self, main: Array, aux: Array) -> tuple[Array, Array]:
        """Clip to the drive limits; a non-finite command becomes 0 (torque-free)."""
        main = np.clip(np.nan_to_num(np.asarray(main, float), nan=0.0), -self.limit, self.limit)
        aux = np.clip(np.nan_to_num(np.asarray(aux, float), nan=0.0), -self.aux_limit,
                      self.aux_limit)
        return main, aux

    def _acc(self, x: Array, v: Array) -> Array:
        return dyn.forward(self.geom, self.inertia, self.mode, x, v, self.effort_main,
                           self.effort_aux)

    def step(self, main: Array, aux: Array, dt: float) -> None:
        """Advance by dt with the torques held (RK4, ``substeps`` sub-steps)."""
        self.effort_main, self.effort_aux = self.saturate(main, aux)
        h = dt / self.substeps
        x, v = self.x, self.x_dot
        for _ in range(self.substeps):
            a1 = self._acc(x, v)
            x2, v2 = x + 0.5 * h * v, v + 0.5 * h * a1
            a2 = self._acc(x2, v2)
            x3, v3 = x + 0.5 * h * v2, v + 0.5 * h * a2
            a3 = self._acc(x3, v3)
            x4, v4 = x + h * v3, v + h * a3
            a4 = self._acc(x4, v4)
            x = x + h / 6.0 * (v + 2 * v2 + 2 * v3 + v4)
            v = v + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        self.x, self.x_dot = x, v
        self.steps += 1
        self.t = self.t0 + self.steps * dt

    def sample(self) -> JointSample:
        m = dyn.joint_maps(self.geom, self.mode, self.x, self.x_dot)
        return JointSample(self.t, m.q, m.q_dot, m.phi, m.phi_dot, self.x.copy(),
                           self.x_dot.copy(), self.effort_main.copy(), self.effort_aux.copy())


def initial_state(params: Mapping[str, Any], x_ref: Array, x_dot_ref: Array) -> tuple[Array, Array]:
    """Start on the reference, displaced by ``simulation.initial_offset`` in q."""
    geom = Geometry.from_params(params)
    mode = str(params["control.working_mode"])
    offset = np.asarray(params["simulation.initial_offset"], dtype=float)
    if not np.any(offset):
        return np.asarray(x_ref, float), np.asarray(x_dot_ref, float)
    q0 = kin.ik(geom, x_ref, mode) + offset
    return kin.fk_track(geom, q0, x_ref), np.asarray(x_dot_ref, float)
