"""Drives in the loop's own thread, as ros2_control hosts its hardware: one thread runs, each
period, read -> controller -> supervisor -> write on a ``DriveHardware`` in this process,
with the cell's decisions (core/faults.py ``FaultLoop.period``: the same objects, the same
stop policy as the offline loop and the ROS nodes). No message is on that path.

Timing is a controller manager's (rt/periodic.py): periods from an absolute clock; a
wake-up later than a whole period is an overrun, the periods it covered are skipped (the
drives hold their last command through them, as any drive does, and the deadline rules of
the stop policy judge them); the garbage collector is frozen before the first period
(rt/env.py ``tame_gc``). What each period leaves for the record (its joint state) goes to a
writer thread through a queue, never written on the loop thread.

With ``SimulatedDrives`` and a clock that never overruns, a run equals ``pmech simulate``
bit for bit (tests/test_host.py); on a real clock it equals it as long as no period was
skipped.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from ..core.cell import DEADLINE, DRIVE_FAULT
from ..core.faults import FaultLoop
from ..core.params import Params
from ..core.plant import JointSample
from ..core.supervisor import Command
from ..rt.histogram import LatencyHistogram
from ..rt.periodic import PeriodClock
from .hardware import DriveHardware

Record = Callable[[int, JointSample], None]


class LoopHost:
    """``run()`` until the run's last period (and a stop's rest after it)."""

    def __init__(self, params: Params, hardware: DriveHardware, clock: PeriodClock,
                 record: Record | None = None,
                 point: Callable[[], tuple[float, float] | None] | None = None):
        """``point``: the true output point, if the hardware knows it (a simulation);
        otherwise the record has the point estimated from both encoder sets."""
        self.cell = FaultLoop(params, [])
        self.hw, self.clock, self.record, self.point = hardware, clock, record, point
        self.dt = self.cell.dt
        self.effort = (0.0, 0.0, 0.0, 0.0)  # applied during the period before
        self.near = self.cell.loop.reference(0).x  # where the estimate starts looking
        self.compute = LatencyHistogram()  # read to write, per computed period
        self.periods = 0

    def sample(self, k: int) -> JointSample:
        enc = self.hw.read()
        x = self.point() if self.point is not None else None
        if x is None:
            model = self.cell.loop.model
            x = model.estimate_point(*model.true_angles(enc.q), *enc.phi, *self.near)
        self.near = x
        return JointSample(k * self.dt, enc.q, enc.q_dot, enc.phi, enc.phi_dot, x, (0.0, 0.0),
                           (self.effort[0], self.effort[1]), (self.effort[2], self.effort[3]))

    def _period(self, k: int, computing: bool) -> list[float]:
        js = self.sample(k)
        if self.cell.hw_stop is None:  # the drives' own decisions come first
            why = self.hw.fault()
            if why is not None:
                self.cell.hardware_stop(k, js, DRIVE_FAULT, why)
            else:
                why = self.hw.stopping()
                if why is not None:
                    self.cell.hardware_stop(k, js, DEADLINE, why)
        applied, row = self.cell.period(k, js, computing)
        self.write(applied)
        if self.record is not None:
            self.record(k, js)
        self.periods += 1
        return row

    def write(self, cmd: Command) -> None:
        self.effort = (*cmd.main, *cmd.aux)
        self.hw.write(self.effort)

    def run(self, progress: Callable[[int, int], None] | None = None
            ) -> tuple[dict[str, Any], np.ndarray]:
        rows: list[list[float]] = []
        n = self.cell.loop.n_steps
        while True:
            wake = self.clock.wait()
            for j in wake.skipped:  # overrun: the drives held their last command
                if not self.cell.more(j):
                    break
                rows.append(self._period(j, computing=False))
            if not self.cell.more(wake.k):
                break
            t0 = self.clock.now_ns()
            rows.append(self._period(wake.k, computing=True))
            self.compute.append((self.clock.now_ns() - t0) / 1e9)
            if progress is not None:
                progress(min(wake.k, n), n)
        summary, series = self.cell.summary(np.array(rows))
        summary["cell"] = {"layout": "loop", "loop": self.loop_figures()}
        return summary, series

    def loop_figures(self) -> dict[str, Any]:
        """summary.json's ``cell.loop``."""
        c = self.clock
        return {"rate_hz": 1e9 / c.period_ns, "periods": self.periods,
                "overruns": c.overruns, "skipped_periods": c.skipped,
                "jitter_p99_ms": c.jitter.quantile_ms(0.99), "jitter_max_ms": c.jitter.max_ms(),
                "compute_p99_ms": self.compute.quantile_ms(0.99),
                "compute_max_ms": self.compute.max_ms()}


class RecordWriter:
    """The record's writer thread: ``put`` from the loop thread (a queue append), the
    writing here (``write(k, js)``: a bag writer's)."""

    def __init__(self, write: Record):
        self.q: queue.SimpleQueue[tuple[int, JointSample] | None] = queue.SimpleQueue()
        self.write = write
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._drain, name="record writer", daemon=True)
        self.thread.start()

    def put(self, k: int, js: JointSample) -> None:
        self.q.put((k, js))

    def _drain(self) -> None:
        while True:
            item = self.q.get()
            if item is None:
                return
            try:
                self.write(*item)
            except BaseException as e:  # kept, and raised by close: nothing lost silently
                self.error = e
                return

    def close(self) -> None:
        self.q.put(None)
        self.thread.join()
        if self.error is not None:
            raise self.error
