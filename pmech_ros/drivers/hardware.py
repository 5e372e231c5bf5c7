"""The interface between a drive driver node and its hardware: the two methods a vendor fills
in (``read``, ``write``) and three it may (``enable``, ``disable``, ``fault``). Pure Python:
no rclpy, so a vendor can test their hardware class without ROS."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

Vec2 = tuple[float, float]


@dataclass(frozen=True)
class Encoders:
    """One reading of both encoder sets (SI, REP-103; msg_docs/README.md, ``joint_states``).

    q: the proximal links' angles at drives D (left) and C (right), rad, counter-clockwise
    from +x, as the encoders read them (the cell adds ``geometry.q_offset``); phi: the interior
    elbow angles at B and E, rad, in (0, pi); the rates in rad/s, as the drives compute them.
    """

    q: Vec2
    q_dot: Vec2
    phi: Vec2
    phi_dot: Vec2


class DriveHardware(ABC):
    """Four torque drives: main at D, C (q1, q2) and auxiliary at B, E (phi1, phi2).

    The driver node calls, once per loop period: ``write(torques)`` with the torques to apply
    during this period (N m, [q1, q2, phi1, phi2], already within the limits, zero when the
    command is stale or in FAULT), then ``read()`` for the state at the period's end, which it
    publishes as the next step. Both must return well within a period (1 ms at 1 kHz): a
    blocking fieldbus exchange belongs in its own thread, with these reading and writing its
    latest process image.
    """

    @abstractmethod
    def read(self) -> Encoders:
        """The encoders now."""

    @abstractmethod
    def write(self, torques: tuple[float, float, float, float]) -> None:
        """Apply these torques (N m) until the next call."""

    def enable(self) -> None:  # noqa: B027 (an optional hook: most drives need nothing)
        """Power the drives (lifecycle activate). Default: nothing to do."""

    def disable(self) -> None:
        """Torque-free, the encoders still read (lifecycle deactivate, and at exit)."""
        self.write((0.0, 0.0, 0.0, 0.0))

    def fault(self) -> str | None:
        """The drives' own fault (over-current, following error, STO...), None when fine; a
        fault latches the node's FAULT: torque-free until re-armed."""
        return None

    def stopping(self) -> str | None:
        """Why the drives are in a stop of their own (CiA 402 quick stop active: they brake,
        then hold, on a lost command stream), None when they obey commands. Hosted in the
        loop's thread, either one ends the run once the mechanism is at rest."""
        return None

    def close(self) -> None:  # noqa: B027 (an optional hook)
        """Leave the hardware (a fieldbus: shut the drives down, leave the bus)."""
