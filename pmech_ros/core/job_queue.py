"""The cell's job queue as state: jobs in, one at a time out, each ending done, failed or
canceled with its reason (nodes/job_queue_node.py puts it on ROS topics and services).

A job is checked when it is submitted (readable, planned, every point reachable): a job
that cannot run fails at once, naming the line or entity, and never reaches the cell. The
queue itself never loses a job it accepted: each one ends in exactly one final state.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

QUEUED, RUNNING, DONE, FAILED, CANCELED = "queued", "running", "done", "failed", "canceled"
FINAL = (DONE, FAILED, CANCELED)


@dataclass
class Entry:
    """One job: its id (1, 2, ... in submission order), file, state, progress 0..1, the
    result (``summary.json`` "result", or why it failed or was canceled) and its folder."""

    id: int
    file: str
    state: str = QUEUED
    progress: float = 0.0
    result: str = ""
    out: str = ""
    steps: int = 0  # the job's loop steps, as planned at submission
    figures: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.id, "file": self.file, "state": self.state,
                "progress": self.progress, "result": self.result, "out": self.out,
                "steps": self.steps, **self.figures}


class JobQueue:
    """Submission order; ``check(file) -> steps`` raises ValueError with the reason for a
    job that cannot run. ``on_change(entry)`` is told of every change of state."""

    def __init__(self, check: Callable[[str], int],
                 on_change: Callable[[Entry], None] = lambda e: None):
        self.check = check
        self.on_change = on_change
        self.entries: list[Entry] = []
        self.waiting: deque[Entry] = deque()
        self.running: Entry | None = None
        self.cancel_requested = False

    def submit(self, file: str) -> Entry:
        entry = Entry(len(self.entries) + 1, file)
        self.entries.append(entry)
        try:
            entry.steps = self.check(file)
        except ValueError as e:
            return self._end(entry, FAILED, f"refused: {e}")
        self.waiting.append(entry)
        self.on_change(entry)
        return entry

    def start_next(self) -> Entry | None:
        """The next job, now running (None: none waits, or one runs already)."""
        if self.running is not None or not self.waiting:
            return None
        entry = self.running = self.waiting.popleft()
        entry.state = RUNNING
        self.cancel_requested = False
        self.on_change(entry)
        return entry

    def progress(self, fraction: float) -> None:
        if self.running is not None:
            fraction = min(max(fraction, 0.0), 1.0)
            if fraction != self.running.progress:
                self.running.progress = fraction
                self.on_change(self.running)

    def finish(self, ok: bool, result: str, figures: dict[str, Any] | None = None) -> Entry:
        """The running job ended: done (ok), canceled (a cancel was asked), else failed."""
        entry = self.running
        if entry is None:
            raise RuntimeError("no job is running")
        self.running = None
        entry.figures = dict(figures or {})
        if ok:
            entry.progress = 1.0
        state = DONE if ok else CANCELED if self.cancel_requested else FAILED
        return self._end(entry, state, result)

    def cancel(self) -> tuple[bool, str]:
        """Ask the running job to stop (the cell stops it under control)."""
        if self.running is None:
            return False, "no job is running"
        if self.cancel_requested:
            return True, f"job {self.running.id} is already being canceled"
        self.cancel_requested = True
        return True, f"job {self.running.id} ({self.running.file}): controlled stop requested"

    def clear(self) -> tuple[bool, str]:
        """Drop every job still waiting (each ends canceled)."""
        n = len(self.waiting)
        while self.waiting:
            self._end(self.waiting.popleft(), CANCELED, "canceled before it started (clear)")
        return True, f"{n} waiting job(s) canceled"

    def _end(self, entry: Entry, state: str, result: str) -> Entry:
        entry.state, entry.result = state, result
        self.on_change(entry)
        return entry
