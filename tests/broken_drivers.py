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
    """Applies each command one period late: at each step, the newest command there was at
    the step before. (It held the newest a timer call, not a step: a call that took no step,
    as a timer late then early makes, undid the hold, and up to 1 in 10 commands came out on
    time in a busy test run.)"""

    held = None

    def tick(self) -> None:
        arrived, k = self.inbox.newest, self.k
        self.inbox.newest = self.held
        super().tick()
        self.inbox.newest = arrived
        if self.k != k:  # a step was taken: what has come so far is the next step's
            self.held = arrived


class HoldsStale(DriverNode):
    """No watchdog: the last command is held however old (a lost cell leaves its torque)."""

    def configure_node(self) -> None:
        super().configure_node()
        self.guard.watchdog_steps = 10 ** 9


KINDS = {"wrong_order": WrongOrder, "wrong_units": WrongUnits, "wall_stamps": WallStamps,
         "reliable_only": ReliableOnly, "late": Late, "holds_stale": HoldsStale}

if __name__ == "__main__":
    kind = sys.argv.pop(1)
    raise SystemExit(run_node(functools.partial(KINDS[kind])))
