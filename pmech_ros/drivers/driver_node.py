"""drive_driver: the drive driver template, a complete node around a ``DriveHardware``.

What a drive vendor's node must do (msg_docs/README.md), done once here:

* every period (``simulation.rate_hz``, a wall timer: a driver runs on its own clock) it
  applies the newest command and publishes ``joint_states`` stamped k / rate, k counted from
  activation (step 0 is the first state after activate), names ``q1 q2 phi1 phi2``, SI units,
  ``effort`` = the torque applied during the period that led to this state (the echo by which
  the cell, and ``pmech check-driver``, see whether its commands arrived in time);
* ``drive_command`` best effort, newest only (a lost sample must not hold back later ones),
  fields by name; a bad message is rejected and counted, the node keeps running;
* a command older than ``supervisor.watchdog_s`` is dropped, never an old torque held: the
  drives' own stop (core/cell.py POLICY, deadline: the joint brake on their own encoders,
  core/stop.py ``JointBrake``, then a hold at rest) until commands come again; a moving
  mechanism is not left torque-free by a lost cell. A second publisher on ``drive_command``
  is FAULT (torque-free: no command can be trusted) until re-armed
  (``rearm`` topic or ``~/rearm`` service, which answers why not); the hardware's own fault
  latches FAULT the same way;
* a lifecycle node: configure builds the hardware, activate enables it and starts step 0,
  deactivate disables it (torque-free) while the encoders keep reporting;
* ``/diagnostics`` at 2 Hz: step, latency (state out to its command in), late and missed
  fractions, rejections, FAULT.

A vendor subclasses nothing here: they write a ``DriveHardware`` (hardware.py) and start
``DriverNode(hardware=MyDrives)``; ``main`` below does that with the simulated mechanism.
"""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Callable
from typing import Any

from sensor_msgs.msg import JointState

from ..core.params import DriverNodeParams, Params
from ..core.plant import saturate
from ..core.safety import DriveGuard
from ..core.stop import JointBrake
from ..interfaces.cdr import JointStateData
from ..interfaces.layouts import ERROR, OK, DriveCommand, JointStates
from ..nodes.common import ManagedNode, run_node
from ..nodes.qos import LOOP_SUB_QOS_NEWEST
from ..rt.inbox import CommandInbox
from .hardware import DriveHardware, Encoders
from .simulated import SimulatedDrives

NAME = "drive_driver"
ZERO = (0.0, 0.0, 0.0, 0.0)
MAX_CATCH_UP = 100  # periods integrated at most in one call (a stall longer than 0.1 s)


class DriverNode(ManagedNode):
    """``hardware``: builds the drives from the cell's parameters (limits, rate; a simulation
    also its mechanism), at configure."""

    NODE_NAME = NAME
    COMMAND_QOS = LOOP_SUB_QOS_NEWEST

    def __init__(self, hardware: Callable[[Params], DriveHardware] = SimulatedDrives,
                 name: str = NAME, **kw: Any):
        self.make_hardware = hardware
        self.hw: DriveHardware | None = None
        super().__init__(name, **kw)
        assert isinstance(self.node_params, DriverNodeParams)
        self.own: DriverNodeParams = self.node_params
        self.k = -1  # the step of the newest state published; -1: not started
        self.applied = ZERO
        self.inbox = CommandInbox()  # the commands: latency, late, the newest
        self.steps = 0  # over the node's life (all runs)
        self.skipped = 0  # steps the timer came too late for: no state published
        self.stale = False  # the watchdog has dropped the commands: the drives' own stop
        self.brake: JointBrake | None = None  # that stop (from the config, at configure)
        self.rest_step: int | None = None  # the period it came to rest in
        self.stale_events: list[dict[str, int]] = []
        self.peak = ZERO  # the largest |torque| applied, per drive
        self.last_command_torque_step = -1  # the newest period with a command's torque on it
        self.started_at: float | None = None
        self.guard = DriveGuard(1)
        self.limits = (0.0, 0.0)  # main, aux (N m)
        self.pub = self.loop_publisher(JointState, "joint_states")
        # best effort, the newest only, in any timing: a driver runs on its clock, and a
        # held-back or queued command is a late one
        self.subscribe_joints("drive_command", self.on_command, self.COMMAND_QOS)
        self.offer_rearm(lambda: self.guard.rearm(self.count_publishers("drive_command")),
                         lambda: self.guard.latch.faulted)
        self.create_timer(self.dt, self.tick)
        self.create_timer(0.005, self.check_publishers)
        self.create_timer(0.5, self.diagnose)
        if not self.realtime:
            self.get_logger().warn("simulation.timing is lockstep: a drive driver runs on its "
                                   "own clock anyway (realtime)")
        self.autostart()

    # -- lifecycle -------------------------------------------------------------------------
    def configure_node(self) -> None:
        if self.hw is None:  # a re-configure keeps the mechanism (and its encoders) as is
            self.hw = self.make_hardware(self.params)
        s = self.params.supervisor
        self.limits = (float(s.torque_limit_nm), float(s.aux_torque_limit_nm))  # main, aux
        self.guard = DriveGuard(int(round(float(s.watchdog_s) * self.rate_hz)))
        self.brake = JointBrake.from_params(self.params)

    def activate_node(self) -> None:
        assert self.hw is not None
        self.hw.enable()
        if self.k < 0:
            self.k = 0
            self.started_at = None  # the first tick sets the phase: step 1 is due then
            self.publish_state()  # step 0: the run starts
        self.get_logger().info(f"drives enabled at step {self.k}")

    def cleanup_node(self) -> None:
        """Unconfigured again: silent, and the next activate starts a new run at step 0 (so a
        cell's manager can take over a driver that ran before)."""
        self.k = -1
        self.inbox.clear()
        self.get_logger().info("cleaned up: silent until activated again (at step 0)")

    def deactivate_node(self) -> None:
        if self.hw is not None:
            self.hw.disable()
        self.get_logger().warn(f"drives disabled at step {self.k} (torque-free); the encoders "
                               "keep reporting")

    def error_node(self, reason: str) -> None:
        self.guard.latch.trip(reason, self.k, time.time())
        if self.hw is not None:
            self.hw.disable()

    # -- the loop --------------------------------------------------------------------------
    def tick(self) -> None:
        """A period is over: apply the current command, read, publish the next step. The
        steps follow the wall clock, not the timer's calls: a call that came late (a busy
        machine, or a publish that blocked: Fast DDS can for 1-2 s after a peer was killed,
        docs/drivers.md) takes every period that is due, each with the command and the watchdog of
        its own step (a simulated mechanism is integrated over them, at most MAX_CATCH_UP),
        and publishes the newest. So stamps keep pace with the wall clock, and a held torque
        never outlives the watchdog in the mechanism's time. A real drive must not hold a
        torque while this process stalls: its own watchdog (an EtherCAT sync manager's, a
        CANopen heartbeat consumer) is armed in ``DriveHardware.write``'s fieldbus."""
        if self.hw is None or self.k < 0:
            return  # not started (configure, activate)
        now = time.monotonic()
        if self.started_at is None:
            self.started_at = now - self.k / self.rate_hz - self.dt
        # rounded: a call up to half a period early or late is the step it was meant for
        due = int(round((now - self.started_at) * self.rate_hz))
        if due <= self.k:
            return  # early: this step is not over yet
        why = self.hw.fault()
        if why is not None and self.guard.latch.trip(f"drive fault: {why}", self.k, time.time()):
            self.get_logger().error(f"FAULT: drive fault: {why}: torque-free until re-armed")
        try:
            for j in range(max(self.k, due - MAX_CATCH_UP), due):
                self.apply(j)
            self.skipped += due - self.k - 1
            self.steps += due - self.k
            self.k = due
            self.publish_state()
        except Exception as e:  # the hardware's error: FAULT, torque-free; the node lives on
            self.hardware_error(f"{type(e).__name__}: {e}")

    def apply(self, j: int) -> None:
        """Period j: its torques (the newest command; the drives' own brake once stale;
        zero in FAULT or inactive), clipped to the limits (the cell sends them within;
        never NaN)."""
        assert self.hw is not None
        torques = self.guard.command(j, self.inbox.newest) if self.active else ZERO
        self.watch_staleness(j)
        if self.stale and self.brake is not None and not self.guard.latch.faulted:
            e = self.hw.read()  # the state this period starts from
            main_b, aux_b = self.brake.command(e.q, e.q_dot, e.phi, e.phi_dot)
            torques = (*main_b, *aux_b)
            if self.brake.at_rest and self.rest_step is None:
                self.rest_step = j
                self.get_logger().warn(f"watchdog: at rest at step {j}, holding")
        elif any(torques):
            self.last_command_torque_step = j
        main, aux = self.limits
        self.applied = saturate(torques[:2], main) + saturate(torques[2:], aux)
        self.peak = tuple(max(p, abs(a)) for p, a in zip(self.peak, self.applied, strict=True))
        self.hw.write(self.applied)  # type: ignore[arg-type]

    def watch_staleness(self, j: int) -> None:
        """Say when the watchdog takes the torque away (and when commands come back): a
        cell that died, a link that broke. Its record is in the statistics."""
        newest = self.inbox.newest
        stale = self.active and newest is not None and \
            j - newest[0] > self.guard.watchdog_steps
        if stale and not self.stale:
            last = newest[0] if newest else -1
            # the guard drops the command in every period past last + watchdog: that one is
            # the first braked period of the mechanism, also when this call comes later (a
            # thread that was blocked resumes with the periods due; those beyond
            # MAX_CATCH_UP are never applied); ``noticed_step`` is the period this loop saw
            # it in
            braked = last + self.guard.watchdog_steps + 1
            self.stale_events.append({"last_command_step": last, "brake_step": braked,
                                      "noticed_step": j})
            self.get_logger().warn(f"watchdog: no command since step {last}: the drives' own "
                                   f"brake from step {braked} (seen at step {j}), then a hold, "
                                   "until commands come again")
        elif self.stale and not stale and self.active:
            self.get_logger().info(f"commands again from step {j}")
            if self.brake is not None:
                self.brake.reset()
            self.rest_step = None
        self.stale = stale

    def hardware_error(self, why: str) -> None:
        if self.guard.latch.trip(f"hardware: {why}", self.k, time.time()):
            self.get_logger().error(f"FAULT: hardware: {why}: torque-free until re-armed")

    def publish_state(self) -> None:
        assert self.hw is not None
        self.pub.publish(self.state_message(self.k, self.hw.read(), self.applied))
        self.inbox.state_sent(self.k, time.monotonic())

    def state_message(self, k: int, e: Encoders, applied: tuple[float, ...]) -> bytes:
        """joint_states of step k (msg_docs/): the one typed layout, interfaces/layouts.py."""
        return JointStates(k, e.q, e.q_dot, e.phi, e.phi_dot, (applied[0], applied[1]),
                           (applied[2], applied[3])).encode(self.rate_hz)

    def on_command(self, msg: JointStateData) -> None:
        command = self.decoded(DriveCommand, msg, "drive_command")
        if command is None:
            return
        self.inbox.take(command.k, command.efforts, self.k, time.monotonic())

    def check_publishers(self) -> None:
        """Two publishers on drive_command would mix commands: FAULT, torque-free."""
        why = self.guard.check(self.count_publishers("drive_command"), self.k, time.time())
        if why is not None:
            self.get_logger().error(f"FAULT: {why}: drives torque-free until re-armed")

    # -- reporting -------------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        box = self.inbox
        n = max(self.steps, 1)
        return {"steps": self.steps, "latency_ms": box.latency_ms(),
                "late_fraction": box.late / n,
                "missed_fraction": max(0, self.steps - self.skipped - box.received) / n,
                "missed_runs": box.missed_runs(self.k),
                "skipped_fraction": self.skipped / n,
                "rejected": dict(self.rejected), "fault": self.guard.latch.reason,
                "watchdog": self.stale_events, "peak_torque_nm": list(self.peak),
                "last_command_step": box.newest[0] if box.newest else None,
                "last_command_torque_step": self.last_command_torque_step,
                "rest_step": self.rest_step}

    def diagnose(self) -> None:
        s = self.stats()
        fault = self.guard.latch.reason
        self.publish_diagnostics(ERROR if fault else OK,
                                 f"FAULT: {fault}" if fault else
                                 ("running" if self.active else "drives disabled"),
                                 {"step": self.k, "latency p99 ms": s["latency_ms"]["p99"],
                                  "late fraction": s["late_fraction"],
                                  "missed fraction": s["missed_fraction"]})

    def finish(self) -> None:
        """At exit (run_nodes): torque-free, and the statistics file if asked for."""
        if self.hw is not None:
            self.hw.disable()
        if self.own.stats_file:
            with open(self.own.stats_file, "w") as fh:
                json.dump(self.stats(), fh, indent=2)


def main(hardware: Callable[[Params], DriveHardware] = SimulatedDrives) -> int:
    """The console script (``drive_driver``): the template on the simulated mechanism. A
    vendor's: ``main(hardware=MyDrives)`` (docs/drivers.md)."""
    return run_node(functools.partial(DriverNode, hardware=hardware))


if __name__ == "__main__":
    raise SystemExit(main())
