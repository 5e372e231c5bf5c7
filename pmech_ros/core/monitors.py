"""Loss of control is a fault, never a success: the two monitors that say so.

* ``FollowingErrorWindow`` (the controller's side, which has both A and A_p): |A - A_p| beyond
  ``supervisor.following_error_m``, as every servo drive's following-error window.
* ``DeadlineMonitor`` (the drive side, which sees when commands arrive): in realtime, the
  share of steps over a sliding window whose command was not there in time (late: applied a
  period late, zero-order hold; missed: never arrived) beyond ``supervisor.max_late_fraction``.

Both latch their first trip (the reason, with the figures) and the nodes turn it into a
controlled stop (core/stop.py). Pure: the nodes feed them one step at a time.
"""

from __future__ import annotations

import math
from collections import deque


class FollowingErrorWindow:
    """Trips when the error leaves the window. Armed once the error has been inside it (a run
    that starts off its path, ``simulation.initial_offset``, converges first), but a run that
    never gets inside within ``arm_steps`` trips too: it never was under control."""

    def __init__(self, limit_m: float, arm_steps: int):
        self.limit_m = limit_m
        self.arm_steps = arm_steps
        self.armed = False
        self.steps = 0
        self.max_m = 0.0  # the largest error seen while armed
        self.reason: str | None = None

    def check(self, k: int, error_m: float) -> str | None:
        """Step k's error; the reason if the window trips now (latched: once)."""
        if self.reason is not None:
            return None
        self.steps += 1
        inside = error_m <= self.limit_m  # NaN is not inside
        if not self.armed:
            if inside:
                self.armed = True
                self.max_m = max(self.max_m, error_m)
                return None
            if self.steps < self.arm_steps and math.isfinite(error_m):
                return None
        elif inside:
            self.max_m = max(self.max_m, error_m)
            return None
        self.reason = (f"following error {error_m * 1e3:.3g} mm > "
                       f"{self.limit_m * 1e3:.3g} mm at step {k}"
                       if self.armed or not math.isfinite(error_m) else
                       f"following error {error_m * 1e3:.3g} mm: never within "
                       f"{self.limit_m * 1e3:.3g} mm in the first {self.arm_steps} steps")
        return self.reason


class DeadlineMonitor:
    """Over the last ``window`` steps, the share that had no command in time. Armed once a full
    window has been within the limit (the first steps of a run are late while its processes
    warm up: 82 % of the first 200 ms here, single-process, and 4-7 % after), but a loop that
    never gets within it by ``arm_steps`` trips too: it never kept its deadlines."""

    def __init__(self, window: int, max_fraction: float, arm_steps: int | None = None):
        self.window = max(1, window)
        self.max_fraction = max_fraction
        self.arm_steps = max(self.window, arm_steps if arm_steps is not None else self.window)
        self.recent: deque[bool] = deque(maxlen=self.window)
        self.misses = 0  # in ``recent``
        self.steps = 0
        self.armed = False
        self.reason: str | None = None

    def step(self, k: int, on_time: bool) -> str | None:
        """Step k was applied with its own command (on time) or not; the reason if the monitor
        trips now (latched)."""
        if self.reason is not None:
            return None
        if len(self.recent) == self.window:
            self.misses -= not self.recent[0]
        self.recent.append(on_time)
        self.misses += not on_time
        self.steps += 1
        if len(self.recent) < self.window:
            return None
        within = self.misses <= self.max_fraction * self.window
        if within:
            self.armed = True
            return None
        if not self.armed and self.steps < self.arm_steps:
            return None
        self.reason = (f"deadline: {self.misses} of the last {self.window} steps without their "
                       f"command in time ({self.misses / self.window:.0%} > "
                       f"{self.max_fraction:.0%}) at step {k}"
                       + ("" if self.armed else f", never within it in {self.steps} steps"))
        return self.reason
