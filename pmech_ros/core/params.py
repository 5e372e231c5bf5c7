"""The one declaration of every pmech parameter: name, type, default, unit, range.

The same table validates the YAML files in ``config/`` (ROS params format,
``/**: ros__parameters: ...``), declares the nodes' ROS parameters with descriptors, and
documents them; so the file, the nodes and the docs cannot drift apart.

Nested YAML maps are flattened to dotted names (``geometry.l1_left``), which is exactly what
``ros2 run ... --ros-args --params-file`` does with them.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Mapping

import yaml


class ConfigError(ValueError):
    """A configuration value is missing, mistyped or out of range (message names the key)."""


@dataclass(frozen=True)
class Spec:
    """One parameter: ``kind`` is float, int, str, bool, float_array; ``size`` for arrays."""

    name: str
    kind: str
    default: Any
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    size: int | None = None
    choices: tuple[str, ...] | None = None
    positive: bool = False  # strictly > 0 (for lengths, masses, rates)
    runtime: bool = False  # may change while a node runs; all others (geometry, limits,
    # watchdogs, timing) are read-only once a node has started


MODES = ("out-out", "in-in", "out-in", "in-out")
STRATEGIES = ("handover", "main_only", "redundant")

SPECS: tuple[Spec, ...] = (
    # geometry (paper Fig. 1: D left base, C right base; L1 proximal, L2 distal)
    Spec("geometry.base_left", "float_array", [-0.4, 0.0], "m", "drive point D (x, y)", size=2),
    Spec("geometry.base_right", "float_array", [0.4, 0.0], "m", "drive point C (x, y)", size=2),
    Spec("geometry.l1_left", "float", 0.5, "m", "proximal link DB (paper L1)", positive=True),
    Spec("geometry.l2_left", "float", 0.5, "m", "distal link BA (paper L2)", positive=True),
    Spec("geometry.l1_right", "float", 0.5, "m", "proximal link CE (paper L1)", positive=True),
    Spec("geometry.l2_right", "float", 0.5, "m", "distal link EA (paper L2)", positive=True),
    Spec("geometry.q_offset", "float_array", [0.0, 0.0], "rad",
         "drive zero offsets: true q = encoder q + offset", size=2, low=-math.pi, high=math.pi),
    Spec("geometry.laser_mirror", "float_array", [0.0, -0.3], "m",
         "fixed mirror point F of the laser chain AF (x, y)", size=2),
    # dynamics (paper eq. 2)
    Spec("dynamics.mass", "float", 7.0, "kg", "output link mass m at A", positive=True),
    Spec("dynamics.rotor_inertia", "float_array", [0.01, 0.01], "kg m^2",
         "J of each proximal link + rotor about its drive axis (paper gives none)", size=2,
         low=0.0, high=100.0),
    Spec("dynamics.gravity", "float_array", [0.0, 0.0], "m/s^2",
         "gravity in the mechanism plane (0 for a horizontal table)", size=2, low=-100, high=100),
    Spec("dynamics.viscous_friction", "float_array", [0.0, 0.0], "N m s/rad",
         "viscous friction at each main drive", size=2, low=0.0, high=1000.0),
    # control (paper eq. 1, 5)
    Spec("control.working_mode", "str", "out-out", "", "IK branch, left arm first", choices=MODES),
    Spec("control.main_law", "str", "joint", "",
         "main-drive CT: 'joint' (paper eq. 5, error in q) or 'task' (error in x, y, mapped "
         "by K_q^-T; needed with singularity-consistent timing)", choices=("joint", "task")),
    Spec("control.zeta", "float", math.sqrt(2) / 2, "", "damping of the error dynamics",
         low=0.05, high=5.0, runtime=True),
    Spec("control.settling_time_s", "float", 0.05, "s", "transient time t = 3 tau / zeta",
         low=1e-3, high=10.0, runtime=True),
    # drive supervisor (paper §3, handover to the elbow drives B, E)
    Spec("supervisor.strategy", "str", "handover", "", "drive allocation strategy",
         choices=STRATEGIES),
    Spec("supervisor.torque_limit_nm", "float", 60.0, "N m",
         "main drive torque limit (saturation)", positive=True, high=1e4),
    Spec("supervisor.aux_torque_limit_nm", "float", 20.0, "N m",
         "auxiliary drive torque limit (saturation)", positive=True, high=1e4),
    Spec("supervisor.handover_torque_nm", "float", 30.0, "N m",
         "requested |M| above which authority passes to the auxiliary drives", positive=True, runtime=True),
    Spec("supervisor.return_torque_nm", "float", 15.0, "N m",
         "requested |M| below which authority returns to the main drives", positive=True, runtime=True),
    Spec("supervisor.min_dwell_s", "float", 0.02, "s", "minimum time between authority changes",
         low=0.0, high=10.0, runtime=True),
    Spec("supervisor.ramp_s", "float", 0.005, "s", "bumpless transfer blend time",
         low=0.0, high=1.0, runtime=True),
    Spec("supervisor.max_switch_step_nm", "float", 10.0, "N m",
         "largest torque change per step caused by a switch", positive=True, runtime=True),
    Spec("supervisor.aux_min_sigma", "float", 0.05, "",
         "no handover when the auxiliary Jacobian's sigma_min/sigma_max is below this",
         low=0.0, high=1.0, runtime=True),
    Spec("supervisor.main_min_sigma", "float", 0.2, "",
         "no return to the main drives while their sigma_min/sigma_max is below this",
         low=0.0, high=1.0, runtime=True),
    Spec("supervisor.redundant_weights", "float_array", [1.0, 1.0], "",
         "weights of main and auxiliary torques in the redundant allocation", size=2,
         low=1e-6, high=1e6, runtime=True),
    # 50 loop periods at 1 kHz: above the worst state->command latency measured for the
    # 5-process cell on 2 cores (16 ms), so load never trips it; a dead peer is seen in 50 ms
    Spec("supervisor.watchdog_s", "float", 0.05, "s",
         "torque request older than this: safe state", positive=True, high=10.0),
    # trajectory (paper: x = 0, y = 0.7 sin t)
    Spec("trajectory.kind", "str", "sine", "", "reference law", choices=("sine", "path")),
    Spec("trajectory.center", "float_array", [0.0, 0.0], "m", "sine: centre (x, y)", size=2),
    Spec("trajectory.amplitude", "float_array", [0.0, 0.7], "m", "sine: amplitude (x, y)",
         size=2),
    Spec("trajectory.omega", "float", 1.0, "rad/s", "sine: angular frequency", low=0.0,
         high=1e3),
    Spec("trajectory.path", "str", "", "",
         "path: 'M x y; L x y; A cx cy angle; P x y T' (see trajectory.py)"),
    Spec("trajectory.feed_rate", "float", 0.1, "m/s", "path: feed rate on lines and arcs",
         positive=True, high=100.0),
    Spec("trajectory.retime", "bool", False, "",
         "retime so the main drives pass type-II crossings with bounded torque"),
    # simulation / cell timing
    Spec("simulation.rate_hz", "float", 1000.0, "Hz", "loop rate", positive=True, high=1e5),
    Spec("simulation.duration_s", "float", math.pi, "s", "run length", positive=True,
         high=1e6),
    Spec("simulation.substeps", "int", 1, "", "RK4 sub-steps per loop step", low=1, high=1000),
    Spec("simulation.initial_offset", "float_array", [0.0, 0.0], "rad",
         "initial q error of the plant against the reference", size=2, low=-1.0, high=1.0),
    Spec("simulation.timing", "str", "lockstep", "", "cell timing mode",
         choices=("lockstep", "realtime")),
)

SPEC_BY_NAME: dict[str, Spec] = {s.name: s for s in SPECS}


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_value(spec: Spec, value: Any) -> Any:
    """Return ``value`` converted to the spec's type, or raise ConfigError naming the key."""
    key = spec.name

    def fail(why: str) -> ConfigError:
        return ConfigError(f"config key '{key}' = {value!r}: {why}")

    def check_number(v: Any) -> float:
        if not _is_number(v):
            raise fail(f"expected a number, got {type(v).__name__}")
        f = float(v)
        if not math.isfinite(f):
            raise fail("must be finite")
        if spec.positive and f <= 0.0:
            raise fail("must be > 0")
        if spec.low is not None and f < spec.low:
            raise fail(f"must be >= {spec.low}")
        if spec.high is not None and f > spec.high:
            raise fail(f"must be <= {spec.high}")
        return f

    if spec.kind == "float":
        return check_number(value)
    if spec.kind == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            raise fail(f"expected an integer, got {type(value).__name__}")
        return int(check_number(value))
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise fail(f"expected true or false, got {type(value).__name__}")
        return value
    if spec.kind == "str":
        if not isinstance(value, str):
            raise fail(f"expected a string, got {type(value).__name__}")
        if spec.choices is not None and value not in spec.choices:
            raise fail(f"must be one of {', '.join(spec.choices)}")
        return value
    if spec.kind == "float_array":
        if not isinstance(value, (list, tuple)):
            raise fail(f"expected a list of {spec.size} numbers")
        if spec.size is not None and len(value) != spec.size:
            raise fail(f"expected {spec.size} numbers, got {len(value)}")
        return [check_number(v) for v in value]
    raise AssertionError(spec.kind)


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested maps to dotted keys, as ROS 2 does with a params file."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


def resolve(values: Mapping[str, Any]) -> dict[str, Any]:
    """Defaults overlaid with ``values`` (dotted keys), every value checked; cross-key checks."""
    unknown = sorted(set(values) - set(SPEC_BY_NAME))
    if unknown:
        hints = []
        for u in unknown:
            close = difflib.get_close_matches(u, SPEC_BY_NAME, n=1, cutoff=0.8)
            hints.append(f"'{u}'" + (f" (did you mean '{close[0]}'?)" if close else ""))
        raise ConfigError(f"unknown config key {', '.join(hints)}")
    out = {s.name: s.default for s in SPECS}
    for k, v in values.items():
        out[k] = check_value(SPEC_BY_NAME[k], v)
    _cross_checks(out)
    return out


def _cross_checks(p: Mapping[str, Any]) -> None:
    d, c = p["geometry.base_left"], p["geometry.base_right"]
    base = math.dist(d, c)
    if base < 1e-9:
        raise ConfigError(
            f"config keys 'geometry.base_left' = {d} and 'geometry.base_right' = {c}: D == C")
    reach_l = p["geometry.l1_left"] + p["geometry.l2_left"]
    reach_r = p["geometry.l1_right"] + p["geometry.l2_right"]
    if reach_l + reach_r <= base:
        raise ConfigError(
            f"config geometry has no workspace: reach {reach_l:g} m + {reach_r:g} m "
            f"<= base distance |DC| = {base:g} m (keys geometry.l1_*, geometry.l2_*)")
    if p["supervisor.return_torque_nm"] >= p["supervisor.handover_torque_nm"]:
        raise ConfigError(
            "config key 'supervisor.return_torque_nm' = "
            f"{p['supervisor.return_torque_nm']}: must be below "
            f"'supervisor.handover_torque_nm' = {p['supervisor.handover_torque_nm']} (hysteresis)")
    if p["supervisor.handover_torque_nm"] > p["supervisor.torque_limit_nm"]:
        raise ConfigError(
            "config key 'supervisor.handover_torque_nm' = "
            f"{p['supervisor.handover_torque_nm']}: must not exceed "
            f"'supervisor.torque_limit_nm' = {p['supervisor.torque_limit_nm']}")


def load_file(path: str | Path, node: str | None = None) -> dict[str, Any]:
    """Read a ROS params YAML file and return the resolved parameter dict.

    Keys of the ``/**`` section apply to every node; keys under a node's own name are
    overlaid when ``node`` is given.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"config file {path}: {e.strerror}") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"config file {path}: not valid YAML ({e})") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"config file {path}: expected a map with '/**: ros__parameters:'")
    values: dict[str, Any] = {}
    for section in ["/**"] + ([node] if node else []):
        body = doc.get(section)
        if body is None:
            continue
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ConfigError(f"config file {path}: section '{section}' needs 'ros__parameters'")
        values.update(flatten(body["ros__parameters"] or {}))
    if not values and "/**" not in doc:
        raise ConfigError(f"config file {path}: no '/**: ros__parameters:' section")
    try:
        return resolve(values)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def override(params: Mapping[str, Any], **changes: Any) -> dict[str, Any]:
    """A copy of resolved ``params`` with some keys changed (dotted names), re-validated."""
    merged = dict(params)
    merged.update(changes)
    return resolve(merged)

