"""Periods from an absolute clock, as a controller manager keeps them: each wake-up is the
next deadline (t0 + k * period), never "now + period", so lateness does not accumulate;
a wake-up later than a whole period is an overrun, and the periods it covered are skipped
(ros2_control's ``overruns.manage``: the loop goes on with the present period, the drives
hold their last command through the skipped ones). Pure: the clock and the sleep are given,
so the timing rules are tested on a virtual clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from .histogram import LatencyHistogram


@dataclass
class Wake:
    """One wake-up: the period to run now and the ones skipped before it."""

    k: int
    skipped: range
    late_ns: int  # after its deadline


@dataclass
class PeriodClock:
    period_ns: int
    now_ns: Callable[[], int] = time.monotonic_ns
    sleep_until_ns: Callable[[int], None] = field(default=None)  # type: ignore[assignment]
    t0_ns: int | None = None
    k: int = -1
    overruns: int = 0  # wake-ups later than a whole period
    skipped: int = 0  # periods skipped by them
    jitter: LatencyHistogram = field(default_factory=LatencyHistogram)  # wake-up lateness

    def __post_init__(self) -> None:
        if self.period_ns <= 0:
            raise ValueError(f"period {self.period_ns} ns: must be > 0")
        if self.sleep_until_ns is None:
            self.sleep_until_ns = _sleep_until

    def deadline_ns(self, k: int) -> int:
        assert self.t0_ns is not None
        return self.t0_ns + k * self.period_ns

    def wait(self) -> Wake:
        """Sleep to the next period's deadline; the period to run and what was skipped."""
        if self.t0_ns is None:
            self.t0_ns = self.now_ns()
            self.k = 0
            self.jitter.append(0.0)
            return Wake(0, range(0), 0)
        k = self.k + 1
        self.sleep_until_ns(self.deadline_ns(k))
        now = self.now_ns()
        late = now - self.deadline_ns(k)
        behind = late // self.period_ns  # whole periods past their deadline
        skipped = range(k, k + behind)
        if behind > 0:
            self.overruns += 1
            self.skipped += behind
            k += behind
            late = now - self.deadline_ns(k)
        self.k = k
        self.jitter.append(late / 1e9)
        return Wake(k, skipped, late)


def _sleep_until(deadline_ns: int) -> None:
    """Sleep to an absolute monotonic deadline (the last ~0.2 ms spun: a sleep's own wake-up
    is ~0.06-0.1 ms late on this kind of host)."""
    while True:
        left = deadline_ns - time.monotonic_ns()
        if left <= 0:
            return
        if left > 200_000:
            time.sleep((left - 200_000) / 1e9)
