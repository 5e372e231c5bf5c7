"""A guard for SCHED_FIFO (``realtime_priority`` > 0): FIFO threads that never block starve
everything of lower priority. On 2 cores 600 s realtime soaks ended so, twice: after a while
the plant's and the controller's main threads and their Fast DDS writer threads (reliable
repairs to a recorder that could no longer keep up) took both cores for good, and the
recorder and the launcher (normal scheduling) got only the kernel's real-time throttling.

The guard keeps a canary: a normal-priority thread of its process that wakes every 10 ms.
When the canary cannot run for ``starved_s`` in each of ``windows`` windows in a row while
the guarded processes have FIFO threads, normal threads are starving: the guard puts every
thread of those processes back on normal scheduling, once, and says why (a slower loop is
better than a
machine nobody can stop). The guard itself runs at the highest FIFO priority (it sleeps
between samples) so that it gets to run. Linux only, no rclpy.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable

from .proc import thread_cpu_s, thread_ids

# what a node logs when its guard acted (the launcher looks for it in the node logs)
DROPPED = "dropped, back to normal scheduling"


def fifo_allowed() -> bool:
    """Can a child process of this one get SCHED_FIFO (as the loop nodes ask)?"""
    import subprocess
    import sys
    try:
        probe = subprocess.run([sys.executable, "-c", "import os; os.sched_setscheduler(0, "
                                "os.SCHED_FIFO, os.sched_param(1))"], capture_output=True)
    except OSError:
        return False
    return probe.returncode == 0


def is_fifo(tid: int) -> bool:
    try:
        return os.sched_getscheduler(tid) == os.SCHED_FIFO
    except OSError:
        return False


def demote_all(pids: list[int | str]) -> None:
    """Every thread of ``pids`` back on SCHED_OTHER."""
    for tid in (t for pid in pids for t in thread_ids(pid)):
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


class FifoGuard(threading.Thread):
    """Start once SCHED_FIFO is applied; ``on_demote(reason)`` is called (from this thread)
    when it had to put the processes back on normal scheduling. ``pids``: the processes it
    guards (default: its own). A guard in the process it guards needs that process's GIL,
    which a thread stuck in C++ (a blocked publish) may never give up: so the launcher, with
    a GIL of its own, also guards all the cell's processes."""

    def __init__(self, on_demote: Callable[[str], None], pids: list[int] | None = None,
                 labels: dict[int | str, str] | None = None, window_s: float = 1.0,
                 starved_s: float = 0.2, windows: int = 3):
        super().__init__(name="pmech_fifo_guard", daemon=True)
        self.on_demote = on_demote
        self.pids: list[int | str] = list(pids) if pids else ["self"]
        self.labels = labels
        self.window_s = window_s
        self.starved_s = starved_s
        self.windows = windows
        self.stopped = threading.Event()
        self.demoted: str | None = None
        self._beat = time.monotonic()
        self._worst_gap = 0.0
        self._canary = threading.Thread(target=self._chirp, name="pmech_fifo_canary",
                                        daemon=True)

    def _chirp(self) -> None:
        """Normal scheduling (set explicitly: threads inherit the creator's policy)."""
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass
        while not self.stopped.is_set():
            now = time.monotonic()
            self._worst_gap = max(self._worst_gap, now - self._beat)
            self._beat = now
            time.sleep(0.01)

    def run(self) -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(
                os.sched_get_priority_max(os.SCHED_FIFO)))
        except OSError:
            pass  # then it relies on the kernel's real-time throttling to get to run
        self._canary.start()
        me = {threading.get_native_id(), self._canary.native_id}
        # the threads' CPU is read only once the canary has starved: reading it for every
        # thread (0.3-0.6 ms for 15 threads, with this process's GIL) each window held the
        # loop's thread, at FIFO 99, once a second
        before: dict[int, tuple[str, float]] | None = None
        t_before = time.monotonic()
        strikes = 0
        while not self.stopped.wait(self.window_s):
            t = time.monotonic()
            gap = max(self._worst_gap, t - self._beat)
            self._worst_gap = 0.0
            if gap <= self.starved_s:
                strikes, before = 0, None
                continue
            now = thread_cpu_s(self.pids, self.labels)
            fifo = {tid for tid in now if tid not in me and is_fifo(tid)}
            span = max(t - t_before, 1e-3)  # (throttled, it may wake late)
            busy = {tid: (name, (cpu - before[tid][1]) / span if before and tid in before
                          else 0.0) for tid, (name, cpu) in now.items() if tid in fifo}
            before, t_before = now, t
            strikes = strikes + 1 if fifo else 0
            if strikes >= self.windows:
                demote_all(self.pids)
                top = sorted(busy.values(), key=lambda nf: -nf[1])[:4]
                self.demoted = (f"normal threads starved for {self.windows} windows of "
                                f"{self.window_s:g} s (a 10 ms canary waited up to "
                                f"{gap:.2f} s); busiest FIFO threads: "
                                + ", ".join(f"'{n}' {f:.0%}" for n, f in top))
                self.on_demote(self.demoted)
                self.stopped.set()
                return

    def stop(self) -> None:
        self.stopped.set()
