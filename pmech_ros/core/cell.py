"""The cell's stop policy, one table: which stop follows which cause, who carries it, what
follows at rest; the typed record of a stop; and the drive-side step that carries a joint
brake (the supervisor's stop and the drives' own quick stop are the same object).

The rule behind the table: a moving mechanism is never left torque-free unless the drives
themselves cannot be trusted with a command (they faulted, or two commanders speak on
``drive_command`` and a mix of both would be applied). Whoever is still alive nearest the
drives stops them:

* the trajectory is lost: the controller still has the model and the joint states, so it
  brakes along the path (``trajectory.BrakeLaw``, ``supervisor.stop_deceleration_m_s2``);
* the controller is lost (or its requests are stale, or say the following error tripped): the
  supervisor damps every joint (``stop.JointBrake``), model-free, from the joint states;
* the supervisor is lost (or commands arrive late or not at all): the drives' own deadline
  monitor trips and each drive damps its own joint from its own encoder.

A joint brake takes the kinetic energy out through every drive (power <= 0 on each), so it is
safe at any pose, a type-II one included; at rest it holds the pose with a spring. Whichever
peer is lost, anywhere on the paper's run, the mechanism is at rest within 0.4 s of the loss
(worst: 0.34 s controller, 0.36 s supervisor, 0.33 s trajectory; ``stop_damping_nms``,
``stop_deceleration_m_s2``; tests/test_stop_policy.py). Pure: the nodes and the offline fault
loop (core/faults.py) share it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from . import trajectory as traj
from .control import Reference, Vec2
from .kinematics import UnreachableError
from .monitors import DeadlineMonitor
from .params import Params
from .scalar import Model
from .stop import JointBrake, StopTrack

# causes (summary.json -> stop.cause, the stop report's cause)
TRAJECTORY_LOST = "trajectory lost"
JOB_STOPPED = "job stopped"
CONTROLLER_LOST = "controller lost"
FOLLOWING_ERROR = "following error"
DEADLINE = "deadline"
DEACTIVATE = "deactivate"
JOB_DONE = "job done"
SECOND_COMMANDER = "second commander"
DRIVE_FAULT = "drive fault"

# the stops
PATH_STOP = "path stop"  # IEC 60204-1 category 2 along the path (the controller's law)
JOINT_BRAKE = "joint brake"  # category 2, model-free: every joint damped, then held
TORQUE_FREE = "torque-free"  # category 0: FAULT, latched until a re-arm


@dataclass(frozen=True)
class Rule:
    when: str  # what is seen
    stop: str
    by: str  # the node that carries it
    at_rest: str  # what follows once at rest
    ends: str  # what ends it
    lost_control: bool  # an error (the run fails), or a commanded stop


HOLD = "holds the rest pose"

POLICY: dict[str, Rule] = {
    TRAJECTORY_LOST: Rule(
        "references stale beyond supervisor.watchdog_s, a streamed horizon run dry, or a "
        "reference rejected", PATH_STOP, "controller_node", "holds the stop point",
        "fresh per-step references; a horizon's stop is latched", True),
    JOB_STOPPED: Rule("the controller's ~/stop (a job cancelled)", PATH_STOP,
                      "controller_node", "holds the stop point", "a new run", False),
    CONTROLLER_LOST: Rule(
        "torque requests stale beyond supervisor.watchdog_s while joint states come",
        JOINT_BRAKE, "supervisor_node", HOLD, "a re-arm once requests are fresh", True),
    FOLLOWING_ERROR: Rule(
        "the output point off its reference beyond supervisor.following_error_m (the "
        "request's lost_control flag)", JOINT_BRAKE, "supervisor_node", HOLD,
        "deactivate, activate", True),
    DEADLINE: Rule(
        "a lost supervisor, or commands late or missing: more than supervisor."
        "max_late_fraction of supervisor.deadline_window_s", JOINT_BRAKE,
        "plant_node (the drives, each on its own encoder)", HOLD, "deactivate, activate", True),
    DEACTIVATE: Rule("a lifecycle deactivate", JOINT_BRAKE, "supervisor_node", HOLD,
                     "activate", False),
    JOB_DONE: Rule("a drive driver's cell past the job's last step", JOINT_BRAKE,
                   "supervisor_node", HOLD, "activate", False),
    SECOND_COMMANDER: Rule(
        "a second publisher on drive_command: no command can be trusted", TORQUE_FREE,
        "supervisor_node and the drives", "torque-free", "a re-arm with one commander", True),
    DRIVE_FAULT: Rule("the drive's own fault (CiA 402 fault reaction)", TORQUE_FREE,
                      "the drives", "torque-free", "the drive's fault reset", True),
}


def policy_markdown() -> str:
    """The table as the docs show it (docs/cell.md carries this text; a test compares)."""
    rows = ["| cause | seen as | stop | carried by | at rest | ends with |",
            "|---|---|---|---|---|---|"]
    rows += [f"| {cause} | {r.when} | {r.stop} | {r.by} | {r.at_rest} | {r.ends} |"
             for cause, r in POLICY.items()]
    return "\n".join(rows)


@dataclass(frozen=True)
class StopRecord:
    """One stop, typed: in the stop report on the wire (interfaces/layouts.StopReport), in
    the bag and in summary.json's ``stop``. Figures that do not exist yet are None (not at
    rest: no time to rest)."""

    node: str
    cause: str
    stop: str
    reason: str
    lost_control: bool
    step: int
    t_s: float
    start_x: tuple[float, float]
    at_rest: bool
    at_rest_step: int | None
    time_s: float | None
    distance_m: float | None
    peak_torque_nm: float
    drift_m: float
    carried: bool = True  # this node carries the stop (its figures); False: it saw the cause
    # the step the stop was decided at (``step`` is its first braked one): its reports share it
    decided_step: int | None = None

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["start_x"] = list(self.start_x)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StopRecord:
        return cls(**{**d, "start_x": tuple(d["start_x"])})

    @classmethod
    def seen(cls, node: str, cause: str, reason: str, k: int, dt: float,
             x: tuple[float, float]) -> StopRecord:
        """A cause seen by a node that does not carry its stop (the controller's following
        error: the supervisor brakes)."""
        return cls(node, cause, POLICY[cause].stop, reason, POLICY[cause].lost_control, k,
                   round(k * dt, 9), x, False, None, None, None, 0.0, 0.0, False, k)


def record_of(track: StopTrack, node: str, cause: str, dt: float, carried: bool = True,
              decided: int | None = None) -> StopRecord:
    def finite(v: float) -> float | None:  # (k * dt: 0.569, not 0.5690000000000001)
        return None if math.isnan(v) else round(v, 9)
    rule = POLICY[cause]
    return StopRecord(node, cause, rule.stop, track.reason, track.lost_control, track.start_k,
                      round(track.start_k * dt, 9), track.start_x, track.rest_k is not None,
                      track.rest_k, finite(track.time_s(dt)), finite(track.distance_m()),
                      track.peak_torque_nm, track.drift_m, carried,
                      track.start_k if decided is None else decided)


# the drives wait this much past supervisor.watchdog_s before they stop on a stopped command
# stream: a lost controller is the supervisor's stop (its watchdog ticks every 5 ms, its first
# command follows the next joint state), a lost supervisor the drives' own
DRIVE_GRACE_S = 0.02


def drive_stale_steps(params: Params) -> int:
    """Loop periods without a new command after which the drives stop by themselves."""
    s, rate = params.supervisor, float(params.simulation.rate_hz)
    return int(round((float(s.watchdog_s) + DRIVE_GRACE_S) * rate))


def drives_stop(deadline: DeadlineMonitor, k: int, newest_k: int | None, stale_steps: int,
                dt: float, stream_watched: bool = True) -> str | None:
    """Why the drives stop by themselves in period k (None: they do not): the deadline
    monitor's share of late periods, or (``stream_watched``) no new command for more than
    ``stale_steps`` (``newest_k``: the step of the newest command they have; None: none)."""
    why = deadline.step(k, newest_k == k)
    if why is None and stream_watched and newest_k is not None and k - newest_k > stale_steps:
        why = f"no command for {(k - newest_k) * dt * 1e3:.0f} ms"
    return why


BEGAN, AT_REST = "began", "at rest"  # a stop's news, each worth a report


class BrakeStop:
    """A joint brake in progress and its figures: begun for a cause at step k from point x;
    ``command`` once per step of the stop, with that step's joint state."""

    def __init__(self, params: Params, node: str, cause: str, reason: str, k: int,
                 x: tuple[float, float]):
        if POLICY[cause].stop != JOINT_BRAKE:
            raise ValueError(f"{cause}: its stop is the {POLICY[cause].stop}, not a joint brake")
        self.node, self.cause = node, cause
        self.dt = 1.0 / float(params.simulation.rate_hz)
        self.brake = JointBrake.from_params(params)
        self.track = StopTrack(reason, POLICY[cause].lost_control, k, x)
        self.decided_k = k
        self.first = True

    @property
    def reason(self) -> str:
        return self.track.reason

    @property
    def at_rest(self) -> bool:
        return self.brake.at_rest

    def command(self, k: int, q: Vec2, q_dot: Vec2, phi: Vec2, phi_dot: Vec2,
                point: Callable[[], tuple[float, float] | None]) -> tuple[Vec2, Vec2, str]:
        """(main, aux) torques for step k, and the news: BEGAN on the stop's first step,
        AT_REST on the step the mechanism came to rest, else "" (each worth a report). The
        first step is where and when the stop began (it was begun from the last point and
        step known, which a lost controller's stale requests leave a watchdog's time
        behind)."""
        news = ""
        if self.first:
            self.first, news = False, BEGAN
            self.track.start_k = k
            x = point()
            if x is not None:
                self.track.start_x = x
        main, aux = self.brake.command(q, q_dot, phi, phi_dot)
        if self.track.step(k, main + aux, self.brake.at_rest, point):
            news = AT_REST
        return main, aux, news

    def record(self) -> StopRecord:
        return record_of(self.track, self.node, self.cause, self.dt, decided=self.decided_k)


# a stop whose measured point is this far from its path starts again from there: 5 mm is
# far above what tracking gives (um) and far below a pull that would be dangerous
REANCHOR_M = 0.005


class PathStop:
    """The controller's stop along the path (IEC 60204-1 category 2): from the last reference
    it tracked (``holding``), a constant deceleration along the direction of motion until at
    rest, then a hold there (``trajectory.BrakeLaw``). No run-away, no extrapolation."""

    def __init__(self, holding: Reference, decel_m_s2: float, dt: float):
        self.holding, self.decel, self.dt = holding, decel_m_s2, dt
        self.law: traj.BrakeLaw | None = None

    def begin_at(self, k: int) -> traj.BrakeLaw:
        """The braking begins at the step before the first it is asked for (k). When steps
        after ``holding`` went uncommanded (the loop stalled and the drives held the last
        torque, so the mechanism went on at its acceleration), it begins where that took it,
        at that speed: from ``holding`` itself the law would already be that far into the
        braking, and its first step would ask for the missed deceleration at once (a
        request of 115 N m, 14 steps late at 200 Hz)."""
        h = self.holding
        t0 = max(h.t, (k - 1) * self.dt)
        g = t0 - h.t
        x0 = (h.x[0] + h.x_dot[0] * g + 0.5 * h.x_ddot[0] * g * g,
              h.x[1] + h.x_dot[1] * g + 0.5 * h.x_ddot[1] * g * g)
        v0 = (h.x_dot[0] + h.x_ddot[0] * g, h.x_dot[1] + h.x_ddot[1] * g)
        self.law = traj.BrakeLaw(t0, x0, v0, self.decel)
        return self.law

    def reanchor(self, k: int, x: Vec2, x_dot: Vec2) -> None:
        """Stop from where the mechanism is (far from the stop's path): never pull it back."""
        self.law = traj.BrakeLaw(k * self.dt, x, x_dot, self.decel)

    def reference(self, model: Model, k: int) -> Reference:
        """Step k of the stop."""
        if self.law is None:
            self.begin_at(k)
        assert self.law is not None
        try:
            return traj.reference(model, self.law, k * self.dt)
        except (UnreachableError, ZeroDivisionError):
            # the braking path left the workspace (or met a drive axis): hold where it was
            h, z = self.holding, (0.0, 0.0)
            return Reference(k * self.dt, h.x, z, z, h.q, z, z, h.phi, z, z)
