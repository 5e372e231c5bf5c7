"""Four simulated CiA 402 drives on a CAN bus, the simulated mechanism (drivers/simulated.py)
behind them: canopen's local nodes, one per drive from its EDS file, each running the
profile's state machine (core/cia402.py ``Drive``) on the controlwords it receives.

What a drive does, as a drive in cyclic synchronous torque mode does it:

* an RPDO (controlword, target torque; transmission type 255) is obeyed when it arrives,
  the torque clamped to 0x6072 (max torque) and acting only in *operation enabled*;
* on each SYNC the mechanism moves one period with the torques the drives held through it,
  then every drive sends its TPDOs (statusword, torque actual, position actual; velocity
  actual). The simulation takes a target torque as acting from the SYNC before it (as if
  the master's computing took no time); a real drive applies it on arrival, a few hundred
  microseconds later. The mechanism's time begins with the first command after every drive
  is enabled (the loop's first period), so the state the master read before it is the
  mechanism's first, as the lockstep plant's is, however long the cell took to start;
* the master's heartbeat is consumed (0x1016): none for the consumer time, no RPDO within
  its event timer (0x1400 sub 5: the deadline the master sets, the cell's stale limit), or
  no SYNC for
  as long as the cell's drives allow a stale command stream (``supervisor.watchdog_s`` plus
  ``cell.DRIVE_GRACE_S``, as the plant node), is a lost command stream, and each drive
  reacts as 0x6007 says (3: quick stop), sending EMCY 0x8130 (heartbeat), 0x8250 (RPDO
  timeout) or 0x8100 (SYNC).
  The quick stop is the cell's joint brake on every joint (core/stop.py ``JointBrake``: the
  drives' own stop of the stop policy), which with 0x605A = 6 holds at rest. Without SYNC
  the mechanism still moves: the drives step it on their own clock, and the SYNCs that come
  after (a master catching up the periods it skipped) do not step it again;
* ``fault(i, code)`` injects an internal fault (EMCY, fault reaction, torque-free).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import canopen

from ..core import cia402 as c4
from ..core.cell import drive_stale_steps
from ..core.params import Params
from ..core.stop import JointBrake
from .simulated import SimulatedDrives

JOINTS = ("q1", "q2", "phi1", "phi2")
SYNC_COB_ID = 0x80
EMCY_HEARTBEAT, EMCY_SYNC, EMCY_RPDO_TIMEOUT = 0x8130, 0x8100, 0x8250


def scaling_of(node: canopen.LocalNode | canopen.RemoteNode) -> c4.Scaling:
    """A drive's CST scaling from its object dictionary (0x6076 rated torque, 0x608F encoder
    increments per motor revolution), by SDO for the master, locally for the drive."""
    enc = node.sdo[0x608F]
    return c4.Scaling.from_objects(int(node.sdo[c4.RATED_TORQUE].raw),
                                   int(enc[1].raw) // max(int(enc[2].raw), 1))


def default_eds() -> Path:
    return Path(__file__).with_name("eds") / "pmech_cst_drive.eds"


class SimulatedCanDrives:
    """The drives' side of the bus (a bus of its own on the same channel)."""

    def __init__(self, params: Params, interface: str, channel: str, bitrate: int,
                 eds: Path | None = None):
        c = params.can
        self.ids = [int(i) for i in c.node_ids]
        self.master_id = int(c.master_id)
        self.dt = params.dt
        # no SYNC for as long as the cell's drives allow a stale command stream (the plant
        # node's rule: core/cell.py drive_stale_steps): the drives' own stop
        self.sync_timeout_s = drive_stale_steps(params) * self.dt
        self.ahead = 0  # periods the drives' own clock stepped that SYNCs have not caught up
        self.mechanism = SimulatedDrives(params)
        self.brake = JointBrake.from_params(params)
        self.net = canopen.Network()
        self.net.connect(interface=interface, channel=channel, bitrate=bitrate,
                         receive_own_messages=False)
        self.lock = threading.RLock()
        self.nodes: list[canopen.LocalNode] = []
        self.drives: list[c4.Drive] = []
        self.targets = [0.0] * 4  # N m, the latest RPDO's, per drive
        self.applied = (0.0, 0.0, 0.0, 0.0)
        self.operational = False
        self.running = False  # the mechanism's time runs (a command came, all enabled)
        self.last_sync = 0.0
        self.scales: list[c4.Scaling] = [c4.Scaling(1.0, 1)] * 4  # (read at NMT start)
        self.limits = [0.0] * 4
        self.started: set[int] = set()
        self.rpdo_deadline_s = [0.0] * 4  # (read at NMT start; 0: not watched)
        self.last_rpdo = [0.0] * 4
        self.master_heartbeat: float | None = None
        self.lost: str | None = None  # why the command stream was judged lost
        self.periods = 0
        for node_id in self.ids:
            node = canopen.LocalNode(node_id, str(eds or default_eds()))
            self.net.add_node(node)
            od = node.object_dictionary
            drive = c4.Drive(int(od[c4.ABORT_CONNECTION_OPTION].default),
                             int(od[c4.QUICK_STOP_OPTION].default))
            self.nodes.append(node)
            self.drives.append(drive)
        self.net.subscribe(SYNC_COB_ID, self.on_sync)
        self.net.subscribe(0x700 + self.master_id, self.on_master_heartbeat)
        self.net.subscribe(0, self.on_nmt)
        for node in self.nodes:
            node.nmt.send_command(0x81)  # reset: boot-up message
            node.nmt.send_command(0x80)  # pre-operational: SDO, heartbeat (0x1017)
        for drive in self.drives:
            drive.initialised()  # transition 1
        self.stop_event = threading.Event()
        self.watch = threading.Thread(target=self._watch, name="can drives' clock", daemon=True)
        self.watch.start()

    # -- the bus's callbacks (the notifier's thread) -----------------------------------------
    def on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """NMT start of a drive (or of all: node ID 0): its PDOs from its object dictionary,
        as the master wrote them in pre-operational."""
        if len(data) < 2 or data[0] != 0x01:
            return
        with self.lock:
            for i, node in enumerate(self.nodes):
                if data[1] in (0, node.id) and i not in self.started:
                    self._start(i)
            self.operational = len(self.started) == len(self.nodes)

    def _start(self, i: int) -> None:
        node = self.nodes[i]
        node.rpdo.read()
        node.tpdo.read()
        self.scales[i] = scaling_of(node)
        self.limits[i] = self.scales[i].torque_nm(int(node.sdo[0x6072].raw))
        node.rpdo[1].add_callback(self._rpdo_of(i))
        # RPDO 1's event timer (0x1400 sub 5, ms): the deadline for the next command
        self.rpdo_deadline_s[i] = (node.rpdo[1].event_timer or 0) / 1000.0
        self.started.add(i)

    def _rpdo_of(self, i: int):  # type: ignore[no-untyped-def]
        drive, scale, limit = self.drives[i], self.scales[i], self.limits[i]

        def on_rpdo(pdo_map: canopen.pdo.PdoMap) -> None:
            with self.lock:
                if not self.running and all(d.state is c4.State.OPERATION_ENABLED
                                            for d in self.drives):
                    self.running = True  # a command to enabled drives: the time begins
                    self.last_sync = time.monotonic()  # (the SYNC watchdog's too)
                    self.last_rpdo = [self.last_sync] * 4
                self.last_rpdo[i] = time.monotonic()
                drive.controlword(int(pdo_map[c4.CONTROLWORD].raw))
                tau = scale.torque_nm(int(pdo_map[c4.TARGET_TORQUE].raw))
                self.targets[i] = max(-limit, min(limit, tau))
        return on_rpdo

    def on_master_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self.master_heartbeat = time.monotonic()

    def on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self.lock:
            self.last_sync = time.monotonic()
            if not self.operational:
                return
            self._check_master(self.last_sync)
            if self.ahead > 0:
                self.ahead -= 1  # the drives' own clock already moved this period
            elif self.running:
                self._step()
            self._transmit()
            for d in self.drives:  # a fault reaction is torque-free at once: one cycle long
                d.reaction_done()

    # -- the drives ------------------------------------------------------------------------
    def consumer_time_s(self, i: int) -> float:
        """0x1016 sub 1 of drive i: the master's heartbeat, (node ID << 16) | ms."""
        raw = int(self.nodes[i].sdo[0x1016][1].raw)
        return (raw & 0xFFFF) / 1000.0 if raw >> 16 == self.master_id else 0.0

    def _check_master(self, now: float) -> None:
        if self.lost is not None or not self.running:
            return
        limit = self.consumer_time_s(0)
        if limit > 0 and (self.master_heartbeat is None or
                          now - self.master_heartbeat > limit):
            self._lose(f"no heartbeat from the master for {limit * 1e3:.0f} ms",
                       EMCY_HEARTBEAT)
            return
        for deadline, last in zip(self.rpdo_deadline_s, self.last_rpdo, strict=True):
            if deadline > 0 and now - last > deadline:
                self._lose(f"no RPDO for {(now - last) * 1e3:.0f} ms", EMCY_RPDO_TIMEOUT)
                return

    def _lose(self, why: str, code: int) -> None:
        self.lost = why
        for node, drive in zip(self.nodes, self.drives, strict=True):
            drive.communication_lost()
            node.emcy.send(code)

    def fault(self, i: int, code: int = 0x2310) -> None:
        """An internal fault of drive i (default 0x2310: continuous over-current)."""
        with self.lock:
            self.drives[i].fault(code)
            self.nodes[i].sdo[c4.ERROR_CODE].raw = code
            self.nodes[i].emcy.send(code, register=0x01)

    def _step(self) -> None:
        enc = self.mechanism.read()
        braking = any(d.holding for d in self.drives)
        if braking:
            main, aux = self.brake.command(enc.q, enc.q_dot, enc.phi, enc.phi_dot)
            stop = (*main, *aux)
            if self.brake.at_rest:
                for d in self.drives:
                    d.at_rest()
        tau = []
        for i, d in enumerate(self.drives):
            if d.holding:
                tau.append(stop[i])
            elif c4.torque_allowed(d.state):
                tau.append(self.targets[i])
            else:
                tau.append(0.0)
        self.applied = (tau[0], tau[1], tau[2], tau[3])
        self.mechanism.write(self.applied)
        self.periods += 1

    def _transmit(self) -> None:
        enc = self.mechanism.read()
        angles = (*enc.q, *enc.phi)
        rates = (*enc.q_dot, *enc.phi_dot)
        for i, (node, drive) in enumerate(zip(self.nodes, self.drives, strict=True)):
            scale = self.scales[i]
            t1, t2 = node.tpdo[1], node.tpdo[2]
            t1[c4.STATUSWORD].raw = drive.statusword
            t1[c4.TORQUE_ACTUAL].raw = scale.target_torque(self.applied[i])
            t1[c4.POSITION_ACTUAL].raw = scale.counts(angles[i])
            t2[c4.VELOCITY_ACTUAL].raw = scale.counts(rates[i])
            t1.transmit()
            t2.transmit()

    # -- the drives' own clock: a lost SYNC -------------------------------------------------
    def _watch(self) -> None:
        while not self.stop_event.wait(min(0.01, 2 * self.dt)):
            with self.lock:
                if not self.running:
                    continue
                now = time.monotonic()
                self._check_master(now)
                late = now - self.last_sync
                if late <= self.sync_timeout_s:
                    continue
                if self.lost is None:
                    self._lose(f"no SYNC for {late * 1e3:.0f} ms", EMCY_SYNC)
                n = int(late / self.dt)  # the time that passed, braking
                for _ in range(n):
                    self._step()
                self.ahead += n
                self.last_sync = now

    def point(self) -> tuple[float, float]:
        with self.lock:
            return self.mechanism.point()

    def close(self) -> None:
        self.stop_event.set()
        self.watch.join()
        for node in self.nodes:
            node.nmt.stop_heartbeat()
        self.net.disconnect()
