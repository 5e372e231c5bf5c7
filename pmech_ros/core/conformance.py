"""The judgements of `pmech check-driver`: does a drive driver follow msg_docs/? Pure: the
checker node (drivers/checker.py) records what the driver sent and how it answered, these
say pass, warn or fail, with the figures and, where it can be told, what is wrong.

Each rule is the contract's (msg_docs/README.md): names ``q1 q2 phi1 phi2`` mapped by name;
SI units (rad, rad/s, N m); ``header.stamp = k / rate``, one state per step, k counted from
activation; ``effort`` = the torque applied during the step that led to the state; a command
older than the watchdog is not applied (torque-free); QoS that the cell's endpoints match.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .kinematics import Geometry, elbows
from .monitors import LATE, MISSING, ON_TIME, TORQUE_FREE, UNMATCHED

JOINT_NAMES = ("q1", "q2", "phi1", "phi2")
PASS, WARN, FAIL = "pass", "warn", "fail"
CLOSURE_TOL_M = 1e-4  # both arms must meet within this: 0.1 mm (encoder noise is ~um)
WALL_CLOCK_S = 1e8  # a stamp past ~3 years of steps: the wall clock, not k / rate


@dataclass
class Check:
    name: str
    status: str
    summary: str
    figures: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "status": self.status, "summary": self.summary,
                "figures": self.figures}


def names(samples: Sequence[tuple[Sequence[str], int, int, int]]) -> Check:
    """(names, len(position), len(velocity), len(effort)) of each state."""
    if not samples:
        return Check("joint names and order", FAIL, "no joint_states received")
    bad = [s for s in samples if sorted(s[0]) != sorted(JOINT_NAMES) or len(set(s[0])) != 4]
    if bad:
        return Check("joint names and order", FAIL,
                     f"names {list(bad[0][0])}: must be {', '.join(JOINT_NAMES)} (each once)",
                     {"bad messages": len(bad), "messages": len(samples)})
    short = [s for s in samples if s[1] != 4 or s[2] != 4]
    if short:
        return Check("joint names and order", FAIL, f"position/velocity of {short[0][1]}/"
                     f"{short[0][2]} values for 4 names", {"bad messages": len(short)})
    no_effort = sum(1 for s in samples if s[3] != 4)
    order = list(samples[-1][0])
    if no_effort:
        return Check("joint names and order", FAIL, f"{no_effort} of {len(samples)} states "
                     "without 4 efforts (the applied torques): the cell cannot see whether "
                     "its commands arrive", {"order": order})
    note = "" if tuple(order) == JOINT_NAMES else " (not the usual order: fine, by name)"
    return Check("joint names and order", PASS, f"{' '.join(order)}{note}", {"order": order})


def stamps(stamps_ns: Sequence[int], arrivals_s: Sequence[float], rate_hz: float) -> Check:
    """Stamps k / rate (whole steps), one per step, monotonic, advancing with the wall clock."""
    if len(stamps_ns) < 2:
        return Check("stamp convention", FAIL, "fewer than 2 states received")
    period_ns = 1e9 / rate_hz
    k = [round(s / period_ns) for s in stamps_ns]
    off_grid = sum(1 for s, kk in zip(stamps_ns, k, strict=True)
                   if abs(s - round(kk * period_ns)) > 1)
    steps = np.diff(k)
    figures = {"first stamp s": stamps_ns[0] / 1e9, "states": len(k),
               "off the k/rate grid": off_grid, "repeats": int(np.sum(steps == 0)),
               "backwards": int(np.sum(steps < 0)), "gaps (lost states)": int(np.sum(steps > 1))}
    wall = arrivals_s[-1] - arrivals_s[0]
    pace = (k[-1] - k[0]) / rate_hz / wall if wall > 0 else float("nan")
    figures["stamp time per wall second"] = pace
    if stamps_ns[0] / 1e9 > WALL_CLOCK_S:
        return Check("stamp convention", FAIL, f"stamps look like the wall clock "
                     f"({stamps_ns[0] / 1e9:.4g} s): they must be k / rate, k counted from "
                     "activation", figures)
    if off_grid > 0.01 * len(k):
        return Check("stamp convention", FAIL, f"{off_grid} of {len(k)} stamps are not whole "
                     f"steps of 1/{rate_hz:g} s", figures)
    if figures["backwards"]:
        return Check("stamp convention", FAIL, f"{figures['backwards']} stamps went back",
                     figures)
    if not 0.95 <= pace <= 1.05:
        return Check("stamp convention", FAIL, f"stamps advance {pace:.3g} s per second of "
                     f"wall time (the driver's loop is not at {rate_hz:g} Hz)", figures)
    lost = figures["gaps (lost states)"] + figures["repeats"]
    if lost > 0.02 * len(k):
        return Check("stamp convention", WARN, f"{lost} of {len(k)} steps lost or repeated",
                     figures)
    return Check("stamp convention", PASS, f"k / rate, one per step ({len(k)} states, "
                 f"from step {k[0]})", figures)


def closure_m(geom: Geometry, q: Sequence[float], phi: Sequence[float]) -> float:
    """How far apart the two arms' ends are for encoder readings q (link angle minus
    ``geometry.q_offset``) and interior elbow angles phi: 0 for a reading of one real pose.
    The elbow side is not known, so the nearest of the four combinations."""
    if not all(math.isfinite(v) for v in (*q, *phi)):
        return math.inf
    qt = np.asarray(q, dtype=float) + geom.q_offset
    b, e = elbows(geom, qt)
    ends = []
    for elbow, base, l2, angle in ((b, geom.bases[0], geom.l2[0], phi[0]),
                                   (e, geom.bases[1], geom.l2[1], phi[1])):
        back = math.atan2(base[1] - elbow[1], base[0] - elbow[0])  # from the elbow to its drive
        ends.append([elbow + l2 * np.array([math.cos(back + s * angle),
                                            math.sin(back + s * angle)]) for s in (1, -1)])
    return min(float(np.hypot(*(a - c))) for a in ends[0] for c in ends[1])


def reading_that_closes(geom: Geometry, values: Sequence[float]) -> str | None:
    """For a state that does not close: an order or a unit in which its 4 values (as named
    q1 q2 phi1 phi2) would, said in words; None if none does."""
    for scale, unit in ((1.0, ""), (math.pi / 180.0, " in degrees"),
                        (2 * math.pi / 1000.0, " in 1/1000 turns")):
        for perm in itertools.permutations(range(4)):
            v = [values[i] * scale for i in perm]
            if closure_m(geom, v[:2], v[2:]) < CLOSURE_TOL_M:
                if perm == (0, 1, 2, 3) and not unit:
                    return None
                said = ", ".join(f"{JOINT_NAMES[j]} is what is named {JOINT_NAMES[i]}"
                                 for j, i in enumerate(perm) if i != j)
                return (said or "the order is right") + unit
    return None


def units_and_ranges(geom: Geometry, positions: Sequence[Sequence[float]],
                     velocities: Sequence[Sequence[float]]) -> Check:
    """Angles in rad (q within a turn, phi in (0, pi)), rates plausible, and the four angles
    one pose of this mechanism (the loop closes)."""
    if not positions:
        return Check("units and ranges", FAIL, "no states")
    p = np.asarray(positions, dtype=float)  # (n, 4) in q1 q2 phi1 phi2 order
    v = np.asarray(velocities, dtype=float)
    max_rate = float(np.max(np.abs(v))) if v.size else 0.0
    figures: dict[str, Any] = {"q range rad": [float(p[:, :2].min()), float(p[:, :2].max())],
                               "phi range rad": [float(p[:, 2:].min()), float(p[:, 2:].max())],
                               "max |rate| rad/s": max_rate}
    if not np.all(np.isfinite(p)) or not np.all(np.isfinite(v)):
        return Check("units and ranges", FAIL, "NaN or Inf in positions or velocities", figures)
    residual = max(closure_m(geom, row[:2], row[2:]) for row in p[:: max(1, len(p) // 50)])
    figures["loop closure m"] = residual
    if residual > CLOSURE_TOL_M:
        hint = reading_that_closes(geom, p[-1])
        why = f"; it closes if {hint}" if hint else ""
        return Check("units and ranges", FAIL, f"the four angles are no pose of this "
                     f"mechanism: the arms miss each other by {residual:.3g} m{why}", figures)
    if np.any(np.abs(p[:, :2]) > 2 * math.pi) or np.any(p[:, 2:] <= 0) or \
            np.any(p[:, 2:] >= math.pi):
        return Check("units and ranges", FAIL, "angles out of range: q within a turn, phi in "
                     "(0, pi) rad", figures)
    if max_rate > 100.0:
        return Check("units and ranges", FAIL, "rates above 100 rad/s: not rad/s?", figures)
    return Check("units and ranges", PASS, f"rad, rad/s; the loop closes within "
                 f"{residual:.2g} m", figures)


def effort_ratio(commands: Sequence[Sequence[float]], echoes: Sequence[Sequence[float]]
                 ) -> float:
    """Least-squares scale from the commanded to the echoed torques (1: N m, as sent)."""
    c = np.asarray(commands, dtype=float).ravel()
    e = np.asarray(echoes, dtype=float).ravel()
    den = float(c @ c)
    return float(c @ e) / den if den > 0 else float("nan")


def zero_command(echoes: Sequence[Sequence[float]]) -> Check:
    if not echoes:
        return Check("zero command", FAIL, "no states while commanding zero")
    peak = float(np.max(np.abs(np.asarray(echoes, dtype=float))))
    if peak > 1e-9:
        return Check("zero command", FAIL, f"commanded 0, it reports applying up to {peak:.3g}"
                     " N m", {"peak |effort| N m": peak})
    return Check("zero command", PASS, f"0 N m applied over {len(echoes)} steps",
                 {"peak |effort| N m": peak})


def answered(counts: dict[str, int]) -> int:
    """The steps of EchoMonitor classes ``counts`` the checker sent a command for."""
    return sum(counts.values()) - counts.get(MISSING, 0)


MIN_ANSWERED = 20  # answered states below which the echo does not judge the driver


def effort_echo(counts: dict[str, int], ratio: float) -> Check:
    """The classes of core.monitors.EchoMonitor while each state was answered at once."""
    # a step the checker sent nothing for (its state lost, or the checker too slow to answer
    # it: a busy machine) says nothing of the driver; the driver is judged on the rest
    n = answered(counts)
    figures: dict[str, Any] = {**counts, "echo / command": ratio}
    if n <= 0:
        return Check("effort echo", FAIL, "no answered state came back", figures)
    if n < MIN_ANSWERED:
        return Check("effort echo", WARN, f"the checker answered only {n} states (too busy "
                     "a machine to judge the driver on them)", figures)
    on_time = counts[ON_TIME] / n
    figures["on time fraction"] = on_time
    if counts[UNMATCHED] > n / 2:
        if math.isfinite(ratio) and abs(ratio - 1.0) > 0.05 and abs(ratio) > 1e-6:
            why = (f"the effort is {ratio:.4g} x the command: not N m (mN m?)"
                   if abs(ratio - 1000) < 50 else f"the effort is {ratio:.4g} x the command")
        else:
            why = "the effort is not the torque commanded (a measured torque? msg_docs asks "\
                  "for the applied command)"
        return Check("effort echo", FAIL, why, figures)
    if counts[TORQUE_FREE] > n / 2:
        return Check("effort echo", FAIL, "it reports zero torque for commands it got: "
                     "commands not applied (inactive, FAULT?)", figures)
    if counts[LATE] > 0.5 * n and on_time < 0.3:
        # never in its own step: the driver holds each command back (its own queue, or it
        # applies a command from the next period's start on, a period after it arrived)
        return Check("effort echo", FAIL, f"late: {counts[LATE] / n:.0%} of the commands "
                     "answered were applied a period or more late, few in their own step: the "
                     "driver holds each one back", figures)
    # an occasional late or missing one is timing (a loaded machine): the round trip says it
    share = n / sum(counts.values())
    return Check("effort echo", PASS, f"the commanded torque, {on_time:.1%} of the commands "
                 f"answered in their own step (the checker answered {share:.0%} of the "
                 "states)", figures)


def latency(reply_s: Sequence[float], slack: dict[float, float], period_s: float) -> Check:
    """reply_s: this checker's own state-in to command-out times; slack: hold-back (s) ->
    fraction applied on time. The driver's round trip (state out to command in) is what a
    period leaves: the largest hold-back still on time >= 95 % bounds it."""
    r = np.asarray(reply_s, dtype=float) * 1e3
    figures: dict[str, Any] = {
        "checker reply ms p50/p99": [float(np.percentile(r, 50)), float(np.percentile(r, 99))]
        if r.size else None,
        "on time by hold-back": {f"{d * 1e3:.2f} ms": round(f, 4) for d, f in slack.items()}}
    fine = [d for d, f in sorted(slack.items()) if f >= 0.95]
    if not fine:
        at_once = slack.get(0.0, 0.0)
        if at_once >= 0.5:  # most arrive in time: a busy machine, or a driver near its limit
            return Check("round-trip latency", WARN, f"{1 - at_once:.0%} of the commands "
                         "missed their step even when answered at once (a loaded machine, or "
                         "a driver that answers late)", figures)
        return Check("round-trip latency", FAIL, f"{1 - at_once:.0%} of the commands missed "
                     "their step even when answered at once", figures)
    budget = period_s - max(fine)
    figures["round trip p95 at most ms"] = budget * 1e3
    return Check("round-trip latency", PASS if budget <= 0.8 * period_s else WARN,
                 f"round trip (state out, command in) under {budget * 1e3:.2f} ms for 95 % "
                 f"of the steps (a period is {period_s * 1e3:.3g} ms)", figures)


BRAKING, FREE = "braking", "torque-free"  # how a state is released from the command


def released(effort: Sequence[float], velocity: Sequence[float],
             last_command: Sequence[float] | None) -> str | None:
    """Is this state's effort no longer the last command's: torque-free (all zero), or
    braking (not the command, and on every joint against the motion or zero: the drives'
    own stop, which puts no energy in)? None: the command's torque, or one that is neither."""
    if max(abs(e) for e in effort) <= 1e-9:
        return FREE
    if last_command is not None and max(abs(e - c) for e, c in zip(
            effort, last_command, strict=True)) > 1e-9 and all(
            e * v <= 1e-12 for e, v in zip(effort, velocity, strict=True)):
        return BRAKING
    return None


def stale_command(last_command_s: float, released_s: float | None, watchdog_s: float,
                  period_s: float, how: str | None = None) -> Check:
    """After the last command, the first state without its torque (``released``): within
    the watchdog, give or take what this checker's own clock adds (a state it takes late on
    a busy machine), up to another watchdog period."""
    if released_s is None:
        return Check("stale command", FAIL, f"still applying torque {3 * watchdog_s:g} s after "
                     f"the last command (the watchdog is {watchdog_s:g} s), neither braking "
                     "nor torque-free: a stale torque is held")
    after = released_s - last_command_s
    what = "braking (the drives' own stop)" if how == BRAKING else FREE
    figures = {"stopped after s": after, "watchdog s": watchdog_s, "stop": how or FREE}
    if after > 2 * watchdog_s + 3 * period_s:
        return Check("stale command", FAIL, f"{what} only {after * 1e3:.1f} ms after the "
                     f"last command (watchdog {watchdog_s * 1e3:g} ms)", figures)
    return Check("stale command", PASS, f"{what} {after * 1e3:.1f} ms after the last "
                 f"command (watchdog {watchdog_s * 1e3:g} ms)", figures)


def rearm(answer: tuple[bool, str] | None, applied_after: float, applied_before: float
          ) -> Check:
    """After ``~/rearm`` (not in FAULT: it must change nothing) the commands are applied (in
    their step or late: timing is the round trip's to judge) about as often as before it
    (``applied_before``: the echo phase's share). Both shares are of the steps the checker
    answered. A driver that a re-arm broke applies next to none; fewer than before, but a
    fifth or more, is the checker's timing on a loaded host (a third after against two
    thirds before is possible), which the round trip judges."""
    figures: dict[str, Any] = {"applied after fraction": applied_after,
                               "applied before fraction": applied_before}
    if answer is None:
        status, said = WARN, "no ~/rearm service (std_srvs/Trigger) on the driver"
    else:
        figures["answer"] = {"success": answer[0], "message": answer[1]}
        status, said = PASS, f"~/rearm answered {answer[0]}: '{answer[1]}'"
    # (a re-arm that broke the driver leaves next to none applied; some lost is timing)
    if not (applied_after >= 0.5 * applied_before or applied_after >= 0.2):
        return Check("rearm", FAIL, f"{said}; after it only {applied_after:.0%} of the "
                     f"commands were applied ({applied_before:.0%} before)", figures)
    return Check("rearm", status, f"{said}; commands applied after it", figures)


def qos(driver_pub: Any, driver_sub: Any, compatible: dict[str, tuple[bool, str]]) -> Check:
    """driver_pub/driver_sub: reliability names of the driver's joint_states publisher and
    drive_command subscription; compatible: cell endpoint -> (ok, reason)."""
    figures = {"joint_states publisher": driver_pub, "drive_command subscription": driver_sub,
               **{k: v[1] or "ok" for k, v in compatible.items()}}
    bad = [f"{k}: {v[1]}" for k, v in compatible.items() if not v[0]]
    if bad:
        return Check("QoS", FAIL, "incompatible with the cell: " + "; ".join(bad), figures)
    if driver_sub == "RELIABLE":
        return Check("QoS", FAIL, "drive_command subscribed reliable: one lost sample holds "
                     "back every later command until it is repaired (msg_docs: best effort in "
                     "realtime)", figures)
    return Check("QoS", PASS, "joint_states and drive_command match the cell's endpoints",
                 figures)


# judged from the effort echo, which needs the driver to know which step a command is for
ECHO_CHECKS = ("zero command", "effort echo", "round-trip latency", "stale command", "rearm")


def not_judged_without_steps(checks: list[Check]) -> list[Check]:
    """With stamps that are not k / rate the driver cannot tell which step a command is
    for: the echo's checks then say so instead of failing in its wake."""
    stamp = next((c for c in checks if c.name == "stamp convention"), None)
    if stamp is None or stamp.status != FAIL:
        return checks
    return [Check(c.name, WARN, "not judged: the stamps are not k / rate (the driver cannot "
                  "match a command to its step)", c.figures) if c.name in ECHO_CHECKS
            else c for c in checks]


def verdict(checks: Sequence[Check]) -> str:
    return FAIL if any(c.status == FAIL for c in checks) else PASS
