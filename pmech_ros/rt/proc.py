"""Per-process and per-thread accounting from /proc (Linux): CPU seconds and resident memory."""

from __future__ import annotations

import os
from pathlib import Path


def _stat_fields(path: str) -> list[str]:
    """Fields of a /proc/<id>/stat from field 3 (state) on: the command name, in parentheses,
    may hold spaces and parentheses itself, so split after its last ')'."""
    with open(path) as f:
        stat = f.read()
    return stat[stat.rindex(")") + 2:].split()


def cpu_s(pid: int | str) -> float:
    """User + system CPU seconds of process ``pid`` (OSError once it has ended)."""
    fields = _stat_fields(f"/proc/{pid}/stat")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def steal_s() -> float:
    """CPU seconds the hypervisor has taken from this virtual machine since boot, all CPUs
    (/proc/stat's steal column; 0 where there is none): a run whose loop stalled while it
    grew did not stall by itself."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0
    except (OSError, ValueError):
        return 0.0


def rss_mb(pid: int | str) -> float:
    """Resident memory of process ``pid`` in MB (OSError once it has ended)."""
    with open(f"/proc/{pid}/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def thread_ids(pid: int | str) -> list[int]:
    """The threads of process ``pid`` ("self": this one); [] once it has ended."""
    try:
        return [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return []  # the process has ended


def thread_cpu_s(pids: list[int | str], labels: dict[int | str, str] | None = None
                 ) -> dict[int, tuple[str, float]]:
    """tid -> ("label/thread name", user + system CPU seconds) of every thread of ``pids``."""
    tick = os.sysconf("SC_CLK_TCK")
    out: dict[int, tuple[str, float]] = {}
    for pid, tid in ((p, t) for p in pids for t in thread_ids(p)):
        try:
            with open(f"/proc/{tid}/stat") as f:
                stat = f.read()
        except OSError:
            continue  # the thread has just ended
        name = f"{(labels or {}).get(pid, pid)}/{stat[stat.index('(') + 1:stat.rindex(')')]}"
        fields = stat[stat.rindex(")") + 2:].split()
        out[int(tid)] = (name, (int(fields[11]) + int(fields[12])) / tick)
    return out


def cpu_model() -> str:
    """The CPU's model name ('unknown' where /proc/cpuinfo does not say)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def progress_of(log: Path) -> int:
    """The last step a node logged as ``progress k/n`` (the plant does, every so often), 0
    before the first: how far a cell run has come, from its log file alone."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return 0
    i = text.rfind("progress ")
    if i < 0:
        return 0
    try:
        return int(text[i + 9:].split("/")[0])
    except ValueError:
        return 0
