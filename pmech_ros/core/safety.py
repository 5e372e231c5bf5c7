"""The cell's safety decisions, pure: FAULT (every drive torque-free), re-arm, the ramp back,
and the watchdogs that trip FAULT. Nodes feed events (a step, a timer tick with what they see
of the graph, a re-arm request) and publish the outputs; this module decides.

States of a ``SafetyLatch``::

    ARMED --trip(reason)--> FAULT --rearm(no blockers)--> RAMP --scale reaches 1--> ARMED
                              ^  rearm refused (reason)     |
                              +-------------trip------------+

In FAULT the torque is zero on every drive, never a held torque. After a re-arm the torque
comes back ramped by at most ``max_step_nm`` per step on any drive (bumpless).

Who trips what:

* ``Watchdog`` (supervisor side): a second publisher on ``drive_command`` (two commanders
  would mix torques: FAULT); torque requests stale while the plant is still there (the
  controller is gone: core/cell.py's policy brakes every joint, not FAULT). Stale means older
  than ``watchdog_s``; in lockstep a slow peer moves nothing, so only a peer that has also
  left the ROS graph counts (decisions never depend on load there). Requests that stop at
  the run's last step end the run: not a fault.
* ``DriveGuard`` (drive side, the plant or a drive driver): a second publisher on
  ``drive_command``; a command older than the watchdog is not applied (torque-free).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from .cell import CONTROLLER_LOST, SECOND_COMMANDER

ARMED, FAULT, RAMP = "armed", "fault", "ramp"


@dataclass(frozen=True)
class FaultRecord:
    """One entry into FAULT: when (wall s and loop step) and why."""

    t_wall: float
    step: int
    reason: str

    def as_dict(self) -> dict[str, float | int | str]:
        return {"t_wall": self.t_wall, "step": self.step, "reason": self.reason}


class SafetyLatch:
    """FAULT latched until an explicit re-arm, then the ramp back to full torque."""

    def __init__(self, max_step_nm: float | None):
        """``max_step_nm``: the ramp after a re-arm, N m per step on any drive (None: no
        ramp, full torque at once; for a drive that is commanded by a ramping supervisor)."""
        if max_step_nm is not None and not max_step_nm > 0:
            raise ValueError("max_step_nm must be > 0")
        self.max_step_nm = max_step_nm
        self.state = ARMED
        self.reason: str | None = None  # of the current FAULT
        self.faults: list[FaultRecord] = []
        self.scale_now = 1.0

    @property
    def faulted(self) -> bool:
        return self.state == FAULT

    def trip(self, reason: str, step: int, t_wall: float) -> bool:
        """Enter FAULT (True), or stay in it (False: the first reason stands)."""
        if self.state == FAULT:
            return False
        self.state, self.reason, self.scale_now = FAULT, reason, 0.0
        self.faults.append(FaultRecord(t_wall, step, reason))
        return True

    def rearm(self, blockers: list[str]) -> tuple[bool, str]:
        """Leave FAULT unless something still blocks it; (accepted, what happened)."""
        if self.state != FAULT:
            return False, "not in FAULT: nothing to re-arm"
        if blockers:
            return False, "re-arm refused: " + ", ".join(blockers)
        why = f"re-armed after FAULT ({self.reason})"
        self.reason = None
        if self.max_step_nm is None:
            self.state, self.scale_now = ARMED, 1.0
        else:
            self.state, self.scale_now = RAMP, 0.0
        return True, why

    def ramp_in(self) -> None:
        """Torque back from zero at the ramp (after a stop the drives held, not a FAULT)."""
        if self.state != FAULT and self.max_step_nm is not None:
            self.state, self.scale_now = RAMP, 0.0

    def scale(self, torques: tuple[float, ...]) -> tuple[float, ...]:
        """The torques the drives may apply now: zero in FAULT, ramped in RAMP."""
        if self.state == FAULT:
            return tuple(0.0 for _ in torques)
        if self.state == RAMP and self.max_step_nm is not None:
            size = max(max((abs(x) for x in torques), default=0.0), 1e-9)
            self.scale_now = min(1.0, self.scale_now + self.max_step_nm / size)
            if self.scale_now >= 1.0:
                self.state = ARMED
            return tuple(self.scale_now * x for x in torques)
        return torques


def second_publisher(drive_command_publishers: int) -> str | None:
    """Two commanders would mix torques on the drives."""
    if drive_command_publishers > 1:
        return f"{drive_command_publishers} publishers on drive_command"
    return None


def peer_stale(age_s: float, watchdog_s: float, realtime: bool,
               publishers: Callable[[], int]) -> bool:
    """Is a peer gone, its last message ``age_s`` old? Realtime: late beyond the watchdog.
    Lockstep: late and no longer in the ROS graph (``publishers``, asked only then): a slow
    lockstep peer only slows the loop, so decisions never depend on load there."""
    if age_s <= watchdog_s:
        return False
    return realtime or publishers() == 0


@dataclass(frozen=True)
class GraphView:
    """What a node sees of its peers at one timer tick."""

    drive_command_publishers: int
    request_publishers: int  # on torque_request (the controller)
    plant_publishers: int  # on joint_states (the plant or drive driver)


class Trip(NamedTuple):
    """What a watchdog saw: the cause (core/cell.py's policy decides the stop) and why."""

    cause: str
    reason: str


class Watchdog:
    """The supervisor's watchdog decisions, from the last request's step and age."""

    def __init__(self, watchdog_s: float, realtime: bool, final_step: int | None):
        self.watchdog_s = watchdog_s
        self.realtime = realtime
        self.final_step = final_step

    def run_complete(self, last_k: int) -> bool:
        """Requests that stop at the run's last step (as the plant counts it) end the run."""
        return self.final_step is not None and self.final_step - 1 <= last_k <= self.final_step

    def stale(self, age_s: float, publishers: int) -> bool:
        """Is a peer gone? (``peer_stale``)"""
        return peer_stale(age_s, self.watchdog_s, self.realtime, lambda: publishers)

    def check(self, graph: GraphView, last_k: int, request_age_s: float | None
              ) -> Trip | None:
        """What to stop for now, or None."""
        why = second_publisher(graph.drive_command_publishers)
        if why is not None:
            return Trip(SECOND_COMMANDER, why)
        if self.run_complete(last_k):
            return None
        if (request_age_s is not None and graph.plant_publishers > 0
                and self.stale(request_age_s, graph.request_publishers)):
            return Trip(CONTROLLER_LOST, f"torque requests stale for {request_age_s * 1e3:.0f} "
                        "ms (controller gone?)")
        return None

    def rearm_blockers(self, graph: GraphView, request_age_s: float | None) -> list[str]:
        """What keeps a re-arm from being accepted now."""
        out = []
        if request_age_s is None or request_age_s >= self.watchdog_s:
            out.append("requests not fresh")
        why = second_publisher(graph.drive_command_publishers)
        if why is not None:
            out.append(why)
        return out


class DriveGuard:
    """The drive side: apply a command only while it is fresh and only one commander speaks."""

    def __init__(self, watchdog_steps: int):
        self.watchdog_steps = max(1, watchdog_steps)
        self.latch = SafetyLatch(None)  # the supervisor ramps; the drive needs none

    def command(self, k: int, last: tuple[int, tuple[float, ...]] | None
                ) -> tuple[float, ...]:
        """The efforts to apply at step k from the newest command (its step, efforts)."""
        if self.latch.faulted or last is None or k - last[0] > self.watchdog_steps:
            return (0.0, 0.0, 0.0, 0.0)  # torque-free, never an old torque held
        return last[1]

    def check(self, drive_command_publishers: int, step: int, t_wall: float) -> str | None:
        """Enter FAULT on a second commander; the reason when newly entered."""
        why = second_publisher(drive_command_publishers)
        if why is not None and self.latch.trip(why, step, t_wall):
            return why
        return None

    def rearm(self, drive_command_publishers: int) -> tuple[bool, str]:
        why = second_publisher(drive_command_publishers)
        return self.latch.rearm([why] if why else [])
