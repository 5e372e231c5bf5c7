"""The CAN bus's load for a cycle of CiA 402 drives, pure: what one loop period puts on the
wire, and the highest loop rate a bit rate carries.

A CAN 2.0A frame of n data bytes is at most 47 + 8 n bits plus the stuff bits the
controller inserts, at worst one per four bits of the stuffed part (34 + 8 n bits), so
``47 + 8 n + (33 + 8 n) // 4`` bits (Davis, Burns, Bril and Lukkien, "Controller Area
Network (CAN) schedulability analysis: refuted, revisited and revised", 2007): 135 bits for
8 bytes, 0.135 ms at 1 Mbit/s. A cycle of the cell's four drives is one SYNC, an RPDO per
drive (controlword, target torque) and two TPDOs per drive (statusword, torque and position
actual; velocity actual): 1355 bits, 1.36 ms at 1 Mbit/s. So 1 kHz does not fit on one
1 Mbit/s bus: the rate that does is stated, and a faster one refused, naming the load.

The cyclic share is held under ``MAX_LOAD`` (80 %): the rest is for what is not cyclic
(SDO, EMCY, NMT, heartbeats) and for a frame repeated after an error, which CAN's
arbitration would otherwise push into the next cycle.
"""

from __future__ import annotations

from dataclasses import dataclass

MAX_LOAD = 0.8
# loop rates offered when the bus cannot carry the configured one: periods of whole
# microseconds that the trajectory's and the supervisor's timings divide well
RATES_HZ = (1000.0, 800.0, 500.0, 400.0, 250.0, 200.0, 100.0, 50.0)


def frame_bits(n_bytes: int) -> int:
    """Worst-case length of a CAN 2.0A (11-bit identifier) data frame, bits, stuffing and
    the 3-bit interframe space included."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"a classic CAN frame carries 0 to 8 data bytes, not {n_bytes}")
    return 47 + 8 * n_bytes + (33 + 8 * n_bytes) // 4


@dataclass(frozen=True)
class Cycle:
    """The frames of one loop period: their data lengths, bytes."""

    frames: tuple[int, ...]
    heartbeats: int = 0  # heartbeat producers on the bus (1-byte frames)
    heartbeat_s: float = 0.0  # their period

    @property
    def bits(self) -> int:
        return sum(frame_bits(n) for n in self.frames)

    def load(self, rate_hz: float, bitrate: float) -> float:
        """The share of the bus this cycle takes at this loop rate (heartbeats included)."""
        hb = self.heartbeats * frame_bits(1) / self.heartbeat_s if self.heartbeat_s > 0 else 0.0
        return (self.bits * rate_hz + hb) / bitrate

    def max_rate_hz(self, bitrate: float, max_load: float = MAX_LOAD) -> float:
        """The highest loop rate whose load stays within ``max_load``."""
        hb = self.heartbeats * frame_bits(1) / self.heartbeat_s if self.heartbeat_s > 0 else 0.0
        return max(0.0, (max_load * bitrate - hb) / self.bits)

    def describe(self, rate_hz: float, bitrate: float) -> str:
        return (f"{len(self.frames)} frames, {self.bits} bits a cycle: at {rate_hz:g} Hz "
                f"{self.load(rate_hz, bitrate) * 100:.0f} % of {bitrate / 1e6:g} Mbit/s")


def cia402_cycle(drives: int, heartbeat_s: float = 0.0) -> Cycle:
    """One SYNC (no counter), per drive an RPDO of 4 bytes (0x6040, 0x6071) and TPDOs of 8
    (0x6041, 0x6077, 0x6064) and 4 (0x606C) bytes; the drives' and the master's heartbeats."""
    return Cycle((0,) + (4,) * drives + (8, 4) * drives, drives + 1, heartbeat_s)


class BusLoadError(ValueError):
    """A loop rate the bus cannot carry (the message names the load)."""


def choose_rate(cycle: Cycle, bitrate: float, rate_hz: float, asked: bool,
                max_load: float = MAX_LOAD) -> tuple[float, str | None]:
    """The loop rate to run and a note when it is not ``rate_hz``: the configured rate if
    the bus carries it; else, if the rate was not asked for explicitly, the highest of
    RATES_HZ it carries; else BusLoadError naming the load."""
    top = cycle.max_rate_hz(bitrate, max_load)
    if rate_hz <= top:
        return rate_hz, None
    why = (f"{cycle.describe(rate_hz, bitrate)}, over the {max_load * 100:.0f} % a cyclic "
           f"exchange may take; this bus carries at most {top:.0f} Hz")
    fits = [r for r in RATES_HZ if r <= top]
    if asked or not fits:
        raise BusLoadError(f"--rate {rate_hz:g}: {why}")
    return fits[0], f"loop rate {fits[0]:g} Hz, not {rate_hz:g}: {why}"
