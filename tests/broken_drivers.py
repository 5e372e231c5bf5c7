"""Drive drivers broken on purpose, each in one way a vendor's could be, for
tests/test_drivers.py: ``python tests/broken_drivers.py KIND --ros-args ...``. Each is the
template (pmech_ros/drivers/driver_node.py) with one thing done wrong."""

from __future__ import annotations

import functools
import math
import sys
import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pmech_ros.drivers.driver_node import DriverNode
from pmech_ros.drivers.hardware import Encoders
from pmech_ros.interfaces import cdr
from pmech_ros.interfaces.stamps import ns_of_step
from pmech_ros.nodes.common import run_node

NAMES = ["q1", "q2", "phi1", "phi2"]


class WrongOrder(DriverNode):
    """Names in the usual order, but q1's and phi1's values swapped."""

    def state_message(self, k: int, e: Encoders, applied: tuple[float, ...]) -> bytes:
        return cdr.encode(ns_of_step(k, self.rate_hz), NAMES, (e.phi[0], e.q[1], e.q[0],
                                                               e.phi[1]),
                          (*e.q_dot, *e.phi_dot), applied)


class WrongUnits(DriverNode):
    """Angles in degrees."""

    def state_message(self, k: int, e: Encoders, applied: tuple[float, ...]) -> bytes:
        deg = 180.0 / math.pi
        return cdr.encode(ns_of_step(k, self.rate_hz), NAMES,
                          tuple(v * deg for v in (*e.q, *e.phi)),
                          tuple(v * deg for v in (*e.q_dot, *e.phi_dot)), applied)


class WallStamps(DriverNode):
    """Stamped with the wall clock, not k / rate."""

    def state_message(self, k: int, e: Encoders, applied: tuple[float, ...]) -> bytes:
        return cdr.encode(time.time_ns(), NAMES, (*e.q, *e.phi), (*e.q_dot, *e.phi_dot),
                          applied)


class ReliableOnly(DriverNode):
    """drive_command subscribed reliable (keep last 10, the rclpy default)."""

    COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)


class Late(DriverNode):
    """Applies each command one period late (it holds it in its own queue a tick)."""

    def tick(self) -> None:
        held = getattr(self, "held", None)
        self.held = self.inbox.newest
        self.inbox.newest = held
        super().tick()
        self.inbox.newest = self.held


KINDS = {"wrong_order": WrongOrder, "wrong_units": WrongUnits, "wall_stamps": WallStamps,
         "reliable_only": ReliableOnly, "late": Late}

if __name__ == "__main__":
    kind = sys.argv.pop(1)
    raise SystemExit(run_node(functools.partial(KINDS[kind])))
