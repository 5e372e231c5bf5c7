"""An excitation trajectory for identification (`pmech excite`): a three-harmonic Fourier
path per axis (trajectory.kind fourier) whose identification regressor is well conditioned,
within the drives' torque and a speed limit, inside the workspace and away from both kinds of
singular position, so the main drives alone run it (no handover needed).

The regressor is the one `identification` fits, evaluated on the reference itself (noise
free): its columns scaled to unit norm, the condition number is what noise is amplified by.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import dynamics as dyn
from . import kinematics as kin
from .identification import regressor
from .kinematics import Array, Geometry
from .params import Params, override
from .trajectory import FourierLaw

SAMPLES = 120  # per period: 40 per period of the third harmonic
# a parameter's torque is judged against this much (config values below these are
# treated as these): the excitation must make each one's share visible
FLOORS = np.array([0.1, 1e-3, 1e-3, 0.01, 0.01, 0.05, 0.05])


@dataclass(frozen=True)
class Limits:
    """What the design must respect (fractions of the config's limits)."""

    torque_fraction: float = 0.6  # of supervisor.torque_limit_nm: room for the feedback
    speed_m_s: float = 1.5
    singular_margin: float = 0.3  # |sin| of the link angles that mark type I and type II
    period_s: float = 2.0


def regular_centre(geom: Geometry, mode: str, margin: float) -> tuple[float, float]:
    """The reachable point above the bases' line farthest from both kinds of singular
    position (the largest smaller one of |type-I| and |type-II| measures), on a grid."""
    reach = float(max(geom.l1 + geom.l2))
    gx, gy = np.meshgrid(np.linspace(geom.bases[:, 0].min() - reach,
                                     geom.bases[:, 0].max() + reach, 81),
                         np.linspace(geom.bases[:, 1].max() + 0.05 * reach,
                                     geom.bases[:, 1].max() + reach, 81))
    x = np.stack([gx.ravel(), gy.ravel()], -1)
    with np.errstate(all="ignore"):
        q = kin.ik(geom, x, mode, strict=False)
        score = np.minimum(np.abs(kin.type2_measure(geom, q, x)),
                           np.min(np.abs(kin.type1_measure(geom, q, x)), -1))
    score = np.where(np.isfinite(score), score, -1.0)
    if score.max() < margin:
        raise ValueError(f"no point of mode {mode} is {margin:g} clear of singular positions")
    best = int(np.argmax(score))
    return float(x[best, 0]), float(x[best, 1])


def evaluate(params: Params, law: FourierLaw, limits: Limits) -> dict[str, Any]:
    """The design's figures over one period: condition number (inf if infeasible), peak
    torque, speed, and the smallest distances to singular positions."""
    geom = Geometry.from_params(params)
    mode = str(params.control.working_mode)
    t = np.linspace(0.0, 2 * math.pi / law.omega, SAMPLES, endpoint=False)
    x, v, a = law.sample(t)
    with np.errstate(all="ignore"):
        q = kin.ik(geom, x, mode, strict=False)
    if not np.all(np.isfinite(q)) or np.any(x[:, 1] <= geom.bases[:, 1].max()):
        return {"condition_number": math.inf, "feasible": False, "why": "leaves the workspace"}
    type2 = float(np.min(np.abs(kin.type2_measure(geom, q, x))))
    type1 = float(np.min(np.abs(kin.type1_measure(geom, q, x))))
    maps = dyn.joint_maps(geom, mode, x, v)
    q_ddot = (maps.k_q @ a[..., None])[..., 0] + maps.c_q
    inertia = dyn.Inertia.from_params(params)
    torque = dyn.main_torque(geom, inertia, q, maps.q_dot, q_ddot, x, a)
    peak = float(np.max(np.abs(torque)))
    speed = float(np.max(np.linalg.norm(v, axis=-1)))
    y, _ = regressor(params, x, v, a, maps.q_dot, q_ddot, torque, np.zeros_like(torque))
    cols = y.reshape(-1, y.shape[-1])
    norms = np.linalg.norm(cols, axis=0)
    sv = np.linalg.svd(cols / np.where(norms > 0, norms, 1.0), compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    # each parameter's own torque (its column times its size): the smallest singular value
    # is the weakest combination's RMS force, what noise must stay below
    theta = np.maximum(np.array([inertia.mass, *inertia.rotor_inertia, *inertia.friction,
                                 *inertia.coulomb]), FLOORS)
    weakest = float(np.linalg.svd(cols * theta, compute_uv=False)[-1] / math.sqrt(len(cols)))
    limit = limits.torque_fraction * float(params.supervisor.torque_limit_nm)
    why = ("torque" if peak > limit else "speed" if speed > limits.speed_m_s else
           "singular" if min(type1, type2) < limits.singular_margin else "")
    return {"condition_number": cond, "weakest_force_n": weakest, "feasible": not why,
            "why": why or "ok",
            "peak_torque_nm": peak, "speed_max_m_s": speed, "min_type1_measure": type1,
            "min_type2_measure": type2}


def design(params: Params, limits: Limits = Limits(), seed: int = 0, starts: int = 3
           ) -> tuple[FourierLaw, dict[str, Any]]:
    """The best-conditioned feasible Fourier law found from ``starts`` seeded starts."""
    from scipy.optimize import minimize  # imported only where used

    mode = str(params.control.working_mode)
    geom = Geometry.from_params(params)
    centre = regular_centre(geom, mode, limits.singular_margin)
    omega = 2 * math.pi / limits.period_s
    rng = np.random.default_rng(seed)

    def law_of(c: Array) -> FourierLaw:
        return FourierLaw(centre, (tuple(c[:6]), tuple(c[6:])), omega)

    def cost(c: Array) -> float:
        e = evaluate(params, law_of(c), limits)
        if not e["feasible"]:
            # infeasible: push back towards the limits (a smooth-ish penalty), never chosen
            over = 0.0
            if "peak_torque_nm" in e:
                lim = limits.torque_fraction * float(params.supervisor.torque_limit_nm)
                over = (max(0.0, e["peak_torque_nm"] / lim - 1.0)
                        + max(0.0, e["speed_max_m_s"] / limits.speed_m_s - 1.0)
                        + max(0.0, limits.singular_margin - min(e["min_type1_measure"],
                                                                e["min_type2_measure"])))
                return 1e6 * (1.0 + over)
            return 1e9
        # well conditioned and strong: the weakest combination's force, per condition
        return math.log(e["condition_number"]) - math.log(max(e["weakest_force_n"], 1e-12))

    best: tuple[float, Array] | None = None
    for _ in range(starts):
        c0 = rng.normal(0.0, 0.01, 12)
        r = minimize(cost, c0, method="Nelder-Mead",
                     options={"maxfev": 600, "xatol": 1e-5, "fatol": 1e-4})
        if best is None or r.fun < best[0]:
            best = (float(r.fun), r.x)
    assert best is not None
    law = law_of(best[1])
    figures = evaluate(params, law, limits)
    if not figures["feasible"]:
        raise ValueError(f"no feasible excitation found ({figures['why']}): relax the limits")
    figures["centre"] = list(centre)
    figures["period_s"] = limits.period_s
    return law, figures


def overlay_yaml(law: FourierLaw, duration_s: float, figures: dict[str, Any]) -> str:
    """A params overlay that runs the excitation (main drives only: it avoids type II)."""
    def arr(v: tuple[float, ...]) -> str:
        return "[" + ", ".join(f"{c:.6g}" for c in v) + "]"
    return "\n".join([
        "# pmech excite: an identification trajectory (run it, then `pmech identify` its bag)",
        f"# condition number {figures['condition_number']:.3g}, peak torque "
        f"{figures['peak_torque_nm']:.3g} N m, speed up to {figures['speed_max_m_s']:.3g} m/s",
        "/**:", "  ros__parameters:", "    trajectory:", "      kind: fourier",
        f"      center: [{law.center[0]:.6g}, {law.center[1]:.6g}]",
        f"      omega: {law.omega:.9g}",
        f"      fourier_x: {arr(law.coefficients[0])}",
        f"      fourier_y: {arr(law.coefficients[1])}",
        "    supervisor:", "      strategy: main_only",
        "    simulation:", f"      duration_s: {duration_s:g}", ""])


def run_params(params: Params, law: FourierLaw, duration_s: float) -> Params:
    """``params`` running the excitation (what the overlay gives)."""
    return override(params, **{
        "trajectory.kind": "fourier", "trajectory.center": list(law.center),
        "trajectory.omega": law.omega, "trajectory.fourier_x": list(law.coefficients[0]),
        "trajectory.fourier_y": list(law.coefficients[1]), "supervisor.strategy": "main_only",
        "simulation.duration_s": duration_s})
