"""The closed loop offline: trajectory -> controller -> supervisor -> plant, at a fixed rate.

The ROS cell runs exactly these objects, one call per message; ``summarize`` is shared by
``pmech simulate`` and ``pmech run`` (which feeds it from the recorded bag), so both print the
same ``summary.json`` keys.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from . import cell
from . import trajectory as traj
from .cell import StopRecord
from .control import Controller, Reference, Requests, gains, measured_from_joints
from .kinematics import Array, Geometry
from .params import Params
from .plant import JointSample, Plant, initial_state
from .scalar import Model
from .supervisor import AUX, FAULT, HOLD, MAIN, REDUNDANT, STOP, Command, Supervisor

AUTHORITY_CODE = {MAIN: 0, AUX: 1, REDUNDANT: 2, FAULT: 3, STOP: 4, HOLD: 5}

COLUMNS = ("t", "x_ref", "y_ref", "x", "y", "q1_ref", "q2_ref", "q1", "q2", "phi1_ref",
           "phi2_ref", "phi1", "phi2", "m1_req", "m2_req", "m1_aux_req", "m2_aux_req", "m1",
           "m2", "m1_aux", "m2_aux", "authority", "blend", "det_a", "det_a_aux",
           "tracking_error")


def steps_for(params: Params, law: traj.Law) -> tuple[int, float]:
    """Number of loop steps and dt: the configured duration (or the law's own, if shorter)."""
    rate = float(params.simulation.rate_hz)
    duration = float(params.simulation.duration_s)
    if law.duration is not None and law.duration > 0:
        duration = min(duration, law.duration) if params.trajectory.kind == "sine" \
            else law.duration
    return int(round(duration * rate)), 1.0 / rate


class Loop:
    """The four stages as step objects, wired like the ROS cell (used offline and in tests)."""

    def __init__(self, params: Params, law: traj.Law | None = None):
        self.params = params
        self.geom = Geometry.from_params(params)
        self.mode = str(params.control.working_mode)
        self.law = traj.from_params(params) if law is None else law
        self.n_steps, self.dt = steps_for(params, self.law)
        self.path_report = traj.check_path(self.geom, self.mode, self.law, self.n_steps * self.dt,
                                           float(params.simulation.rate_hz))
        self.model = Model(params)
        self.controller = Controller(params)
        self.supervisor = Supervisor(params)
        ref0 = self.reference(0)
        x0, v0 = initial_state(params, ref0.x, ref0.x_dot)
        self.plant = Plant(params, x0, v0)
        self.previous_x = ref0.x  # as the controller node starts: from the first reference

    def reference(self, k: int) -> Reference:
        return traj.reference(self.model, self.law, k * self.dt)

    def control(self, ref: Reference, js: JointSample) -> tuple[Requests, Command]:
        meas = measured_from_joints(self.model, js.t, js.q, js.q_dot, js.phi, js.phi_dot,
                                    self.previous_x, (*js.effort_main, *js.effort_aux),
                                    self.controller.fusion)
        self.previous_x = meas.x
        req = self.controller.step(ref, meas, self.ahead_of(ref))
        return req, self.supervisor.step(req, meas)

    def ahead_of(self, ref: Reference) -> Reference | None:
        """The reference supervisor.handover_lead_s after ``ref`` (None: no look-ahead)."""
        lead = self.controller.lead_steps
        j = round(ref.t / self.dt) + lead
        if lead == 0 or j > self.n_steps:  # as the cell: none past the last step
            return None
        return self.reference(j)


def row(ref: Reference, js: JointSample, req: Requests, cmd: Command, model: Model
        ) -> list[float]:
    x, y = js.x
    return [js.t, *ref.x, x, y, *ref.q, *js.q, *ref.phi, *js.phi, *req.main, *req.aux,
            *cmd.main, *cmd.aux, AUTHORITY_CODE[cmd.authority], cmd.blend, model.det_a(x, y),
            model.det_a_aux(x, y), math.hypot(x - ref.x[0], y - ref.x[1])]


def simulate(params: Params, progress: Callable[[int, int], None] | None = None,
             on_sample: Callable[[int, JointSample], None] | None = None,
             law: traj.Law | None = None) -> tuple[dict[str, Any], Array]:
    """Run the loop; return (summary, time series with ``COLUMNS``). ``on_sample(k, js)``
    sees each step's joint states as the plant node would publish them; ``law`` replaces
    the configured reference law."""
    loop = Loop(params, law)
    rows = []
    for k in range(loop.n_steps + 1):
        ref = loop.reference(k)
        js = loop.plant.measure()  # the encoders; js.x is the true point
        if on_sample is not None:
            on_sample(k, js)
        req, cmd = loop.control(ref, js)
        rows.append(row(ref, js, req, cmd, loop.model))
        if k < loop.n_steps:
            loop.plant.step(cmd.main, cmd.aux, loop.dt)
        if progress is not None:
            progress(k, loop.n_steps)
    series = np.array(rows)
    summary = summarize(params, series, loop.path_report["singular_crossings"])
    summary["events"] = [e.as_dict() for e in loop.supervisor.events]
    if loop.controller.fusion is not None:
        summary["encoder_sets"] = loop.controller.agreement.as_dict()
    return summary, series


def handover_intervals(t: Array, authority: Array) -> list[dict[str, float | None]]:
    """Intervals in which the auxiliary drives held authority (from the authority column)."""
    out = []
    t = np.round(t, 9)  # k * dt: 1.003, not 1.0030000000000001, in summary.json
    on = authority == AUTHORITY_CODE[AUX]
    edges = np.flatnonzero(np.diff(on.astype(int)))
    start = 0.0 if on.size and on[0] else None
    for i in edges:
        if on[i + 1]:
            start = float(t[i + 1])
        else:
            out.append({"t_on": start, "t_off": float(t[i + 1])})
            start = None
    if start is not None:
        out.append({"t_on": start, "t_off": float(t[-1])})
    return out


def summarize(params: Params, series: Array, crossings: list[dict[str, Any]]
              ) -> dict[str, Any]:
    """The summary.json of a run (simulate or cell): the same keys, computed the same way."""
    c = {name: series[:, i] for i, name in enumerate(COLUMNS)}
    err = c["tracking_error"]
    g0, g1 = gains(params.control.zeta, params.control.settling_time_s)
    main = np.abs(np.stack([c["m1"], c["m2"]], -1))
    aux = np.abs(np.stack([c["m1_aux"], c["m2_aux"]], -1))
    req = np.abs(np.stack([c["m1_req"], c["m2_req"]], -1))
    return {
        "working_mode": params.control.working_mode,
        "strategy": params.supervisor.strategy,
        "rate_hz": float(params.simulation.rate_hz),
        "duration_s": float(c["t"][-1]),
        "steps": int(len(c["t"]) - 1),
        "torque_limit_nm": float(params.supervisor.torque_limit_nm),
        "aux_torque_limit_nm": float(params.supervisor.aux_torque_limit_nm),
        "gamma0": g0,
        "gamma1": g1,
        "rotor_inertia_kgm2": list(params.dynamics.rotor_inertia),
        "retimed": bool(params.trajectory.retime),
        "main_law": params.control.main_law,
        "max_tracking_error_m": float(np.max(err)),
        "rms_tracking_error_m": float(math.sqrt(np.mean(err ** 2))),
        "peak_main_torque_nm": main.max(0).tolist(),
        "peak_aux_torque_nm": aux.max(0).tolist(),
        "peak_requested_main_torque_nm": req.max(0).tolist(),
        "handovers": handover_intervals(c["t"], c["authority"]),
        "singular_crossings": crossings,
        # loss of control never reads as a normal result (the cell adds its stops and FAULTs)
        "result": result_of(float(np.max(err)), float(params.supervisor.following_error_m)),
        # the cell's controlled stop, if one happened (`pmech run` fills it: stop_summary)
        "stop": None,
    }


def stop_summary(stops: list[StopRecord]) -> dict[str, Any] | None:
    """summary.json's ``stop``: the first stop that carried the mechanism (the supervisor's
    joint brake, the drives' own, the controller's path stop), typed (core/cell.py)."""
    carried = [s for s in stops if s.carried] or stops
    return carried[0].as_dict() if carried else None


def first_cause(stops: list[StopRecord]) -> StopRecord | None:
    """The lost-control stop that caused the others, for summary.json's result: the first
    one by loop step, except the supervisor's brake that only followed the controller's
    following error (both name the same step when the request carries the flag). A stop of
    the deadline monitor comes before the following error its braking causes."""
    lost = [s for s in stops if s.lost_control]
    return min(lost, key=lambda s: (s.node == "supervisor_node" and
                                    s.cause == cell.FOLLOWING_ERROR, s.step), default=None)


def stopped(cause: StopRecord) -> str:
    """summary.json's result after a lost-control stop."""
    return f"stopped: {cause.node}: {cause.reason}"


def result_of(max_error_m: float, window_m: float) -> str:
    """"ok", or why the run lost control (the following-error window's rule)."""
    if not max_error_m <= window_m:
        return (f"lost control: tracking error {max_error_m * 1e3:.3g} mm > following-error "
                f"window {window_m * 1e3:.3g} mm")
    return "ok"


def write_csv(path: str, series: Array) -> None:
    np.savetxt(path, series, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.12g")
