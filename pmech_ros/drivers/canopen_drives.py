"""``pmech run --driver canopen``: four CiA 402 drives over CANopen (the ``canopen`` library on
``python-can``) as the loop thread's ``DriveHardware``.

Bring-up, in pre-operational, by SDO: cyclic synchronous torque mode (0x6060 = 10); the
scaling read back (0x6076 rated torque, 0x608F encoder increments); 0x6072 max torque
from ``supervisor.*_torque_limit_nm``; the drives' heartbeat (0x1017) and their consumer of
the master's (0x1016); the communication cycle (0x1006); the PDO mapping written, not
assumed: RPDO 1 controlword + target torque (255: acts on arrival; its event timer, the
drive's deadline for the next one, the cell's stale limit), TPDO 1 statusword +
torque actual + position actual and TPDO 2 velocity actual (1: on every SYNC). Then NMT
start and CiA 402's path to *operation enabled* (core/cia402.py ``next_command``).

Each period: ``read`` sends the SYNC and waits for the eight TPDOs it answers; ``write``
sends the four RPDOs. A late answer is waited for, never read stale (the period overruns);
none for as long as the cell's drives allow a stale command stream (core/cell.py
``drive_stale_steps``) is a missed cycle and a lost drive. A drive's heartbeat missing for
``can.heartbeat_misses`` periods is a lost drive; a fault state is the drive's fault (named
with its EMCY); a drive in *quick stop active* is the drives' own stop (``stopping``). After
a fault or a lost drive the master commands quick stop (controlword 0x02) to every drive:
the faulted one is torque-free already, the others brake on their own encoders and hold
(0x605A = 6), as the lost drive's state cannot be read to brake by. On ``interface:
virtual`` the simulated drives
(drivers/canopen_sim.py) are started on the same channel first.

The bus must carry the loop's rate: core/canbus.py (``pmech run`` chooses the rate).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import canopen

from ..core import canbus
from ..core import cia402 as c4
from ..core.cell import drive_stale_steps
from ..core.params import Params
from .canopen_sim import JOINTS, SimulatedCanDrives, default_eds, scaling_of
from .hardware import DriveHardware, Encoders

ENABLE_TIMEOUT_S = 10.0  # (a loaded host: every exchange may take a while)
ENABLE_OPERATION = 0x0F


def bus_cycle(params: Params) -> canbus.Cycle:
    return canbus.cia402_cycle(4, float(params.can.heartbeat_s))


def choose_rate(params: Params, asked: bool) -> tuple[float, str | None]:
    """The loop rate this bus carries (core/canbus.py ``choose_rate``)."""
    c = params.can
    return canbus.choose_rate(bus_cycle(params), float(c.bitrate),
                              float(params.simulation.rate_hz), asked, float(c.max_load))


class CanopenDrives(DriveHardware):
    """The master's side: one ``canopen.Network``, a ``RemoteNode`` per drive."""

    @staticmethod
    def loop_rate(params: Params, asked: bool) -> tuple[float, str | None]:
        """The rate the loop runs at on this bus (``pmech run`` asks before building)."""
        return choose_rate(params, asked)

    def __init__(self, params: Params):
        c = params.can
        self.ids = [int(i) for i in c.node_ids]
        self.dt = params.dt
        # a late answer is waited for (the period overruns, and the loop's clock skips what
        # it covered), never read stale: at 0.7 m/s one period's stale position is 1.4 mm,
        # fourteen times the following-error window. No answer for as long as the cell's
        # drives allow a stale command stream is a lost drive.
        self.read_wait_s = drive_stale_steps(params) * self.dt
        self.hb_s = float(c.heartbeat_s)
        self.hb_limit_s = int(c.heartbeat_misses) * self.hb_s
        eds = Path(c.eds) if c.eds else default_eds()
        if not eds.is_file():
            raise ValueError(f"can.eds = {c.eds!r}: no such file")
        self.sim = SimulatedCanDrives(params, c.interface, c.channel, int(c.bitrate), eds) \
            if c.interface == "virtual" else None
        self.net = canopen.Network()
        try:
            self.net.connect(interface=c.interface, channel=c.channel, bitrate=int(c.bitrate))
        except Exception as e:  # python-can's errors are many; each names the bus
            self._close_sim()
            raise ValueError(f"can.interface {c.interface!r}, can.channel {c.channel!r}: "
                             f"cannot open the bus ({e})") from None
        self.nodes: list[canopen.RemoteNode] = []
        self.scales: list[c4.Scaling] = []
        self.emcy: list[str | None] = [None] * 4
        self.missed = [0] * 4  # cycles in a row without the drive's TPDOs (each a whole wait)
        self.missed_total = 0
        self.got = [0] * 4
        self.done = threading.Event()
        self.pending = 8
        self.cycle_lock = threading.Lock()
        self.halted: str | None = None  # the first fault: every drive quick-stops
        self.fresh = False  # the bring-up's last exchange is the first state (see read)
        self.states = [c4.State.NOT_READY_TO_SWITCH_ON] * 4
        self.heartbeat: canopen.network.PeriodicMessageTask | None = None
        limits = (params.supervisor.torque_limit_nm,) * 2 + \
            (params.supervisor.aux_torque_limit_nm,) * 2
        try:
            for i, node_id in enumerate(self.ids):
                self.nodes.append(self._configure(i, node_id, eds, float(limits[i]),
                                                  int(c.master_id)))
            self.heartbeat = self.net.send_periodic(0x700 + int(c.master_id), [0x05],
                                                    self.hb_s)
            for node in self.nodes:
                node.nmt.state = "OPERATIONAL"
            self._enable()
        except Exception:
            self.close()
            raise

    # -- bring-up --------------------------------------------------------------------------
    def _configure(self, i: int, node_id: int, eds: Path, limit_nm: float,
                   master_id: int) -> canopen.RemoteNode:
        node = self.net.add_node(node_id, str(eds))
        name = f"node {node_id} ({JOINTS[i]})"
        try:
            node.sdo[c4.MODES_OF_OPERATION].raw = c4.CST
            scale = scaling_of(node)
            node.sdo[0x6072].raw = min(scale.target_torque(limit_nm), 0xFFFF)
            node.sdo[0x1017].raw = round(self.hb_s * 1000)
            node.sdo[0x1016][1].raw = (master_id << 16) | round(self.hb_limit_s * 1000)
            node.sdo[0x1006].raw = round(self.dt * 1e6)
            node.rpdo.read()
            node.tpdo.read()
            self._map(node.rpdo[1], (c4.CONTROLWORD, c4.TARGET_TORQUE), 255)
            # the drive's deadline for the next command: the cell's stale limit (ms)
            node.rpdo[1].event_timer = max(1, round(self.read_wait_s * 1000))
            node.rpdo[2].enabled = False
            self._map(node.tpdo[1], (c4.STATUSWORD, c4.TORQUE_ACTUAL, c4.POSITION_ACTUAL), 1)
            self._map(node.tpdo[2], (c4.VELOCITY_ACTUAL,), 1)
            node.rpdo.save()
            node.tpdo.save()
        except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as e:
            raise ValueError(f"{name}: its bring-up by SDO failed ({e})") from None
        self.scales.append(scale)
        node.emcy.add_callback(self._on_emcy(i, name))
        for n in (1, 2):
            node.tpdo[n].add_callback(self._on_tpdo(i))
        return node

    @staticmethod
    def _map(pdo: canopen.pdo.PdoMap, objects: tuple[int, ...], trans_type: int) -> None:
        pdo.clear()
        for index in objects:
            pdo.add_variable(index)
        pdo.trans_type = trans_type
        pdo.enabled = True

    def _on_emcy(self, i: int, name: str):  # type: ignore[no-untyped-def]
        def on_emcy(err: canopen.emcy.EmcyError) -> None:
            if err.code & 0xFF00:  # (0x00xx: error reset)
                self.emcy[i] = f"EMCY 0x{err.code:04X} {err.get_desc() or ''}".strip()
        return on_emcy

    def _on_tpdo(self, i: int):  # type: ignore[no-untyped-def]
        def on_tpdo(pdo_map: canopen.pdo.PdoMap) -> None:
            with self.cycle_lock:
                self.got[i] += 1
                self.pending -= 1
                if self.pending == 0:
                    self.done.set()
        return on_tpdo

    def _exchange(self, wait_s: float) -> bool:
        """One SYNC and its TPDOs: True when all eight came within ``wait_s``."""
        with self.cycle_lock:
            self.pending, self.got = 8, [0] * 4
            self.done.clear()
        self.net.sync.transmit()
        ok = self.done.wait(wait_s)
        with self.cycle_lock:
            got = list(self.got)
        for i, n in enumerate(got):
            if n == 2:
                self.missed[i] = 0
            else:
                self.missed[i] += 1
                self.missed_total += 1
        for i, node in enumerate(self.nodes):
            if len(node.tpdo[1].data) < 2:
                continue  # no TPDO yet: the state stands
            try:
                self.states[i] = c4.state_of(int(node.tpdo[1][c4.STATUSWORD].raw))
            except c4.Cia402Error:
                pass  # a statusword that is no state: the last one stands
        return ok

    def _enable(self) -> None:
        """CiA 402's path to operation enabled, one controlword per SYNC."""
        end = time.monotonic() + ENABLE_TIMEOUT_S
        while time.monotonic() < end:
            self._exchange(0.5)
            if all(s is c4.State.OPERATION_ENABLED for s in self.states):
                self.fresh = True
                return
            for node, state in zip(self.nodes, self.states, strict=True):
                command = c4.next_command(state)
                word = command.value if command is not None else ENABLE_OPERATION
                self._send(node, word, 0)
        stuck = ", ".join(f"node {n} ({j}): {s.value}" for n, j, s in
                          zip(self.ids, JOINTS, self.states, strict=True)
                          if s is not c4.State.OPERATION_ENABLED)
        raise ValueError(f"the drives did not reach operation enabled in "
                         f"{ENABLE_TIMEOUT_S:g} s: {stuck}")

    @staticmethod
    def _send(node: canopen.RemoteNode, controlword: int, target: int) -> None:
        pdo = node.rpdo[1]
        pdo[c4.CONTROLWORD].raw = controlword
        pdo[c4.TARGET_TORQUE].raw = target
        pdo.transmit()

    # -- DriveHardware -----------------------------------------------------------------------
    def read(self) -> Encoders:
        if self.fresh:  # the mechanism's first state: the enabling exchange's answer
            self.fresh = False
        else:
            self._exchange(self.read_wait_s)
        pos, vel = [], []
        for node, scale in zip(self.nodes, self.scales, strict=True):
            pos.append(scale.angle_rad(int(node.tpdo[1][c4.POSITION_ACTUAL].raw)))
            vel.append(scale.velocity_rad_s(int(node.tpdo[2][c4.VELOCITY_ACTUAL].raw)))
        return Encoders((pos[0], pos[1]), (vel[0], vel[1]), (pos[2], pos[3]),
                        (vel[2], vel[3]))

    def write(self, torques: tuple[float, float, float, float]) -> None:
        """The torques; a drive in its own quick stop is left in it (controlword quick stop,
        not enable operation, which would resume it: CiA 402 transition 16)."""
        for node, scale, tau, state in zip(self.nodes, self.scales, torques, self.states,
                                           strict=True):
            if state is c4.State.QUICK_STOP_ACTIVE or self.halted is not None:
                self._send(node, c4.Command.QUICK_STOP.value, 0)
            else:
                self._send(node, ENABLE_OPERATION, scale.target_torque(tau))

    def fault(self) -> str | None:
        """A drive in fault (with its EMCY's text), or lost (no heartbeat, no TPDO); the
        first one latches the quick stop of every drive (``write`` commands it)."""
        if self.halted is None:
            self.halted = self._fault()
        return self.halted

    def _fault(self) -> str | None:
        now = time.time()
        for i, (node_id, joint) in enumerate(zip(self.ids, JOINTS, strict=True)):
            name = f"node {node_id} ({joint})"
            if self.states[i] in (c4.State.FAULT, c4.State.FAULT_REACTION_ACTIVE):
                return f"{name}: {self.states[i].value}" + (
                    f", {self.emcy[i]}" if self.emcy[i] else "")
            seen = self.nodes[i].nmt.timestamp
            if seen is not None and now - seen > self.hb_limit_s:
                return f"{name}: no heartbeat for {(now - seen) * 1e3:.0f} ms (lost)"
            if self.missed[i]:  # no answer within a whole read_wait_s
                return f"{name}: no TPDO for {self.missed[i]} cycles (lost)"
        return None

    def stopping(self) -> str | None:
        """A drive in its own quick stop (a lost command stream: 0x6007), with its EMCY."""
        for i, (node_id, joint) in enumerate(zip(self.ids, JOINTS, strict=True)):
            if self.states[i] is c4.State.QUICK_STOP_ACTIVE:
                return f"node {node_id} ({joint}): quick stop active, the drive's own" + (
                    f" ({self.emcy[i]})" if self.emcy[i] else "")
        return None

    def point(self) -> tuple[float, float] | None:
        """The true output point on the simulated bus (a real one does not know it)."""
        return self.sim.point() if self.sim is not None else None

    def cut_heartbeat(self) -> None:
        """Stop the master's heartbeat (what a lost master looks like to the drives)."""
        if self.heartbeat is not None:
            self.heartbeat.stop()
            self.heartbeat = None

    def disable(self) -> None:
        """Disable operation (switched on: torque-free, the encoders still read)."""
        for node in self.nodes:
            self._send(node, c4.Command.SWITCH_ON.value, 0)

    def _close_sim(self) -> None:
        if self.sim is not None:
            self.sim.close()
            self.sim = None

    def close(self) -> None:
        """Shut the drives down (ready to switch on), stop the heartbeat, leave the bus."""
        try:
            for node in self.nodes:
                self._send(node, c4.Command.SHUTDOWN.value, 0)
        except Exception:  # noqa: BLE001 (closing: the bus may be gone already)
            pass
        self.cut_heartbeat()
        self.net.disconnect()
        self._close_sim()
