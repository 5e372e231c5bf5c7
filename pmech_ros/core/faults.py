"""Faults offline: the realtime cell on a virtual clock, with a peer lost or the loop late or
stalled from a given time, and the stop that follows (core/cell.py's policy).

``pmech simulate --fault KIND@T[+SPAN]``. The loop is ``simulation.Loop``'s objects, stepped
as the realtime cell steps them: the mechanism never waits (the drives apply, each period,
the newest command they have), every watchdog counts in loop periods, so a run is
deterministic and its stop is exactly repeatable. Without a fault the result equals
``simulation.simulate`` bit for bit (a test compares).

Kinds (``T``: seconds from the start; ``SPAN``: seconds, the late and stall kinds only):

* ``trajectory@T``: no reference from T on; the controller stands in the newest for up to
  ``supervisor.watchdog_s``, then stops along the path (per-step references: a streamed
  horizon would run dry up to ``trajectory.horizon_s`` later, then the same);
* ``controller@T``: no request from T on; the drives hold the last command until the
  supervisor's watchdog sees the requests stale, then the supervisor brakes every joint;
* ``supervisor@T``: no command from T on; the drives' guard sees their command stream stale
  (``supervisor.watchdog_s``), or their deadline monitor trips first: their own quick stop;
* ``late@T+SPAN``: each command of the span reaches the drives a period late (applied in the
  next period: zero-order hold); the deadline monitor judges the share;
* ``stall@T+SPAN``: the loop process (controller and supervisor) computes nothing for SPAN,
  then answers the present step; the drives hold, then stop on their own as above.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import cell
from . import simulation as sim
from . import trajectory as traj
from .control import Reference, Requests, measured_from_joints
from .kinematics import Array
from .monitors import DeadlineMonitor, FollowingErrorWindow
from .params import Params
from .plant import JointSample
from .safety import DriveGuard
from .stop import REST_RATE, StopTrack
from .supervisor import HOLD, MAIN, STOP, Command

KINDS = ("trajectory", "controller", "supervisor", "late", "stall")
SPANNED = ("late", "stall")
REST_GRACE_S = 2.0  # a stop still braking at the run's end is followed this much longer


@dataclass(frozen=True)
class Fault:
    kind: str
    t_s: float
    span_s: float = 0.0

    @classmethod
    def parse(cls, text: str) -> Fault:
        """``KIND@T`` or, for late and stall, ``KIND@T+SPAN`` (seconds)."""
        kind, at, when = text.partition("@")
        if not at or kind not in KINDS:
            raise ValueError(f"--fault {text!r}: expected KIND@T with KIND one of "
                             f"{', '.join(KINDS)} (late and stall: KIND@T+SPAN)")
        t, plus, span = when.partition("+")
        try:
            t_s, span_s = float(t), float(span) if plus else 0.0
        except ValueError:
            raise ValueError(f"--fault {text!r}: T and SPAN are seconds, e.g. "
                             f"{kind}@1.0{'+0.05' if kind in SPANNED else ''}") from None
        if not (math.isfinite(t_s) and t_s >= 0.0):
            raise ValueError(f"--fault {text!r}: T must be a finite time >= 0 s")
        if kind in SPANNED and not (math.isfinite(span_s) and span_s > 0.0):
            raise ValueError(f"--fault {text!r}: {kind} needs a span > 0 s: {kind}@T+SPAN")
        if kind not in SPANNED and plus:
            raise ValueError(f"--fault {text!r}: a lost {kind} has no span (it stays lost)")
        return cls(kind, t_s, span_s)

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "t_s": self.t_s, "span_s": self.span_s or None}


class Faults:
    """When each injected fault is in effect, in loop steps."""

    def __init__(self, faults: list[Fault], dt: float):
        self.faults, self.dt = faults, dt

    def first(self, kind: str) -> int | None:
        ks = [round(f.t_s / self.dt) for f in self.faults if f.kind == kind]
        return min(ks) if ks else None

    def lost(self, kind: str, k: int) -> bool:
        k0 = self.first(kind)
        return k0 is not None and k >= k0

    def during(self, kind: str, k: int) -> bool:
        return any(f.kind == kind and round(f.t_s / self.dt) <= k
                   < round((f.t_s + f.span_s) / self.dt) for f in self.faults)


@dataclass
class _PathStopTrack:
    """The controller's path stop and its figures (at rest: every joint rate below REST_RATE)."""

    stop: cell.PathStop
    track: StopTrack


class FaultLoop:
    """``simulation.Loop`` stepped as the realtime cell, with faults injected."""

    def __init__(self, params: Params, faults: list[Fault], law: traj.Law | None = None):
        self.loop = loop = sim.Loop(params, law)
        self.params = params
        self.dt = loop.dt
        self.rate = float(params.simulation.rate_hz)
        self.faults = Faults(faults, self.dt)
        s = params.supervisor
        self.window = FollowingErrorWindow(float(s.following_error_m),
                                           arm_steps=int(round(0.5 * self.rate)))
        self.drive_stale = cell.drive_stale_steps(params)
        self.guard = DriveGuard(self.drive_stale)
        self.deadline = DeadlineMonitor(int(round(float(s.deadline_window_s) * self.rate)),
                                        float(s.max_late_fraction),
                                        arm_steps=int(round(2.0 * self.rate)))
        k_lost = self.faults.first("trajectory")
        # the last step with a reference in hand: the run's own end, or the lost horizon's
        self.reference_end = loop.n_steps if k_lost is None else self.covered_to(k_lost)
        self.tracked: Reference | None = None  # the last reference tracked
        self.path_stop: _PathStopTrack | None = None
        self.last_request_k = -1
        self.quick: cell.BrakeStop | None = None  # the drives' own
        self.newest: tuple[int, Command] | None = None  # at the drives
        self.in_flight: tuple[int, Command] | None = None  # late: next period
        self.last_req: Requests | None = None
        self.seen: list[cell.StopRecord] = []  # causes seen by a node that does not carry
        # the hardware's own stop (a drive's fault, or its own quick stop): cause, track
        self.hw_stop: tuple[str, StopTrack] | None = None

    # -- the controller ------------------------------------------------------------------
    def covered_to(self, k_lost: int) -> int:
        """The last step the trajectory node's horizons reached when it was lost at step
        ``k_lost``: it tops its stream up on each state (core/horizon.py's rule)."""
        horizon = max(int(round(float(self.params.trajectory.horizon_s) * self.rate)), 2)
        chunk = min(max(int(round(float(self.params.trajectory.chunk_s) * self.rate)), 1),
                    horizon)
        sent = -1
        for j in range(k_lost):
            if sent - j <= horizon - chunk:
                sent = j + horizon
        return sent

    def reference(self, k: int, js: JointSample) -> Reference | None:
        """Step k's reference: the law's while the horizon has it, then the path stop's
        (None: lost before anything was tracked, nothing to stop from; as the node, the
        controller then requests nothing)."""
        loop = self.loop
        if self.path_stop is None and k > self.reference_end:
            if self.tracked is None:
                return None
            stop = cell.PathStop(self.tracked,
                                 float(self.params.supervisor.stop_deceleration_m_s2), self.dt)
            track = StopTrack(f"reference horizon ran dry at step {k}",
                              cell.POLICY[cell.TRAJECTORY_LOST].lost_control, k,
                              (float(js.x[0]), float(js.x[1])))
            self.path_stop = _PathStopTrack(stop, track)
        if self.path_stop is not None:
            return self.path_stop.stop.reference(loop.model, k)
        return loop.reference(k)

    def request(self, k: int, js: JointSample
                ) -> tuple[Reference, Requests, Any, bool] | None:
        loop = self.loop
        ref = self.reference(k, js)
        if ref is None:
            return None
        meas = measured_from_joints(loop.model, js.t, js.q, js.q_dot, js.phi, js.phi_dot,
                                    loop.previous_x, (*js.effort_main, *js.effort_aux),
                                    loop.controller.fusion)
        loop.previous_x = meas.x
        if self.path_stop is not None and math.dist(meas.x, ref.x) > cell.REANCHOR_M:
            # far from the stop's path (the drives held a torque through a stall, or went
            # torque-free): stop from where it is now, never pull it back
            self.path_stop.stop.reanchor(k, meas.x, meas.x_dot)
            ref = self.path_stop.stop.reference(loop.model, k)
        # (the horizon's look-ahead: none past what the horizon holds, none while stopping)
        ahead = None if self.path_stop is not None or \
            k + loop.controller.lead_steps > self.reference_end else loop.ahead_of(ref)
        req = loop.controller.step(ref, meas, ahead)
        if self.path_stop is None:
            self.tracked = ref
            if k <= loop.n_steps:
                why = self.window.check(k, math.dist(meas.x,
                                                     loop.controller.reading_reference.x))
                if why is not None:  # seen by the controller, carried by the supervisor
                    self.seen.append(cell.StopRecord.seen("controller_node",
                                                          cell.FOLLOWING_ERROR, why, k,
                                                          self.dt, meas.x))
        return ref, req, meas, self.window.reason is not None

    # -- the supervisor --------------------------------------------------------------------
    @property
    def brake(self) -> cell.BrakeStop | None:
        """The supervisor's joint brake (its core object carries it, as in the node)."""
        return self.loop.supervisor.stop

    def begin_brake(self, cause: str, reason: str, k: int) -> None:
        # from where the supervisor has it: the last request's measured point
        self.loop.supervisor.begin_stop(cause, reason, k, self.loop.previous_x)

    def supervise(self, k: int, js: JointSample, request: Any) -> Command | None:
        if self.brake is None and request is not None:
            self.last_request_k = k
            req, meas, lost = request
            if not lost:
                return self.loop.supervisor.step(req, meas)
            self.begin_brake(cell.FOLLOWING_ERROR,
                             "loss of control: the controller's following-error window", k)
        elif self.brake is None:
            # (counted from the start, step 0, when no request ever came)
            age = (k - max(self.last_request_k, 0)) * self.dt
            if age <= float(self.params.supervisor.watchdog_s):
                return None
            self.begin_brake(cell.CONTROLLER_LOST,
                             f"torque requests stale for {age * 1e3:.0f} ms", k)
        return self.loop.supervisor.stop_command(k, js.q, js.q_dot, js.phi, js.phi_dot)[0]

    # -- the drives ------------------------------------------------------------------------
    def hardware_stop(self, k: int, js: JointSample, cause: str, why: str) -> None:
        """The drives stopped by themselves (hosted hardware: ``DriveHardware.fault`` gives
        the drive fault, torque-free; ``stopping`` their own quick stop, the deadline row
        of the policy): from period k on the loop commands nothing (zero torque, which a
        drive in fault or in quick stop ignores) and follows the mechanism to rest."""
        if self.hw_stop is None:
            self.hw_stop = (cause, StopTrack(why, cell.POLICY[cause].lost_control, k,
                                             (float(js.x[0]), float(js.x[1]))))

    def drives(self, k: int, js: JointSample, sent: Command | None) -> Command:
        """What the drives apply in period k: the newest command they have, or their stop."""
        if self.hw_stop is not None:
            rates = (*js.q_dot, *js.phi_dot)
            x = (float(js.x[0]), float(js.x[1]))
            self.hw_stop[1].step(k, (0.0,) * 4, max(map(abs, rates)) < REST_RATE,
                                 lambda: x)
            return Command(k * self.dt, (0.0, 0.0), (0.0, 0.0), STOP, 0.0, 0.0, 0.0)
        if self.in_flight is not None:  # came late, after period k - 1 began
            self.newest, self.in_flight = self.in_flight, None
        if sent is not None:
            if self.faults.during("late", k):
                self.in_flight = (k, sent)
            else:
                self.newest = (k, sent)
        if self.quick is None:
            # (past the run's end the stream is not watched: the run waits for a stop's rest)
            why = cell.drives_stop(self.deadline, k, None if self.newest is None else
                                   self.newest[0], self.drive_stale, self.dt,
                                   stream_watched=k <= self.loop.n_steps)
            if why is not None:
                self.quick = cell.BrakeStop(self.params, "plant_node", cell.DEADLINE, why, k,
                                            (float(js.x[0]), float(js.x[1])))
        if self.quick is not None:  # each drive on its own encoder; the true point
            x = (float(js.x[0]), float(js.x[1]))
            main, aux, _ = self.quick.command(k, js.q, js.q_dot, js.phi, js.phi_dot, lambda: x)
            return Command(k * self.dt, main, aux, HOLD if self.quick.at_rest else STOP,
                           0.0, 0.0, 0.0)
        if self.newest is None:
            return Command(k * self.dt, (0.0, 0.0), (0.0, 0.0), MAIN, 0.0, 0.0, 0.0)
        k_cmd, cmd = self.newest
        main_aux = self.guard.command(k, (k_cmd, (*cmd.main, *cmd.aux)))
        if main_aux == (*cmd.main, *cmd.aux):
            return cmd  # the newest command, held (zero-order hold) if it is not step k's
        return Command(k * self.dt, (main_aux[0], main_aux[1]), (main_aux[2], main_aux[3]),
                       cmd.authority, cmd.blend, cmd.main_sigma, cmd.aux_sigma)

    # -- the run ---------------------------------------------------------------------------
    def stopping(self) -> bool:
        """A stop began and the mechanism is not at rest yet."""
        stops = [s for s in (self.brake, self.quick) if s is not None]
        moving = any(not s.at_rest for s in stops)
        if self.path_stop is not None:
            moving = moving or self.path_stop.track.rest_k is None
        if self.hw_stop is not None:
            moving = moving or self.hw_stop[1].rest_k is None
        return moving

    def period(self, k: int, js: JointSample, computing: bool = True
               ) -> tuple[Command, list[float]]:
        """Loop period k from its joint state: what the drives apply during it, and its row
        of the record (``simulation.COLUMNS``). ``computing``: the loop ran this period (a
        stalled or overrun one did not: the drives hold, then stop by themselves)."""
        loop = self.loop
        computing = computing and not self.faults.during("stall", k)
        request, sent, ref, req = None, None, None, None
        asked = self.request(k, js) if computing and not self.faults.lost(
            "controller", k) else None
        if asked is not None:
            ref, req, meas, lost = asked
            request = (req, meas, lost)
        if computing and not self.faults.lost("supervisor", k):
            sent = self.supervise(k, js, request)
        applied = self.drives(k, js, sent)
        if self.path_stop is not None:
            rates = (*js.q_dot, *js.phi_dot)
            self.path_stop.track.step(k, (*applied.main, *applied.aux),
                                      max(map(abs, rates)) < REST_RATE,
                                      _fixed((float(js.x[0]), float(js.x[1]))))
        if ref is None:  # the controller is lost or stalled: what it should track
            ref = self.path_stop.stop.reference(loop.model, k) if self.path_stop \
                else loop.reference(min(k, self.reference_end))
        if req is None:  # nothing requested this step: the record holds the last one
            req = self.last_req or self.no_request(js.t)
        self.last_req = req
        return applied, sim.row(ref, js, req, applied, loop.model)

    def more(self, k: int) -> bool:
        """Is there a period k to run: the run's own, or a stop still braking after it."""
        n = self.loop.n_steps
        grace = int(round(REST_GRACE_S * self.rate))
        if self.hw_stop is not None:  # the drives' own stop ends the run, at rest
            return k <= self.hw_stop[1].start_k + grace and self.stopping()
        return k <= n or (k <= n + grace and self.stopping())

    def run(self, progress: Callable[[int, int], None] | None = None,
            on_sample: Callable[[int, JointSample], None] | None = None
            ) -> tuple[dict[str, Any], Array]:
        loop, rows = self.loop, []
        k = 0
        while self.more(k):
            js = loop.plant.measure()
            if on_sample is not None:
                on_sample(k, js)
            applied, row = self.period(k, js)
            rows.append(row)
            loop.plant.step(applied.main, applied.aux, self.dt)
            if progress is not None:
                progress(min(k, loop.n_steps), loop.n_steps)
            k += 1
        return self.summary(np.array(rows))

    @staticmethod
    def no_request(t: float) -> Requests:
        zero = (0.0, 0.0)
        return Requests(t, zero, zero, zero, False, False)

    def records(self) -> list[cell.StopRecord]:
        out = []
        if self.path_stop is not None:
            out.append(cell.record_of(self.path_stop.track, "controller_node",
                                      cell.TRAJECTORY_LOST, self.dt))
        out += [s.record() for s in (self.brake, self.quick) if s is not None]
        if self.hw_stop is not None:
            out.append(cell.record_of(self.hw_stop[1], "drives", self.hw_stop[0], self.dt))
        return sorted(out + self.seen, key=lambda r: (r.step, r.node))

    def summary(self, series: Array) -> tuple[dict[str, Any], Array]:
        loop = self.loop
        summary = sim.summarize(self.params, series, loop.path_report["singular_crossings"])
        summary["events"] = [e.as_dict() for e in loop.supervisor.events]
        records = self.records()
        summary["faults_injected"] = [f.as_dict() for f in self.faults.faults]
        summary["stops"] = [r.as_dict() for r in records]
        summary["stop"] = sim.stop_summary(records)  # as `pmech run` makes them
        cause = sim.first_cause(records)
        if cause is not None:
            summary["result"] = sim.stopped(cause)
        return summary, series


def _fixed(x: tuple[float, float]) -> Callable[[], tuple[float, float] | None]:
    return lambda: x


def simulate(params: Params, faults: list[Fault],
             progress: Callable[[int, int], None] | None = None,
             on_sample: Callable[[int, JointSample], None] | None = None,
             law: traj.Law | None = None) -> tuple[dict[str, Any], Array]:
    """``simulation.simulate`` with faults injected (the realtime cell's rules, virtual clock)."""
    return FaultLoop(params, faults, law).run(progress, on_sample)


