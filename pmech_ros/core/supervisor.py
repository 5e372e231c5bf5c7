"""The drive supervisor: who drives the mechanism, main drives at D, C or auxiliary ones at B, E.

Strategies:

* ``handover`` (the paper §3): the main drives carry the load; when a requested |M| exceeds
  ``handover_torque_nm`` (the dynamic criterion of proximity to a type-II singularity) and the
  auxiliary drives are themselves well conditioned, authority passes to them and the main
  drives go torque-free; it returns when the main request falls below ``return_torque_nm`` and
  the main drives are well conditioned again. Hysteresis plus ``min_dwell_s`` so it never
  chatters; a blend over ``ramp_s`` (and no faster than ``max_switch_step_nm`` per step) so a
  switch makes no torque step (bumpless transfer). Aux near their own singularity (A, D, C
  collinear): no handover, and an active handover is ended.
* ``main_only``: baseline, saturating main drives only.
* ``redundant``: all four drives share W by weighted minimum norm, no switching.

The supervisor is a step object with explicit state, so a node can call it once per message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .control import Measured, Requests, Vec2
from .kinematics import Array
from .params import Params
from .plant import saturate
from . import cell
from .safety import GraphView, SafetyLatch, Trip, Watchdog
from .scalar import Model

MAIN, AUX, REDUNDANT = "main", "aux", "redundant"
FAULT = "fault"  # safe state: every drive torque-free until an explicit re-arm (safety.py)
STOP, HOLD = "stop", "hold"  # the controlled stop (core/stop.py): braking, then at rest


@dataclass(frozen=True)
class Command:
    """What the drives apply: torques (N m), clipped to their limits, and who has authority."""

    t: float
    main: Vec2
    aux: Vec2
    authority: str
    blend: float  # 0: main drives, 1: auxiliary drives
    main_sigma: float
    aux_sigma: float


@dataclass
class Event:
    t: float
    source: str
    target: str
    reason: str
    torque_before: list[float]
    torque_after: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {"t": self.t, "from": self.source, "to": self.target, "reason": self.reason,
                "torque_before": self.torque_before, "torque_after": self.torque_after}


def allocate(k_q: Array, k_phi: Array, task_force: Array, weights: Array) -> tuple[Array, Array]:
    """Weighted minimum-norm (M, M*) with K_q^T M + K_phi^T M* = W.

    u = H^-1 G^T (G H^-1 G^T)^-1 W, G = [K_q^T K_phi^T], H = diag(w_main, w_main, w_aux, w_aux).
    """
    g = np.hstack([k_q.T, k_phi.T])
    h_inv = np.repeat(1.0 / np.asarray(weights, dtype=float), 2)
    ghg = (g * h_inv) @ g.T
    u = h_inv * (g.T @ np.linalg.solve(ghg, task_force))
    return u[:2], u[2:]


class Supervisor:
    def __init__(self, params: Params, final_step: int | None = None):
        """``final_step``: the run's last loop step (requests that stop there end the run)."""
        self.model = Model(params)
        self.strategy = str(params.supervisor.strategy)
        self.limit = float(params.supervisor.torque_limit_nm)
        self.aux_limit = float(params.supervisor.aux_torque_limit_nm)
        self.configure(params)
        self.authority = REDUNDANT if self.strategy == "redundant" else MAIN
        self.blend = 0.0
        self.last_switch = -np.inf
        self.last_t: float | None = None
        self.events: list[Event] = []
        self._pending: Event | None = None
        self.last_applied: tuple[float, ...] = (0.0,) * 4
        self.latch = SafetyLatch(self.max_step)
        self.watchdog = Watchdog(float(params.supervisor.watchdog_s), params.realtime,
                                 final_step)
        self.params = params
        self.stop: cell.BrakeStop | None = None  # the joint brake in progress, or holding

    # -- safety (safety.py decides; this keeps the authority's side of it) -------------------
    @property
    def fault(self) -> str | None:
        """Why the drives are torque-free (None: not in FAULT)."""
        return self.latch.reason if self.latch.faulted else None

    def watch(self, graph: GraphView, last_k: int, request_age_s: float | None,
              t_wall: float) -> Trip | None:
        """A watchdog tick: what was seen, newly (None: nothing new). Its stop is the
        policy's (core/cell.py): a torque-free cause enters FAULT here; a joint brake is
        begun by ``begin_stop`` from the step's position, which the caller has."""
        trip = self.watchdog.check(graph, last_k, request_age_s)
        if trip is None:
            return None
        if cell.POLICY[trip.cause].stop == cell.TORQUE_FREE:
            return trip if self.latch.trip(trip.reason, last_k, t_wall) else None
        return None if self.stop is not None or self.latch.faulted else trip

    def begin_stop(self, cause: str, reason: str, k: int, x: tuple[float, float]
                   ) -> cell.BrakeStop:
        """The joint brake from step k at x (a new one: a stop in progress is replaced)."""
        self.stop = cell.BrakeStop(self.params, "supervisor_node", cause, reason, k, x)
        return self.stop

    def stop_command(self, k: int, q: Vec2, q_dot: Vec2, phi: Vec2, phi_dot: Vec2
                     ) -> tuple[Command, str]:
        """Step k of the joint brake, from that step's joint state; and its news
        (cell.BEGAN, cell.AT_REST or ""; the output point from both encoder sets)."""
        stop = self.stop
        assert stop is not None, "no stop in progress"
        x0 = stop.track.start_x

        def point() -> tuple[float, float] | None:
            try:
                return self.model.estimate_point(*self.model.true_angles(q), *phi, *x0)
            except (ValueError, ZeroDivisionError):
                return None
        main, aux, news = stop.command(k, q, q_dot, phi, phi_dot, point)
        return Command(k * stop.dt, main, aux, HOLD if stop.at_rest else STOP, 0.0, 0.0,
                       0.0), news

    @property
    def awaits_rearm(self) -> bool:
        """In FAULT, or in the stop of a lost controller: what only a re-arm ends."""
        return self.latch.faulted or (self.stop is not None and
                                      self.stop.cause == cell.CONTROLLER_LOST)

    def rearm(self, graph: GraphView, request_age_s: float | None) -> tuple[bool, str]:
        """Leave FAULT, or the stop of a lost controller, if requests are fresh and one
        commander speaks; torque then ramps in."""
        if self.latch.faulted:
            return self.latch.rearm(self.watchdog.rearm_blockers(graph, request_age_s))
        if self.stop is not None and self.stop.cause == cell.CONTROLLER_LOST:
            blockers = self.watchdog.rearm_blockers(graph, request_age_s)
            if blockers:
                return False, "re-arm refused: " + ", ".join(blockers)
            why = f"re-armed after the stop ({self.stop.reason})"
            self.stop = None
            self.latch.ramp_in()
            return True, why
        return False, "not in FAULT: nothing to re-arm"

    @staticmethod
    def fault_command(t: float) -> Command:
        """What goes to the drives in FAULT, for every joint state: zero torque."""
        return Command(t, (0.0, 0.0), (0.0, 0.0), FAULT, 0.0, 0.0, 0.0)

    def configure(self, params: Params) -> None:
        """(Re)load the thresholds that may change while running; state is kept."""
        self.on_torque = float(params.supervisor.handover_torque_nm)
        self.off_torque = float(params.supervisor.return_torque_nm)
        self.dwell = float(params.supervisor.min_dwell_s)
        self.ramp = float(params.supervisor.ramp_s)
        self.lead = float(params.supervisor.handover_lead_s)
        self.max_step = float(params.supervisor.max_switch_step_nm)
        self.aux_min_sigma = float(params.supervisor.aux_min_sigma)
        self.main_min_sigma = float(params.supervisor.main_min_sigma)
        self.weights = np.array(params.supervisor.redundant_weights, dtype=float)

    def measures(self, meas: Measured) -> tuple[float, float]:
        """sigma_min/sigma_max of the main (A) and auxiliary (A*) constraint Jacobians."""
        return self.model.sigmas(meas.x[0], meas.x[1], meas.q[0], meas.q[1])

    def _switch(self, t: float, target: str, reason: str) -> None:
        ev = Event(t, self.authority, target, reason, list(self.last_applied))
        self.events.append(ev)
        self._pending = ev
        self.authority = target
        self.last_switch = t

    def step(self, req: Requests, meas: Measured) -> Command:
        if self.latch.faulted:
            return self.fault_command(req.t)
        t = req.t
        dt = 0.0 if self.last_t is None else max(t - self.last_t, 0.0)
        self.last_t = t
        main_sigma, aux_sigma = self.measures(meas)
        main: Vec2
        aux: Vec2
        if self.strategy == "redundant":
            mp = self.model.maps(meas.x[0], meas.x[1], meas.x_dot[0], meas.x_dot[1])
            k_q = np.array([[mp.kq11, mp.kq12], [mp.kq21, mp.kq22]])
            k_phi = np.array([[mp.kp11, mp.kp12], [mp.kp21, mp.kp22]])
            u_main, u_aux = allocate(k_q, k_phi, np.asarray(req.task_force), self.weights)
            main, aux = (float(u_main[0]), float(u_main[1])), (float(u_aux[0]), float(u_aux[1]))
        elif self.strategy == "main_only":
            main, aux = req.main, (0.0, 0.0)
        else:
            main, aux = self._handover(t, dt, req, main_sigma, aux_sigma)
        main, aux = saturate(main, self.limit), saturate(aux, self.aux_limit)
        self.last_applied = main + aux
        if self.latch.state != "armed":  # ramping back after a re-arm (bumpless)
            m1, m2, a1, a2 = self.latch.scale(self.last_applied)
            main, aux = (m1, m2), (a1, a2)
        if self._pending is not None:
            self._pending.torque_after = list(self.last_applied)
            self._pending = None
        return Command(t, main, aux, self.authority, self.blend, main_sigma, aux_sigma)

    def _handover(self, t: float, dt: float, req: Requests, main_sigma: float,
                  aux_sigma: float) -> tuple[Vec2, Vec2]:
        peak = max(abs(req.main[0]), abs(req.main[1])) if req.main_valid else math.inf
        # predictive: the feed-forward the path will ask for handover_lead_s from now
        # counts as today's request, so the blend is done before the request climbs
        ahead = req.main_ahead
        aux_ok = req.aux_valid and aux_sigma >= self.aux_min_sigma
        dwelt = t - self.last_switch >= self.dwell
        if self.authority == MAIN:
            if peak > self.on_torque and aux_ok and dwelt:
                self._switch(t, AUX, f"|M| request {peak:.3g} N m > {self.on_torque:g} N m")
            elif ahead > self.on_torque and aux_ok and dwelt:
                self._switch(t, AUX, f"|M| ahead {ahead:.3g} N m > {self.on_torque:g} N m "
                             f"(in {self.lead:g} s)")
        elif not aux_ok:
            self._switch(t, MAIN, f"auxiliary drives near singular (sigma {aux_sigma:.3g})")
        elif (max(peak, ahead) < self.off_torque and main_sigma >= self.main_min_sigma
              and dwelt):
            self._switch(t, MAIN, f"|M| request {peak:.3g} N m < {self.off_torque:g} N m")
        target = 1.0 if self.authority == AUX else 0.0
        # blend the requests as each set's drives can apply them (saturated): a request
        # that explodes near type II (thousands of N m) then cannot slow the blend below
        # max_step / limit per step (1/6 with the paper's 10 and 60 N m)
        main, aux = saturate(req.main, self.limit), saturate(req.aux, self.aux_limit)
        if self.blend != target:
            # blend rate: the ramp time, and never more than max_step N m per step on any drive
            size = max(abs(main[0]), abs(main[1]), abs(aux[0]), abs(aux[1]), 1e-9)
            ds = min(dt / self.ramp if self.ramp > 0 else 1.0, self.max_step / size)
            step = ds if target > self.blend else -ds
            self.blend = min(1.0, max(0.0, self.blend + step))
        b = self.blend
        return ((1.0 - b) * main[0], (1.0 - b) * main[1]), (b * aux[0], b * aux[1])
