"""A laser job through the closed loop (offline: `pmech job FILE`): plan the G-code
(core/planner.py), run the loop of core/simulation.py with it as the reference, command the
laser each step, and judge the cut.

The laser, per step: off on rapids and unless the supervisor's authority is one that
follows the path (main, aux, redundant): so within the very step of a FAULT, a stop or a
hold (the interlock). ``M3``: the programmed power. ``M4``: power x the power curve at
(speed / programmed feed) (``job.power_curve``; by default linear: grbl's laser mode), never
below ``job.power_min`` while the beam is on, with the path's planned speed, as grbl scales
by its planner's: the speed measured from the encoders carries their noise (on the
realistic profile it spread the energy per length by +-38 %). The energy per length
deposited is judged on the true speed, so a tracking error shows in it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import simulation as sim
from . import trajectory as traj
from .gcode import Move, Placement
from .kinematics import Array, Geometry
from .params import Params, override
from .planner import JobPlan, distance_to_path, dwells_of, pieces_of
from .supervisor import AUX, FAULT, MAIN, REDUNDANT

FOLLOWING = (MAIN, AUX, REDUNDANT)  # authorities under which the beam may be on
# per step: the program line and the index of the move the reference is on (a dwell's own
# line), and the assist gas (M7 / M8: 1)
COLUMNS = ("t", "x", "y", "speed", "laser_power", "contour_error", "cutting", "blend",
           "line", "move", "assist_gas")


def placement_of(params: Params) -> Placement:
    return Placement(tuple(params.job.origin), float(params.job.rotation))  # type: ignore[arg-type]


# the feed-forward torque a plan may ask of the main drives, as a fraction of the handover
# threshold: the rest is the feedback's (and a job then needs no handover off type II)
TORQUE_SHARE = 0.7


def plan(params: Params, moves: list[Move]) -> JobPlan:
    """The job's timing, with its acceleration limit lowered until the main drives' torque
    along it stays within ``TORQUE_SHARE`` of the handover threshold (away from type-II
    positions, where the auxiliary drives carry the path)."""
    j = params.job
    pieces = pieces_of(moves, float(j.path_tolerance_m), float(j.rapid_feed_m_s))
    dwells = dwells_of(moves, pieces)
    accel = float(j.max_accel_m_s2)
    budget = TORQUE_SHARE * float(params.supervisor.handover_torque_nm)
    jerk = float(j.max_jerk_m_s3) or math.inf
    limit = float(j.max_accel_m_s2)
    for attempt in range(12):
        job_plan = JobPlan(pieces, accel, float(j.max_accel_step_m_s2), max_jerk=jerk,
                           dwells=dwells)
        if attempt == 0:
            check_reach(params, job_plan)  # the geometry does not change with the timing
        if math.isfinite(jerk):
            # the averaged profile (the jerk limit) keeps each part of the acceleration
            # within its limit, not always their sum: checked, and the plan slowed if not
            over = path_accel_peak(job_plan) / limit
            if over > 1.0 + 1e-9:
                accel *= 0.97 / over
                continue
        peak = peak_torque(params, job_plan)
        if peak <= budget:
            return job_plan
        accel *= 0.95 * budget / peak  # torque ~ acceleration at a job's speeds
    return job_plan


def path_accel_peak(job_plan: JobPlan, dt: float = 2e-4) -> float:
    """The largest acceleration of the planned point (tangential and normal), sampled every
    ``dt`` (instantaneous, not the loop's period mean)."""
    hold, job_plan.hold_s = job_plan.hold_s, 0.0
    try:
        return max_accel(job_plan, dt)
    finally:
        job_plan.hold_s = hold


def check_reach(params: Params, job_plan: JobPlan) -> None:
    """Every point of the plan reachable in the working mode and clear of type I; else a
    PlanError naming the G-code line (the planner's pieces keep it)."""
    from . import kinematics as kin
    from .planner import PlanError
    geom = Geometry.from_params(params)
    mode = str(params.control.working_mode)
    s = np.linspace(0.0, float(job_plan.s[-1]), max(2, int(job_plan.s[-1] / 2e-4)))
    pts = []
    for x in s:
        piece, local = job_plan.piece_at(float(x))
        pts.append(piece.at(min(local, piece.length))[0])
    x = np.array(pts)
    q = kin.ik(geom, x, mode, strict=False)
    bad = ~np.all(np.isfinite(q), -1)
    if not bad.any():
        type1 = np.min(np.abs(kin.type1_measure(geom, q, x)), -1)
        bad = type1 < 1e-3
        why = "type-I singular there (an arm stretched or folded)"
    else:
        why = "outside the workspace"
    if bad.any():
        i = int(np.argmax(bad))
        piece, _ = job_plan.piece_at(float(s[i]))
        raise PlanError(f"{piece.where}: point ({x[i, 0]:.6g}, {x[i, 1]:.6g}) m is {why} "
                        f"(working mode {mode}; job.origin and job.rotation place the program)")


def peak_torque(params: Params, job_plan: JobPlan, rate_hz: float = 1000.0) -> float:
    """The largest main-drive feed-forward torque along the plan, where |type II| > 0.2."""
    from . import dynamics as dyn
    from . import kinematics as kin
    geom = Geometry.from_params(params)
    mode = str(params.control.working_mode)
    t = np.arange(0.0, float(job_plan.duration or 0.0), 1.0 / rate_hz)
    x, v, a = job_plan.sample(t)
    maps = dyn.joint_maps(geom, mode, x, v)
    clear = np.abs(kin.type2_measure(geom, maps.q, x)) > 0.2
    q_ddot = (maps.k_q @ a[..., None])[..., 0] + maps.c_q
    torque = dyn.main_torque(geom, dyn.Inertia.from_params(params), maps.q, maps.q_dot,
                             q_ddot, x, a)
    return float(np.max(np.abs(torque[clear]))) if clear.any() else 0.0


@dataclass(frozen=True)
class PowerCurve:
    """M4's power against speed (``job.power_curve``, ``job.power_min``): the programmed
    power times the curve at speed / feed, linear between its points and (0, 0), held past
    the last; never below the laser's minimum while the beam is on. The default, [1, 1]
    and no minimum, is grbl's laser mode: power in proportion to speed, up to the feed."""

    speeds: tuple[float, ...] = (1.0,)
    powers: tuple[float, ...] = (1.0,)
    minimum: float = 0.0

    @classmethod
    def from_params(cls, params: Params) -> PowerCurve:
        c = tuple(float(v) for v in params.job.power_curve)
        return cls(c[0::2], c[1::2], float(params.job.power_min))

    def __call__(self, ratio: float) -> float:
        return float(np.interp(ratio, (0.0, *self.speeds), (0.0, *self.powers)))


LINEAR = PowerCurve()


def laser_power(mode: str, power: float, feed: float, speed: float, authority: str,
                curve: PowerCurve = LINEAR) -> float:
    """The laser command (0..1) of one step (see the module docstring)."""
    if mode == "off" or authority not in FOLLOWING:
        return 0.0
    if mode == "constant":
        return power
    if feed <= 0 or power <= 0:
        return 0.0
    return max(power * curve(speed / feed), curve.minimum)


@dataclass
class JobRun:
    summary: dict[str, Any]
    series: Array  # COLUMNS per step
    loop_series: Array  # simulation.COLUMNS per step


GCODE = (".nc", ".gcode", ".ngc", ".gc", ".tap", ".cnc")  # as CAM posts name them


def load_moves(params: Params, path: str) -> list[Move]:
    """A G-code or DXF job file's moves, placed by job.origin / job.rotation."""
    from pathlib import Path

    from . import dxf
    from .gcode import parse
    from .planner import PlanError
    file = Path(path)
    suffix = file.suffix.lower()
    if suffix not in (*GCODE, ".dxf"):
        raise PlanError(f"{file}: expected a G-code ({', '.join(GCODE)}) or a .dxf file")
    if not file.is_file():
        raise PlanError(f"{file}: No such file")
    if suffix == ".dxf":
        moves = dxf.read(file, params, placement_of(params))
    else:
        moves = parse(file.read_text(), str(file), float(params.job.s_max),
                      placement_of(params), work_offsets=tuple(params.job.work_offsets),
                      ignore_z=bool(params.job.ignore_z), kerf_m=float(params.job.kerf_m))
    return pierced(moves, float(params.job.pierce_s), float(params.job.pierce_power))


def pierced(moves: list[Move], pierce_s: float, power: float) -> list[Move]:
    """A pierce before each contour (``job.pierce_s``, ``job.pierce_power``): where a cut
    begins after a rapid, a laser-off move or the program's start, a dwell at rest with the
    beam at the pierce power (0: the cut's own power), M3 (constant: M4's power would follow
    the speed, none at rest). A contour the program pierces itself (a G4 dwell with the beam
    on just before it, as CAM posts write) gets none added. 0 s: the program as written."""
    if pierce_s <= 0:
        return moves
    out: list[Move] = []
    before: Move | None = None
    for m in moves:
        cuts = m.kind in ("line", "arc") and m.laser != "off"
        opens = before is None or before.laser == "off" or before.kind == "rapid"
        pierced_here = before is not None and before.kind == "dwell" and before.laser != "off"
        if cuts and opens and not pierced_here:
            out.append(Move("dwell", m.start, m.start, None, "constant", power or m.power,
                            m.line, where=f"{m.origin} (pierce, job.pierce_s)",
                            dwell_s=pierce_s, gas=m.gas))
        out.append(m)
        before = m
    return out


def job_law(params: Params) -> traj.Law:
    """trajectory.kind job: the planned job file as the reference law, held at its end for
    job.settle_s, fed with each period's mean acceleration (what every node of the cell
    builds alike, so a lockstep cell runs the offline job to the bit)."""
    from . import dxf, gcode
    from .planner import PlanError
    try:
        job_plan = plan(params, load_moves(params, str(params.trajectory.job_file)))
    except (gcode.GcodeError, dxf.DxfError, PlanError) as e:
        raise traj.PathError(f"trajectory.job_file: {e}") from None
    return settled(params, job_plan)


def settled(params: Params, job_plan: JobPlan) -> _Settled:
    """The plan as the loop's reference law: fed each period's mean acceleration, held at
    its end for job.settle_s (offline and in every node of the cell alike)."""
    job_plan.hold_s = params.dt
    return _Settled(job_plan, float(params.job.settle_s), PowerCurve.from_params(params))


def run(params: Params, moves: list[Move]) -> JobRun:
    """Plan and run the job offline; summary.json's keys and the per-step series (built as
    a cell's are, from the loop's series: `series_of_run`)."""
    job_plan = plan(params, moves)
    law = settled(params, job_plan)
    p = override(params, **{"trajectory.kind": "path",
                            "simulation.duration_s": float(law.duration or 0.0)})
    speeds: list[float] = []
    base, loop_series = sim.simulate(p, on_sample=lambda k, js: speeds.append(
        math.hypot(*js.x_dot)), law=law)
    series = series_of_run(params, moves, job_plan, loop_series, np.array(speeds))
    summary = base | quality(params, moves, job_plan, series, params.dt)
    summary["faults"] = [e for e in base["events"] if e["to"] == FAULT]
    return JobRun(summary, series, loop_series)


class _Settled:
    """The job plan, held at its end for ``settle`` s (the loop's last transient)."""

    def __init__(self, plan_: JobPlan, settle: float, curve: PowerCurve = LINEAR):
        self.plan = plan_
        self.curve = curve
        self.duration: float | None = float(plan_.duration or 0.0) + settle

    def sample1(self, t: float) -> tuple[Any, Any, Any]:
        return self.plan.sample1(t)

    def sample(self, t: Any) -> tuple[Array, Array, Array]:
        return self.plan.sample(t)

    def laser(self, t: float, authority: str) -> float:
        """The beam's power at time t under ``authority`` (the rule of laser_power, with the
        planned speed): what the supervisor publishes on ``laser`` each step."""
        tk = min(t, float(self.plan.duration or 0.0))
        mode, power, feed = self.plan.laser_at(tk)
        return laser_power(mode, power, feed, math.hypot(*self.plan.sample1(tk)[1]), authority,
                           self.curve)


def series_of_run(params: Params, moves: list[Move], job_plan: JobPlan, loop_series: Array,
                  speed: Array) -> Array:
    """The job's per-step ``COLUMNS`` from a run's recorded loop series (simulation.COLUMNS:
    a cell's bag, `pmech run`) and the point's speed per step: the laser by the same rule,
    from the plan and the recorded authority."""
    from .simulation import AUTHORITY_CODE, COLUMNS as LOOP
    col = {n: loop_series[:, i] for i, n in enumerate(LOOP)}
    names = {code: name for name, code in AUTHORITY_CODE.items()}
    t, x, y = col["t"], col["x"], col["y"]
    rows = []
    end = float(job_plan.duration or 0.0)
    law = _Settled(job_plan, 0.0, PowerCurve.from_params(params))
    for k in range(len(t)):
        tk = min(float(t[k]), end)
        mode, _, _ = job_plan.laser_at(tk)
        power = law.laser(tk, names[int(round(col["authority"][k]))])
        piece, _ = job_plan.piece_at(job_plan.state(tk)[0])
        dwell = job_plan.dwell_at(tk)
        line, move, gas = (dwell.line, dwell.index, dwell.gas) if dwell else \
            (piece.line, piece.index, piece.gas)
        rows.append([t[k], x[k], y[k], speed[k], power, 0.0, 1.0 if mode != "off" else 0.0,
                     1.0 if piece.blend else 0.0, line, move, 1.0 if gas else 0.0])
    out = np.array(rows)
    cut = out[:, 6] > 0
    out[:, 5] = np.where(cut, distance_to_path(moves, out[:, 1:3]), 0.0)
    return out


def programmed_time(moves: list[Move], rapid_feed: float) -> float:
    """The time at the programmed feeds, no acceleration, with the dwells (what a CAM tool
    estimates)."""
    return float(sum(m.length_m / (m.feed_m_s or rapid_feed) + m.dwell_s for m in moves))


def quality(params: Params, moves: list[Move], job_plan: JobPlan, series: Array,
            dt: float) -> dict[str, Any]:
    """The cut's figures: contour error, cycle time, energy per length and its spread."""
    t, speed, power, contour, cutting, blend = (series[:, i] for i in (0, 3, 4, 5, 6, 7))
    on = power > 0
    cut = (cutting > 0) & on
    err = contour[cut]
    # energy per length where the beam cuts outside blends and starts/stops (speed above a
    # tenth of the feed): what M4 holds constant
    at = [job_plan.laser_at(min(x, float(job_plan.duration or 0))) for x in t]
    feed = np.array([a[2] for a in at])
    steady = cut & (blend == 0) & (speed > 0.1 * feed)
    # judged where M4 cuts (it holds the energy per length); a job of M3 alone: there (its
    # spread is the speed's, said as such)
    dynamic = np.array([a[0] == "dynamic" for a in at], dtype=bool)
    if (steady & dynamic).any():
        steady &= dynamic
    # no steady cut (nothing cut, or the power 0): no energy per length to judge (null)
    epl = power[steady] / speed[steady]
    spread = float((epl.max() - epl.min()) / (2 * epl.mean())) \
        if steady.any() and epl.mean() > 0 else None
    worst = None
    if err.size:
        k = int(np.flatnonzero(cut)[np.argmax(err)])
        worst = {"line": int(series[k, 8]), "move": int(series[k, 9]),
                 "x": float(series[k, 1]), "y": float(series[k, 2]), "t": float(t[k])}
    modes = {a[0] for a, judged in zip(at, steady, strict=True) if judged}
    kerf = kerf_offset(moves, series, cut & (blend == 0))
    return {
        "contour_error_max_m": float(err.max()) if err.size else 0.0,
        "contour_error_max_at": worst,
        "contour_error_rms_m": float(math.sqrt(np.mean(err ** 2))) if err.size else 0.0,
        "cycle_time_s": float(job_plan.duration or 0.0),
        "programmed_time_s": programmed_time(moves, float(params.job.rapid_feed_m_s)),
        "energy_per_length_spread": spread,
        # where the spread was judged: M4 holds the energy per length; M3 (constant) the
        # power, so its energy per length follows the speed
        "energy_per_length_modes": sorted(modes),
        "laser_on_fraction": float(np.mean(on)),
        "dwell_time_s": float(sum(m.dwell_s for m in moves)),
        **kerf,
        "assist_gas_on_s": float(np.sum(series[:, 10]) * dt),
        "path_length_m": float(sum(m.length_m for m in moves if m.kind != "rapid")),
        "max_path_accel_m_s2": max_accel(job_plan, dt),
    }


def kerf_offset(moves: list[Move], series: Array, cut: Array) -> dict[str, Any]:
    """Where kerf compensation is on (G41 / G42): the median distance of the beam from the
    programmed contour while it cuts the offset moves (not the entry move, not the corners'
    arcs), against half the kerf programmed. Nothing without compensation."""
    offsets = {m.comp_r for m in moves if m.comp}
    if not offsets:
        return {}
    along = [i for i, m in enumerate(moves) if m.comp and not m.kerf_corner and i > 0
             and moves[i - 1].comp == m.comp]
    contour = [m.programmed for m in moves if m.comp and m.programmed is not None]
    sel = np.asarray(cut, dtype=bool) & np.isin(series[:, 9], along)
    measured = float(np.median(distance_to_path(contour, series[sel, 1:3]))) \
        if sel.any() else None
    return {"kerf_offset_m": measured, "kerf_offset_programmed_m": max(offsets)}


def max_accel(job_plan: JobPlan, dt: float) -> float:
    """The largest acceleration of the planned reference (sampled at the loop's period)."""
    t = np.arange(0.0, float(job_plan.duration or 0.0), dt)
    _, _, a = job_plan.sample(t)
    return float(np.max(np.linalg.norm(a, axis=1))) if len(t) else 0.0
