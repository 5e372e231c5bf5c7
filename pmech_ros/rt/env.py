"""The environment of every ROS process the project starts.

Network rule: discovery stays on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``)
unless the user chose otherwise; this is the one place that sets it.

Transport: Fast DDS over UDP only (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``) unless the user chose
otherwise. With its shared-memory transport a process whose peer was SIGKILLed can stall
(its executor's timers stop for a second, or for good: a drive driver would then hold its
last torque past its own watchdog, and could not report it); over UDP the driver goes
torque-free on time. A send over loopback UDP costs what one over SHM does (40-60 us on
2 cores).
"""

from __future__ import annotations

import gc
import os
from collections.abc import Mapping

DISCOVERY_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
TRANSPORTS = "FASTDDS_BUILTIN_TRANSPORTS"


def ros_env(base: Mapping[str, str] | None = None, **extra: str) -> dict[str, str]:
    """A copy of ``base`` (default: this process's environment) with the discovery range on
    LOCALHOST unless it already names one, and ``extra`` set."""
    env = dict(os.environ if base is None else base)
    env.setdefault(DISCOVERY_RANGE, "LOCALHOST")
    env.setdefault(TRANSPORTS, "UDPv4")
    env.update(extra)
    return env


def localhost_here() -> None:
    """Apply the rule (and the transport) to this process (before rclpy.init)."""
    os.environ.setdefault(DISCOVERY_RANGE, "LOCALHOST")
    os.environ.setdefault(TRANSPORTS, "UDPv4")


# a young collection walks every object of the young generation: 50 000 of them took 15 ms,
# 1 000 take 0.2-0.5 ms. The nodes keep the large one (few, rare collections: what their
# soaks were measured with); the loop's own thread (drivers/host.py), whose record keeps a
# row a period so that they pile up, takes the small one: a 60 s loop at 1 kHz had 2
# overruns of 24 periods with the first, none with the second
YOUNG_THRESHOLD = 50_000
LOOP_YOUNG_THRESHOLD = 1_000


def tame_gc(young: int = YOUNG_THRESHOLD) -> None:
    """Python's full collections stall for 10-25 ms; after start-up nothing long-lived is
    created per step, so freeze what exists, never collect the old generations (what
    survives a young collection is kept anyway: a run's record), and collect the young one
    every ``young`` allocations."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(young, 1_000_000, 1_000_000)
