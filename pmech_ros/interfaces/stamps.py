"""Loop steps and header stamps: the cell stamps step k with k / rate, rounded to the ns.

Lockstep keys on these stamps (never on ``/clock`` or receive times), so this arithmetic is
part of the wire contract; ``t = k * dt`` (dt = 1 / rate) is the loop's time exactly as the
offline loop computes it.
"""

from __future__ import annotations

NS_PER_S = 1_000_000_000


def step_of_ns(stamp_ns: int, rate_hz: float) -> int:
    """Loop step k of a stamp (ns)."""
    return int(round(stamp_ns * rate_hz / 1e9))


def ns_of_step(k: int, rate_hz: float) -> int:
    """The stamp (ns) of loop step k."""
    return int(round(k * 1e9 / rate_hz))


def time_of_step(k: int, rate_hz: float) -> float:
    """The loop's time of step k: k * dt with dt = 1 / rate, as the offline loop has it."""
    return k * (1.0 / rate_hz)


def split_ns(stamp_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a stamp, as builtin_interfaces/Time holds it."""
    sec, nanosec = divmod(stamp_ns, NS_PER_S)
    return sec, nanosec
