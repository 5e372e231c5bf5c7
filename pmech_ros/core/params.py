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
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, TypeVar

import yaml


class ConfigError(ValueError):
    """A configuration value is missing, mistyped or out of range (message names the key)."""


@dataclass(frozen=True)
class Spec:
    """One parameter: ``kind`` is float, int, str, bool, float_array, cpus (a CPU list, kept
    as taskset's text); ``size`` for arrays."""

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


def _spec(kind: str, default: Any, unit: str, description: str, **kw: Any) -> Any:
    """A typed parameter field: its default, and its Spec (less the name) as metadata."""
    return field(default=default, metadata={"spec": (kind, default, unit, description, kw)})


# -- the one declaration: sections of typed, frozen fields (paper Fig. 1: D left base, C right
# base; L1 proximal, L2 distal) ----------------------------------------------------------------


@dataclass(frozen=True)
class GeometryParams:
    """``geometry.*``"""

    base_left: tuple[float, float] = _spec(
        "float_array", (-0.4, 0.0), "m", "drive point D (x, y)", size=2
    )
    base_right: tuple[float, float] = _spec(
        "float_array", (0.4, 0.0), "m", "drive point C (x, y)", size=2
    )
    l1_left: float = _spec("float", 0.5, "m", "proximal link DB (paper L1)", positive=True)
    l2_left: float = _spec("float", 0.5, "m", "distal link BA (paper L2)", positive=True)
    l1_right: float = _spec("float", 0.5, "m", "proximal link CE (paper L1)", positive=True)
    l2_right: float = _spec("float", 0.5, "m", "distal link EA (paper L2)", positive=True)
    q_offset: tuple[float, float] = _spec(
        "float_array",
        (0.0, 0.0),
        "rad",
        "drive zero offsets: true q = encoder q + offset",
        size=2,
        low=-math.pi,
        high=math.pi,
    )
    laser_mirror: tuple[float, float] = _spec(
        "float_array", (0.0, -0.3), "m", "fixed mirror point F of the laser chain AF (x, y)", size=2
    )


@dataclass(frozen=True)
class DynamicsParams:
    """``dynamics.*``"""

    # dynamics (paper eq. 2)
    mass: float = _spec("float", 7.0, "kg", "output link mass m at A", positive=True)
    rotor_inertia: tuple[float, float] = _spec(
        "float_array",
        (0.01, 0.01),
        "kg m^2",
        "J of each proximal link + rotor about its drive axis (paper gives none)",
        size=2,
        low=0.0,
        high=100.0,
    )
    gravity: tuple[float, float] = _spec(
        "float_array",
        (0.0, 0.0),
        "m/s^2",
        "gravity in the mechanism plane (0 for a horizontal table)",
        size=2,
        low=-100,
        high=100,
    )
    viscous_friction: tuple[float, float] = _spec(
        "float_array",
        (0.0, 0.0),
        "N m s/rad",
        "viscous friction at each main drive",
        size=2,
        low=0.0,
        high=1000.0,
    )
    coulomb_friction: tuple[float, float] = _spec(
        "float_array", (0.0, 0.0), "N m", "Coulomb friction at each main drive, F tanh(q_dot / "
        "1e-3 rad/s) (smooth, so RK4 keeps its order)", size=2, low=0.0, high=1000.0)


@dataclass(frozen=True)
class ControlParams:
    """``control.*``"""

    # control (paper eq. 1, 5)
    working_mode: str = _spec("str", "out-out", "", "IK branch, left arm first", choices=MODES)
    main_law: str = _spec(
        "str",
        "joint",
        "",
        "main-drive CT: 'joint' (paper eq. 5, error in q) or 'task' (error in x, y, mapped "
        "by K_q^-T; needed with singularity-consistent timing)",
        choices=("joint", "task"),
    )
    zeta: float = _spec(
        "float",
        math.sqrt(2) / 2,
        "",
        "damping of the error dynamics",
        low=0.05,
        high=5.0,
        runtime=True,
    )
    settling_time_s: float = _spec(
        "float", 0.05, "s", "transient time t = 3 tau / zeta", low=1e-3, high=10.0, runtime=True
    )
    measurement_delay_steps: int = _spec(
        "int", 0, "steps", "how old the encoder readings are when the controller gets them "
        "(the drives' latency): the error is taken against the reference of that step",
        low=0, high=100)
    velocity_filter_hz: float = _spec(
        "float", 0.0, "Hz", "the drives' velocity filter (first-order, on differentiated "
        "counts): the reference's rates pass the same filter before the error is taken "
        "(core/observer.py); 0: the readings' rates are exact", low=0.0, high=1e5)
    encoder_sigma_rad: tuple[float, float] = _spec(
        "float_array", (0.0, 0.0), "rad", "standard deviation of a main (q) and an elbow "
        "(phi) encoder reading (quantisation / sqrt(12) and noise): the output point is the "
        "weighted least squares of both sets, a disagreeing set down-weighted and reported "
        "(core/fusion.py); [0, 0]: the single-set estimate", size=2, low=0.0, high=0.1)
    disturbance_observer_hz: float = _spec(
        "float", 0.0, "Hz", "bandwidth of the task-space disturbance observer: the force "
        "the drives' echoed efforts show beyond the model is added to the control law "
        "(core/observer.py); 0: off", low=0.0, high=500.0)
    disturbance_limit_n: float = _spec(
        "float", 20.0, "N", "bound of the disturbance estimate, per axis", low=0.0,
        high=1e4)


@dataclass(frozen=True)
class SupervisorParams:
    """``supervisor.*``"""

    # drive supervisor (paper §3, handover to the elbow drives B, E)
    strategy: str = _spec("str", "handover", "", "drive allocation strategy", choices=STRATEGIES)
    torque_limit_nm: float = _spec(
        "float", 60.0, "N m", "main drive torque limit (saturation)", positive=True, high=1e4
    )
    aux_torque_limit_nm: float = _spec(
        "float", 20.0, "N m", "auxiliary drive torque limit (saturation)", positive=True, high=1e4
    )
    handover_torque_nm: float = _spec(
        "float",
        30.0,
        "N m",
        "requested |M| above which authority passes to the auxiliary drives",
        positive=True,
        runtime=True,
    )
    return_torque_nm: float = _spec(
        "float",
        15.0,
        "N m",
        "requested |M| below which authority returns to the main drives",
        positive=True,
        runtime=True,
    )
    min_dwell_s: float = _spec(
        "float",
        0.02,
        "s",
        "minimum time between authority changes",
        low=0.0,
        high=10.0,
        runtime=True,
    )
    ramp_s: float = _spec(
        "float", 0.005, "s", "bumpless transfer blend time", low=0.0, high=1.0, runtime=True
    )
    handover_lead_s: float = _spec(
        "float", 0.0, "s", "predictive handover: the main drives' feed-forward torque this far "
        "ahead on the reference counts as a request (the blend is done before the request "
        "climbs); 0: reactive, as the paper", low=0.0, high=1.0)
    max_switch_step_nm: float = _spec(
        "float",
        10.0,
        "N m",
        "largest torque change per step caused by a switch",
        positive=True,
        runtime=True,
    )
    aux_min_sigma: float = _spec(
        "float",
        0.05,
        "",
        "no handover when the auxiliary Jacobian's sigma_min/sigma_max is below this",
        low=0.0,
        high=1.0,
        runtime=True,
    )
    main_min_sigma: float = _spec(
        "float",
        0.2,
        "",
        "no return to the main drives while their sigma_min/sigma_max is below this",
        low=0.0,
        high=1.0,
        runtime=True,
    )
    redundant_weights: tuple[float, float] = _spec(
        "float_array",
        (1.0, 1.0),
        "",
        "weights of main and auxiliary torques in the redundant allocation",
        size=2,
        low=1e-6,
        high=1e6,
        runtime=True,
    )
    # 50 loop periods at 1 kHz: above the worst state->command latency measured for the
    # 5-process cell on 2 cores (16 ms), so load never trips it; a dead peer is seen in 50 ms
    watchdog_s: float = _spec(
        "float", 0.05, "s", "torque request older than this: safe state", positive=True, high=10.0
    )
    # a braking stop from 0.7 m/s (the paper's peak speed) takes 0.23 s and 82 mm; with the
    # horizon in hand before it (0.1 s) it is at rest within the 0.4 s every stop keeps
    # (core/cell.py); the torque it needs at the paper's mass is ~21 N m, inside the limits
    stop_deceleration_m_s2: float = _spec(
        "float", 3.0, "m/s^2", "the path stop (trajectory lost, a job stopped): deceleration "
        "of the output point along its path until at rest, then hold", positive=True, high=1000.0)
    # Loss of control (core/monitors.py). 0.1 mm: 50x the realtime single-process tracking
    # (2 um), 5x the realistic plant's calibrated tracking (20 um), and the size of a laser
    # cut's tolerance; a cell too slow for its rate loses control by millimetres or more
    following_error_m: float = _spec(
        "float", 1e-4, "m", "|A - A_p| above this: loss of control, controlled stop",
        positive=True, high=10.0)
    # the 5-process realtime cell had 59-85 % of its commands late; the single-process one 4-10 %
    # over a run and up to 31 % in its worst 0.2 s window (a late command is held one period)
    max_late_fraction: float = _spec(
        "float", 0.5, "", "realtime: share of late or missed commands over deadline_window_s "
        "above this: controlled stop (1: never)", low=0.0, high=1.0)
    deadline_window_s: float = _spec(
        "float", 0.2, "s", "realtime: the sliding window of the deadline monitor",
        positive=True, high=100.0)
    # the plant has its own deadline monitor (it sees when commands arrive); a drive vendor's
    # driver may have none, and a link too slow for it is seen only from here
    watch_drive_echo: bool = _spec(
        "bool", False, "", "realtime: the supervisor checks each joint_states effort against "
        "the command it sent for that step (msg_docs: the effort echo); late, torque-free "
        "and missing ones feed the deadline monitor (pmech run --driver topic: on)")
    # joint damping on all four drives (core/stop.py): a controller lost anywhere on the
    # paper's run is at rest 0.17 s after the loss (median), 0.34 s at worst (t = 0.4 s, near
    # the peak speed), the 50 ms watchdog included; peak 55 N m, within the main drives' 60
    # (`pmech simulate --fault controller@T`). 20 took up to 0.48 s, 40 saturates at 60 N m
    stop_damping_nms: float = _spec(
        "float", 30.0, "N m s/rad", "the joint brake (a lost controller, a following error, a "
        "deactivate; the drives' own quick stop): damping on each drive until at rest",
        positive=True, high=1e4)
    hold_stiffness_nm_rad: float = _spec(
        "float", 50.0, "N m/rad", "after that stop: stiffness of the hold at the rest pose, "
        "each drive", low=0.0, high=1e6)


@dataclass(frozen=True)
class TrajectoryParams:
    """``trajectory.*``"""

    # trajectory (paper: x = 0, y = 0.7 sin t)
    kind: str = _spec("str", "sine", "", "reference law", choices=("sine", "path", "fourier",
                                                                  "job"))
    center: tuple[float, float] = _spec(
        "float_array", (0.0, 0.0), "m", "sine: centre (x, y)", size=2
    )
    amplitude: tuple[float, float] = _spec(
        "float_array", (0.0, 0.7), "m", "sine: amplitude (x, y)", size=2
    )
    omega: float = _spec("float", 1.0, "rad/s", "sine: angular frequency", low=0.0, high=1e3)
    path: str = _spec(
        "str", "", "", "path: 'M x y; L x y; A cx cy angle; P x y T' (see trajectory.py)"
    )
    job_file: str = _spec(
        "str", "", "", "job: a G-code (.nc .gcode .ngc) or DXF file, planned with job.* "
        "(core/job.py); every node reads it, so give a path they all see")
    feed_rate: float = _spec(
        "float", 0.1, "m/s", "path: feed rate on lines and arcs", positive=True, high=100.0
    )
    retime: bool = _spec(
        "bool", False, "", "retime so the main drives pass type-II crossings with bounded torque"
    )
    # 100 ms: the controller has 90-100 ms of reference in hand, so the reference is no
    # per-step hop, and a lost trajectory node is seen within that time
    horizon_s: float = _spec(
        "float", 0.1, "s", "the trajectory node streams the reference this far ahead of the "
        "plant on reference_horizon (at least 2 steps)", positive=True, high=10.0)
    # 10 ms: 10 points per message (computed one a step, core/horizon.py; the message's
    # encode, decode and recorder copy are per chunk); 50 points at once held the loop's
    # thread 1.5 ms
    chunk_s: float = _spec(
        "float", 0.01, "s", "the horizon is topped up once this much of it has been used",
        positive=True, high=10.0)
    fourier_x: tuple[float, ...] = _spec(
        "float_array", (0.0,) * 6, "m", "fourier: x = center + sum_k a_k sin(k w t) + b_k "
        "(cos(k w t) - 1), as a1 b1 a2 b2 a3 b3 (w: omega; `pmech excite` writes them)",
        size=6, low=-1.0, high=1.0)
    fourier_y: tuple[float, ...] = _spec(
        "float_array", (0.0,) * 6, "m", "fourier: the same for y", size=6, low=-1.0, high=1.0)


@dataclass(frozen=True)
class SimulationParams:
    """``simulation.*``"""

    # simulation / cell timing
    rate_hz: float = _spec("float", 1000.0, "Hz", "loop rate", positive=True, high=1e5)
    duration_s: float = _spec("float", math.pi, "s", "run length", positive=True, high=1e6)
    substeps: int = _spec("int", 1, "", "RK4 sub-steps per loop step", low=1, high=1000)
    initial_offset: tuple[float, float] = _spec(
        "float_array",
        (0.0, 0.0),
        "rad",
        "initial q error of the plant against the reference",
        size=2,
        low=-1.0,
        high=1.0,
    )
    # the paper's sine starts at 0.7 m/s; a real mechanism at power-up stands still (a drive
    # driver that nobody commands yet would otherwise coast into its end stops)
    start_at_rest: bool = _spec(
        "bool", False, "", "the simulated mechanism (plant_node, drive_driver) starts at rest "
        "on the reference's first point, not with its velocity")
    timing: str = _spec("str", "lockstep", "", "cell timing mode", choices=("lockstep", "realtime"))


@dataclass(frozen=True)
class PlantParams:
    """``plant.*``: how the simulated mechanism differs from the controller's model, and its
    sensors and drives (core/imperfect.py). Every effect is off by default (the paper's
    ideal); config/realistic.yaml turns them on."""

    mass_error_kg: float = _spec("float", 0.0, "kg", "true payload mass minus dynamics.mass",
                                 low=-1e3, high=1e3)
    rotor_inertia_error: tuple[float, float] = _spec(
        "float_array", (0.0, 0.0), "kg m^2", "true J minus dynamics.rotor_inertia, per drive",
        size=2, low=-100.0, high=100.0)
    viscous_friction_error: tuple[float, float] = _spec(
        "float_array", (0.0, 0.0), "N m s/rad",
        "true viscous friction minus dynamics.viscous_friction, per main drive", size=2,
        low=-1000.0, high=1000.0)
    coulomb_friction_error: tuple[float, float] = _spec(
        "float_array", (0.0, 0.0), "N m", "true Coulomb friction minus "
        "dynamics.coulomb_friction, per main drive", size=2, low=-1000.0, high=1000.0)
    geometry_error: tuple[float, ...] = _spec(
        "float_array", (0.0,) * 10, "m, rad", "true geometry minus the config's: base_left x y, "
        "base_right x y, l1_left, l2_left, l1_right, l2_right, q_offset left right (the "
        "encoders read true q minus the offset error)", size=10, low=-0.1, high=0.1)
    encoder_counts: tuple[float, float] = _spec(
        "float_array", (0.0, 0.0), "counts/rev", "encoder resolution, main (q) and auxiliary "
        "(phi) set; 0: exact", size=2, low=0.0, high=2.0 ** 32)
    encoder_noise_rad: tuple[float, float] = _spec(
        "float_array", (0.0, 0.0), "rad", "encoder noise (Gaussian sigma), main and auxiliary "
        "set", size=2, low=0.0, high=0.1)
    velocity_filter_hz: float = _spec(
        "float", 0.0, "Hz", "velocities from differentiated encoder readings through a "
        "first-order low-pass at this cutoff, as a drive computes them; 0: exact rates",
        low=0.0, high=1e5)
    compliance_rad_per_nm: float = _spec(
        "float", 0.0, "rad/(N m)", "joint compliance of the main drives: the link lags the "
        "motor-side encoder by this times the torque, so q and phi disagree", low=0.0,
        high=1.0)
    measurement_delay_steps: int = _spec(
        "int", 0, "steps", "the encoders report the state this many periods old", low=0,
        high=100)
    actuation_delay_steps: int = _spec(
        "int", 0, "steps", "a torque command acts this many periods after it arrives", low=0,
        high=100)
    torque_lag_s: float = _spec(
        "float", 0.0, "s", "first-order lag of each drive's torque (its current loop); 0: none",
        low=0.0, high=1.0)
    seed: int = _spec("int", 0, "", "seed of the encoder noise (runs repeat)", low=0,
                      high=2 ** 31 - 1)


@dataclass(frozen=True)
class JobParams:
    """``job.*``: how a G-code or DXF job is placed, blended and timed (core/planner.py)."""

    path_tolerance_m: float = _spec(
        "float", 5e-6, "m", "corner blends stay this close to the programmed corner "
        "(LinuxCNC G64 P)", low=0.0, high=0.01)
    max_accel_m_s2: float = _spec(
        "float", 5.0, "m/s^2", "acceleration limit of the output point along the path, "
        "tangential and normal together", positive=True, high=1000.0)
    max_accel_step_m_s2: float = _spec(
        "float", 5.0, "m/s^2", "largest step of the acceleration where the curvature steps "
        "(line into arc, the blends): the speed there is capped to sqrt(step / curvature "
        "step)", positive=True, high=1000.0)
    max_jerk_m_s3: float = _spec(
        "float", 0.0, "m/s^3", "jerk limit of the tangential acceleration: the time-optimal "
        "profile averaged over 2 a / j (core/planner.py), with a dwell of that long at each "
        "stop; 0: none", low=0.0, high=1e6)
    rapid_feed_m_s: float = _spec("float", 0.2, "m/s", "speed of G0 moves (laser off)",
                                  positive=True, high=10.0)
    s_max: float = _spec("float", 1000.0, "", "the S word of full laser power (grbl $30)",
                         positive=True, high=1e6)
    origin: tuple[float, float] = _spec(
        "float_array", (0.0, 0.0), "m", "where the program's origin lies in the mechanism "
        "frame", size=2, low=-10.0, high=10.0)
    rotation: float = _spec("float", 0.0, "rad", "rotation of the program about its origin",
                            low=-math.pi, high=math.pi)
    settle_s: float = _spec("float", 0.05, "s", "the run goes on this long after the path "
                            "ends (the last transient)", low=0.0, high=10.0)
    feed_m_s: float = _spec("float", 0.1, "m/s", "DXF: the cutting feed (a drawing has none)",
                            positive=True, high=10.0)
    power: float = _spec("float", 1.0, "", "DXF: the laser power, 0..1", low=0.0, high=1.0)
    laser_mode: str = _spec("str", "dynamic", "", "DXF: 'constant' (as M3) or 'dynamic' "
                            "(as M4: power follows the speed)", choices=("constant", "dynamic"))
    dxf_cut_layers: str = _spec("str", "", "", "DXF: the layers to cut, comma-separated "
                                "(empty: every layer not skipped)")
    dxf_skip_layers: str = _spec("str", "", "", "DXF: layers never cut (dimensions, notes), "
                                 "comma-separated")
    work_offsets: tuple[float, ...] = _spec(
        "float_array", (0.0,) * 12, "m", "G54..G59 work offsets: x, y of each in turn (12 "
        "numbers), added to the program's coordinates (G54 is the default)", size=12,
        low=-10.0, high=10.0)
    ignore_z: bool = _spec("bool", False, "", "G-code Z words are dropped (the mechanism has "
                           "no Z); false: a Z word is refused, naming its line")
    power_curve: tuple[float, ...] = _spec(
        "float_array", (1.0, 1.0), "", "M4's power against speed: pairs (speed / programmed "
        "feed, power / programmed power), speeds increasing, through (0, 0) and held past "
        "the last; [1, 1]: grbl's linear M4", low=0.0, high=100.0)
    pierce_s: float = _spec("float", 0.0, "s", "a pierce before each contour: a dwell at "
                            "rest with the beam on where a cut begins after a rapid (none "
                            "where the program dwells there itself); 0: as programmed",
                            low=0.0, high=60.0)
    pierce_power: float = _spec("float", 0.0, "", "the pierce's power (of full power); 0: "
                                "the cut's own", low=0.0, high=1.0)
    power_min: float = _spec("float", 0.0, "", "the laser's smallest stable power (of full "
                             "power) while the beam is on: M4 never commands less", low=0.0,
                             high=1.0)
    kerf_m: float = _spec("float", 0.0, "m", "the kerf width that G41 / G42 compensate half "
                          "of (G41.1 / G42.1 give theirs as D); 0: G41 / G42 are refused",
                          low=0.0, high=0.01)


@dataclass(frozen=True)
class CanParams:
    """``can.*``: the CANopen bus of ``pmech run --driver canopen`` (drivers/canopen_drives.py):
    four CiA 402 drives in cyclic synchronous torque mode, q1, q2, phi1, phi2 in turn."""

    interface: str = _spec("str", "virtual", "", "python-can interface: virtual (in-process, "
                           "with the simulated drives on it), socketcan, pcan, kvaser, ...")
    channel: str = _spec("str", "pmech", "", "python-can channel (socketcan: can0)")
    bitrate: int = _spec("int", 1000000, "bit/s", "the bus's bit rate", low=10000,
                         high=1000000)
    node_ids: tuple[float, ...] = _spec(
        "float_array", (1.0, 2.0, 3.0, 4.0), "", "node IDs of the drives at D, C (main) and "
        "B, E (auxiliary)", size=4, low=1, high=127)
    master_id: int = _spec("int", 127, "", "node ID of the master's heartbeat (the drives "
                           "consume it, 0x1016)", low=1, high=127)
    heartbeat_s: float = _spec("float", 0.02, "s", "heartbeat period of the master and the "
                               "drives (0x1017)", positive=True, high=10.0)
    heartbeat_misses: int = _spec("int", 3, "", "a peer is lost after this many heartbeat "
                                  "periods without one (0x1016's consumer time)", low=2,
                                  high=100)
    max_load: float = _spec("float", 0.8, "", "the share of the bus the cyclic exchange may "
                            "take (core/canbus.py)", positive=True, high=1.0)
    eds: str = _spec("str", "", "", "the drives' EDS file; empty: the simulated drive's "
                     "(pmech_ros/drivers/eds/pmech_cst_drive.eds)")


@dataclass(frozen=True)
class Params:
    """Every cell parameter, typed and frozen: ``params.geometry.l1_left``. Built only by
    ``resolve`` (checked); ``flat()`` gives the dotted-name map ROS and the bags use."""

    geometry: GeometryParams = field(default_factory=GeometryParams)
    dynamics: DynamicsParams = field(default_factory=DynamicsParams)
    control: ControlParams = field(default_factory=ControlParams)
    supervisor: SupervisorParams = field(default_factory=SupervisorParams)
    trajectory: TrajectoryParams = field(default_factory=TrajectoryParams)
    simulation: SimulationParams = field(default_factory=SimulationParams)
    plant: PlantParams = field(default_factory=PlantParams)
    job: JobParams = field(default_factory=JobParams)
    can: CanParams = field(default_factory=CanParams)

    def flat(self) -> dict[str, Any]:
        """Dotted name -> value (arrays as lists), the form of a ROS params file."""
        out: dict[str, Any] = {}
        for sec in fields(self):
            if isinstance(getattr(self, sec.name), Undeclared):
                continue  # a node's Params hold only what it declares
            for f in fields(getattr(self, sec.name)):
                v = getattr(getattr(self, sec.name), f.name)
                out[f"{sec.name}.{f.name}"] = list(v) if isinstance(v, tuple) else v
        return out

    @property
    def dt(self) -> float:
        """The loop period 1 / rate (s)."""
        return 1.0 / self.simulation.rate_hz

    @property
    def realtime(self) -> bool:
        return self.simulation.timing == "realtime"


# -- node-level parameters (one node's own, not the cell's) ----------------------------------


@dataclass(frozen=True)
class NodeCommon:
    """What every node has."""

    realtime_priority: int = _spec(
        "int",
        0,
        "",
        "SCHED_FIFO priority of this node's process, 1 to 98; 0: the normal "
        "scheduler (read at start)",
        low=0,
        high=98,
    )
    cpu_affinity: str = _spec(
        "cpus",
        "",
        "",
        "CPUs for this node's process, every thread (taskset -c syntax: 0, 0,2, 2-3); "
        "empty: wherever the kernel runs it (read at start; as ros2_control_node's "
        "cpu_affinity). A drive driver on the host of a cell whose loop is pinned belongs "
        "on the other CPUs",
    )


@dataclass(frozen=True)
class ManagedNodeParams(NodeCommon):
    """What the lifecycle (managed) nodes have: the drive-facing plant and supervisor."""

    autostart: bool = _spec(
        "bool", True, "", "configure and activate at start; false: stay unconfigured until "
        "a lifecycle manager (pmech run, ros2 lifecycle set) drives the transitions")


@dataclass(frozen=True)
class PlantNodeParams(ManagedNodeParams):
    start_subscribers: int = _spec(
        "int", 0, "", "joint_states subscribers to wait for before step 0", low=0, high=1000
    )
    exit_when_done: bool = _spec("bool", True, "", "exit after simulation.duration_s")
    stats_file: str = _spec("str", "", "", "write timing statistics (JSON) here at the end")
    wait_for_recorder: bool = _spec(
        "bool",
        False,
        "",
        "start only after recorder/ready; lockstep: stay within half the "
        "loop publishers' history of recorder/progress",
    )
    clock_rate_hz: float = _spec(
        "float",
        100.0,
        "Hz",
        "clock publication rate in simulated time (0: every step)",
        low=0.0,
        high=1e5,
    )


@dataclass(frozen=True)
class DriverNodeParams(ManagedNodeParams):
    """The drive driver template (pmech_ros/drivers/driver_node.py)."""

    stats_file: str = _spec("str", "", "", "write timing statistics (JSON) here at exit")


@dataclass(frozen=True)
class RecorderNodeParams(NodeCommon):
    output: str = _spec("str", "bag", "", "bag directory to create")
    flush_period_s: float = _spec(
        "float",
        0.1,
        "s",
        "chunk flush period: bounds what a crash can lose",
        positive=True,
        high=60.0,
    )
    take_period_s: float = _spec(
        "float",
        0.01,
        "s",
        "how often the recorder takes what has arrived: one wake-up a period, not one a "
        "message (beside a realtime loop, each wake-up competes for its cores)",
        positive=True,
        high=0.1,
    )
    nice: int = _spec(
        "int",
        0,
        "",
        "niceness of the recorder's own process, 0 to 19 (pmech run: 10 in lockstep)",
        low=0,
        high=19,
    )
    max_bag_size_bytes: int = _spec(
        "int", 0, "B", "split the bag into a new file when one reaches this size (0: never)",
        low=0, high=2**62)
    max_bag_duration_s: float = _spec(
        "float", 0.0, "s", "split the bag into a new file after this much log time (0: never)",
        low=0.0, high=1e9)
    start_paused: bool = _spec("bool", False, "", "start paused (~/resume starts recording)")


@dataclass(frozen=True)
class MarkersNodeParams(NodeCommon):
    rate_hz: float = _spec(
        "float", 30.0, "Hz", "marker arrays per second", positive=True, high=1000.0
    )


NODE_PARAMS: dict[str, type[NodeCommon]] = {
    "plant_node": PlantNodeParams,
    "supervisor_node": ManagedNodeParams,
    "drive_driver": DriverNodeParams,
    "recorder_node": RecorderNodeParams,
    "markers_node": MarkersNodeParams,
}


def _specs_of(cls: type, prefix: str = "") -> tuple[Spec, ...]:
    out = []
    for f in fields(cls):
        kind, default, unit, description, kw = f.metadata["spec"]
        out.append(
            Spec(
                f"{prefix}{f.name}",
                kind,
                list(default) if isinstance(default, tuple) else default,
                unit,
                description,
                **kw,
            )
        )
    return tuple(out)


SECTIONS: dict[str, type] = {sec.name: sec.type if isinstance(sec.type, type) else
                             globals()[str(sec.type)] for sec in fields(Params)}
SPECS: tuple[Spec, ...] = tuple(
    s for name, cls in SECTIONS.items() for s in _specs_of(cls, f"{name}."))


# The cell's sections each node reads (the inputs of the core objects it builds). A node
# declares these and its own node-level parameters, nothing else; PmechNode still checks a
# params file whole at start, so a typo in a section a node does not declare is caught too.
# A node not listed (a third party's PmechNode) declares every section.
NODE_SECTIONS: dict[str, tuple[str, ...]] = {
    "trajectory_node": ("geometry", "dynamics", "control", "supervisor", "trajectory",
                        "simulation", "job"),
    "controller_node": ("geometry", "dynamics", "control", "supervisor", "trajectory",
                        "simulation", "job"),
    "supervisor_node": ("geometry", "dynamics", "control", "supervisor", "trajectory",
                        "simulation", "job"),
    # the simulated mechanism starts where the trajectory starts: every section
    "plant_node": ("geometry", "dynamics", "control", "supervisor", "trajectory",
                   "simulation", "plant", "job"),
    "drive_driver": ("geometry", "dynamics", "control", "supervisor", "trajectory",
                     "simulation", "plant", "job", "can"),
    "markers_node": ("geometry", "dynamics", "control", "simulation"),
    # the recorder stores the run's parameters in the bag from its overrides (params files
    # and -p), without declaring them: it uses none
    "recorder_node": ("simulation",),
}
NODES = ("trajectory_node", "controller_node", "supervisor_node", "plant_node",
         "recorder_node", "markers_node", "drive_driver")


def node_sections(node: str) -> tuple[str, ...]:
    """The cell's sections ``node`` declares (NODE_SECTIONS; every one for another node)."""
    return NODE_SECTIONS.get(node, tuple(SECTIONS))


def cell_specs_of(node: str) -> tuple[Spec, ...]:
    """The cell parameters ``node`` declares."""
    sections = node_sections(node)
    return tuple(s for s in SPECS if s.name.split(".", 1)[0] in sections)


class Undeclared:
    """A section a node does not declare: reading it is a defect, said with its name."""

    def __init__(self, section: str, node: str):
        self._where = (section, node)

    def __getattr__(self, key: str) -> Any:
        section, node = self._where
        raise AttributeError(f"{node} does not declare {section}.* (it read '{section}."
                             f"{key}'): add '{section}' to its NODE_SECTIONS in core/params.py")


def resolve_for(node: str, values: Mapping[str, Any]) -> Params:
    """``resolve`` of the sections ``node`` declares; the others are ``Undeclared``."""
    p = resolve(values)
    declared = node_sections(node)
    # (a stand-in in a typed field: reading it raises, so no caller sees its type)
    guards: dict[str, Any] = {name: Undeclared(name, node) for name in SECTIONS
                              if name not in declared}
    return replace(p, **guards)


def node_specs(node: str) -> tuple[Spec, ...]:
    """The node-level parameters of ``node`` (every node has ``realtime_priority``)."""
    return _specs_of(NODE_PARAMS.get(node, NodeCommon))


SPEC_BY_NAME: dict[str, Spec] = {s.name: s for s in SPECS}


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_value(spec: Spec, value: Any) -> Any:
    """Return ``value`` converted to the spec's type, or raise ConfigError naming the key."""
    key = spec.name

    def fail(why: str) -> ConfigError:
        return ConfigError(f"config key '{key}' = {value!r}: {why}")

    def check_number(v: Any) -> float:
        if isinstance(v, str):
            try:
                parsed = float(v)
            except ValueError:
                raise fail(f"expected a number, got the text {v!r}") from None
            raise fail("must be a finite number" if not math.isfinite(parsed) else
                       "expected a number, got it quoted as text")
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
    if spec.kind == "cpus":  # as taskset -c writes it; one CPU or a list of them as well
        if isinstance(value, int) and not isinstance(value, bool):
            return str(value)
        if isinstance(value, (list, tuple)) and all(
                isinstance(v, int) and not isinstance(v, bool) for v in value):
            return ",".join(map(str, value))
        if not isinstance(value, str):
            raise fail(f"expected a CPU list (1, [0, 2] or '2-3'), got {type(value).__name__}")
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


def _typed(spec: Spec, value: Any) -> Any:
    return tuple(value) if spec.kind == "float_array" else value


def _check_known(values: Mapping[str, Any], specs: Mapping[str, Spec], what: str) -> None:
    unknown = sorted(set(values) - set(specs))
    if unknown:
        hints = []
        for u in unknown:
            close = difflib.get_close_matches(u, specs, n=1, cutoff=0.8)
            hints.append(f"'{u}'" + (f" (did you mean '{close[0]}'?)" if close else ""))
        raise ConfigError(f"unknown {what} {', '.join(hints)}")


def resolve(values: Mapping[str, Any]) -> Params:
    """Defaults overlaid with ``values`` (dotted keys), every value checked; cross-key checks."""
    _check_known(values, SPEC_BY_NAME, "config key")
    out = {s.name: s.default for s in SPECS}
    for k, v in values.items():
        out[k] = check_value(SPEC_BY_NAME[k], v)
    _cross_checks(out)
    sections: dict[str, dict[str, Any]] = {sec.name: {} for sec in fields(Params)}
    for name, v in out.items():
        sec, key = name.split(".", 1)
        sections[sec][key] = _typed(SPEC_BY_NAME[name], v)
    return Params(
        **{name: cls(**sections[name]) for name, cls in SECTIONS.items()}
    )


N = TypeVar("N", bound=NodeCommon)


def resolve_node(cls: type[N], values: Mapping[str, Any]) -> N:
    """A node's own parameters, checked like the cell's (ConfigError names the key)."""
    specs = {s.name: s for s in _specs_of(cls)}
    _check_known(values, specs, "node parameter")
    return cls(**{k: _typed(specs[k], check_value(specs[k], v)) for k, v in values.items()})


def _cross_checks(p: Mapping[str, Any]) -> None:
    d, c = p["geometry.base_left"], p["geometry.base_right"]
    base = math.dist(d, c)
    if base < 1e-9:
        raise ConfigError(
            f"config keys 'geometry.base_left' = {d} and 'geometry.base_right' = {c}: D == C"
        )
    reach_l = p["geometry.l1_left"] + p["geometry.l2_left"]
    reach_r = p["geometry.l1_right"] + p["geometry.l2_right"]
    if reach_l + reach_r <= base:
        raise ConfigError(
            f"config geometry has no workspace: reach {reach_l:g} m + {reach_r:g} m "
            f"<= base distance |DC| = {base:g} m (keys geometry.l1_*, geometry.l2_*)"
        )
    if p["supervisor.return_torque_nm"] >= p["supervisor.handover_torque_nm"]:
        raise ConfigError(
            "config key 'supervisor.return_torque_nm' = "
            f"{p['supervisor.return_torque_nm']}: must be below "
            f"'supervisor.handover_torque_nm' = {p['supervisor.handover_torque_nm']} (hysteresis)"
        )
    if p["supervisor.handover_torque_nm"] > p["supervisor.torque_limit_nm"]:
        raise ConfigError(
            "config key 'supervisor.handover_torque_nm' = "
            f"{p['supervisor.handover_torque_nm']}: must not exceed "
            f"'supervisor.torque_limit_nm' = {p['supervisor.torque_limit_nm']}"
        )
    curve = list(p.get("job.power_curve", (1.0, 1.0)))
    speeds, powers = curve[0::2], curve[1::2]
    rising = all(b > a for a, b in zip(speeds, speeds[1:], strict=False))
    if len(curve) % 2 or not curve or speeds[0] <= 0 or not rising or max(powers) > 1.0:
        raise ConfigError(
            f"config key 'job.power_curve' = {curve}: pairs (speed / feed, power / programmed "
            "power), speeds > 0 and increasing, powers 0 to 1")
    ids = list(p.get("can.node_ids", ()))
    if ids and (any(i != int(i) for i in ids) or len(set(ids)) != len(ids)
                or p.get("can.master_id") in ids):
        raise ConfigError(
            f"config key 'can.node_ids' = {ids}: four different whole node IDs, none the "
            f"master's ('can.master_id' = {p.get('can.master_id')})")


class _Loader(yaml.SafeLoader):  # type: ignore[misc]
    """YAML as ROS reads a params file: ``1e-6`` is a number (rcl's parser takes what strtod
    takes), where PyYAML's YAML 1.1 rules wanted ``1.0e-6`` and gave the text '1e-6'."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?|\.[0-9_]+(?:[eE][-+]?[0-9]+)?"
               r"|[0-9][0-9_]*[eE][-+]?[0-9]+|\.(?:inf|Inf|INF)|[-+]\.(?:inf|Inf|INF)"
               r"|\.(?:nan|NaN|NAN))$"),
    list("-+0123456789."))


def yaml_load(text: str) -> Any:
    """``yaml.safe_load`` with ROS's number rule (``_Loader``)."""
    return yaml.load(text, Loader=_Loader)


def yaml_error_line(e: yaml.YAMLError) -> str:
    """A YAML parser error as one line: where (line, column, 1-based) and what."""
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    what = getattr(e, "problem", None) or getattr(e, "context", None) or str(e).splitlines()[0]
    return f"line {mark.line + 1}, column {mark.column + 1}: {what}" if mark else str(what)


def load_file(path: str | Path, node: str | None = None) -> Params:
    """Read a ROS params YAML file and return the resolved parameters.

    Keys of the ``/**`` section apply to every node; keys under a node's own name are
    overlaid when ``node`` is given.
    """
    return load_files([path], node)


def load_files(paths: Sequence[str | Path], node: str | None = None) -> Params:
    """Several params files, each overlaying the ones before it (as several
    ``--params-file`` do for a ROS node: e.g. a config, then `pmech calibrate`'s output)."""
    values: dict[str, Any] = {}
    for path in paths:
        values.update(_file_values(Path(path), node))
    try:
        return resolve(values)
    except ConfigError as e:
        raise ConfigError(f"{', '.join(map(str, paths))}: {e}") from None


def _file_values(path: Path, node: str | None) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"config file {path}: {e.strerror}") from None
    try:
        doc = yaml_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"config file {path}: not valid YAML: {yaml_error_line(e)}") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"config file {path}: expected a map with '/**: ros__parameters:'")
    values: dict[str, Any] = {}
    node_classes: list[type] = [NodeCommon, *NODE_PARAMS.values()]
    node_level = {s.name for cls in node_classes for s in _specs_of(cls)}
    own = {s.name for s in node_specs(node)} if node else set()
    for section, body in doc.items():
        # "/**" applies to every node; "name", "/name", "/ns/name", "/**/name" to one
        last = str(section).rstrip("/").rsplit("/", 1)[-1]
        if section != "/**" and (node is None or last != node):
            continue
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ConfigError(f"config file {path}: section '{section}' needs 'ros__parameters'")
        for key, value in flatten(body["ros__parameters"] or {}).items():
            # a node's own parameters (and rclpy's use_sim_time) are the node's to check;
            # under "/**" those of any pmech node may appear
            if key == "use_sim_time" or key in (node_level if section == "/**" else own):
                continue
            values[key] = value
    if not values and "/**" not in doc:
        raise ConfigError(f"config file {path}: no '/**: ros__parameters:' section")
    return values


def override(params: Params, **changes: Any) -> Params:
    """A copy of ``params`` with some keys changed (dotted names), re-validated."""
    merged = params.flat()
    merged.update(changes)
    return resolve(merged)
