"""A guard for SCHED_FIFO (``realtime_priority`` > 0): FIFO threads that never block starve
everything of lower priority. On 2 cores a 600 s realtime soak ended so: the plant's main
thread and a Fast DDS writer thread of the same process spun at 100 % for 15 min, and the
recorder and the launcher (normal scheduling) got only the kernel's 5 % real-time throttling.

The guard samples its process's threads' CPU time from /proc. When the process's FIFO threads
together keep more than ``busy_fraction`` of all the cores for ``windows`` windows in a row,
it puts every thread of the process back on normal scheduling, once, and says why: a slower
loop is better than a machine nobody can stop. It runs itself at the highest FIFO priority
(it sleeps between samples), so that it gets to run. Linux only, no rclpy.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable


def thread_cpu_s() -> dict[int, tuple[str, float]]:
    """tid -> (thread name, user + system CPU seconds) of every thread of this process."""
    tick = os.sysconf("SC_CLK_TCK")
    out: dict[int, tuple[str, float]] = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                stat = f.read()
        except OSError:
            continue  # the thread has just ended
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()  # from field 3 (state) on
        out[int(tid)] = (name, (int(fields[11]) + int(fields[12])) / tick)
    return out


def is_fifo(tid: int) -> bool:
    try:
        return os.sched_getscheduler(tid) == os.SCHED_FIFO
    except OSError:
        return False


def demote_all() -> None:
    """Every thread of this process back on SCHED_OTHER."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setscheduler(int(tid), os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass


class FifoGuard(threading.Thread):
    """Start once SCHED_FIFO is applied; ``on_demote(reason)`` is called (from this thread)
    when it had to put the process back on normal scheduling."""

    def __init__(self, on_demote: Callable[[str], None], window_s: float = 1.0,
                 busy_fraction: float = 0.9, windows: int = 3):
        super().__init__(name="pmech_fifo_guard", daemon=True)
        self.on_demote = on_demote
        self.window_s = window_s
        self.busy_fraction = busy_fraction
        self.windows = windows
        self.cores = len(os.sched_getaffinity(0))
        self.stopped = threading.Event()
        self.demoted: str | None = None

    def run(self) -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(
                os.sched_get_priority_max(os.SCHED_FIFO)))
        except OSError:
            pass  # then it relies on the kernel's real-time throttling to get to run
        me = threading.get_native_id()
        before = thread_cpu_s()
        strikes = 0
        while not self.stopped.wait(self.window_s):
            now = thread_cpu_s()
            busy = {tid: (name, (cpu - before[tid][1]) / self.window_s)
                    for tid, (name, cpu) in now.items()
                    if tid in before and tid != me and is_fifo(tid)}
            before = now
            total = sum(f for _, f in busy.values())
            strikes = strikes + 1 if total > self.busy_fraction * self.cores else 0
            if strikes >= self.windows:
                demote_all()
                top = sorted(busy.values(), key=lambda nf: -nf[1])[:3]
                self.demoted = (f"SCHED_FIFO threads kept {total:.2f} of {self.cores} cores "
                                f"for {self.windows * self.window_s:g} s ("
                                + ", ".join(f"'{n}' {f:.0%}" for n, f in top) + ")")
                self.on_demote(self.demoted)
                return

    def stop(self) -> None:
        self.stopped.set()
