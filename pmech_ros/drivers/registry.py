"""Which ``DriveHardware`` the loop's thread hosts (`pmech run --driver SPEC`): ``sim`` (the
simulated mechanism), a name registered under the entry-point group ``pmech_ros.drives`` (a
vendor's package declares ``[options.entry_points] pmech_ros.drives = name = pkg.mod:Class``),
or ``pkg.module:Class`` directly. The class is built with the run's ``Params``."""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import Any

from ..core.params import Params, override
from .hardware import DriveHardware

GROUP = "pmech_ros.drives"
BUILT_IN = {"sim": "pmech_ros.drivers.simulated:SimulatedDrives",
            "canopen": "pmech_ros.drivers.canopen_drives:CanopenDrives"}
TOPIC = "topic"  # the DDS driver (another process, msg_docs' contract), not hosted here
TOPIC_ALIASES = ("topic", "external")  # (external: its former name, still taken)


def registered() -> dict[str, str]:
    """Every name this installation knows: the built-in ones and the group's."""
    out = dict(BUILT_IN)
    out.update({ep.name: ep.value for ep in entry_points(group=GROUP)})
    return out


def is_hardware_spec(spec: str) -> bool:
    """A spec that names in-process drives (not ``topic``, the DDS driver)."""
    return spec not in TOPIC_ALIASES and (spec in registered() or ":" in spec)


def _class_of(target: str) -> Any:
    module, _, name = target.partition(":")
    if not module or not name:
        raise ValueError(f"--driver {target}: expected pkg.module:Class")
    try:
        mod = importlib.import_module(module)
    except ImportError as e:
        raise ValueError(f"--driver {target}: cannot import {module} ({e})") from None
    cls = getattr(mod, name, None)
    if cls is None:
        raise ValueError(f"--driver {target}: {module} has no {name}")
    return cls


def hardware_class(spec: str) -> type[DriveHardware]:
    """The class ``spec`` names; ValueError naming what is wrong."""
    names = registered()
    target = names.get(spec, spec)
    if ":" not in target:
        raise ValueError(f"--driver {spec}: not topic, a registered name "
                         f"({', '.join(sorted(names))}) or pkg.module:Class")
    cls = _class_of(target)
    if not (isinstance(cls, type) and issubclass(cls, DriveHardware)):
        raise ValueError(f"--driver {spec}: {target} is not a DriveHardware "
                         "(pmech_ros/drivers/hardware.py)")
    return cls


def load(spec: str, params: Params) -> DriveHardware:
    """The hardware for ``spec``, built; ValueError naming what is wrong."""
    return hardware_class(spec)(params)  # type: ignore[call-arg]


def build(spec: str, params: Params, rate_asked: bool
          ) -> tuple[DriveHardware, Params, str | None]:
    """The hardware for ``spec`` built at the rate it runs at: a fieldbus class says what
    its bus carries (``loop_rate(params, asked)``: core/canbus.py), others run at the
    configured one. The hardware, the run's parameters at that rate, and a note when the
    rate is not the configured one."""
    cls = hardware_class(spec)
    note = None
    loop_rate = getattr(cls, "loop_rate", None)
    if loop_rate is not None:
        rate, note = loop_rate(params, rate_asked)
        params = override(params, **{"simulation.rate_hz": rate})
    return cls(params), params, note  # type: ignore[call-arg]
