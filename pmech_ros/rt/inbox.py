"""The drive side's receipt of drive commands in realtime (the plant node and the drive
driver template): when each step's state went out, the latency of each step's command, how
many came, how many after their step had begun (applied a period late: zero-order hold),
which never came (as runs of consecutive steps: a start-up gap and a process's stall look
different), and the newest one. Pure: the node passes the clock in."""

from __future__ import annotations

from .histogram import LatencyHistogram

Command = tuple[int, tuple[float, ...]]  # (step, efforts)


class CommandInbox:
    KEEP = 1000  # steps whose send time is remembered (a command older than that is void)
    RUNS = 50  # runs of missed steps kept (the first ones; the count goes on)

    def __init__(self) -> None:
        self.sent: dict[int, float] = {}
        self.latencies = LatencyHistogram()
        self.received = self.late = 0
        self.newest: Command | None = None
        self.gone: list[list[int]] = []  # [first, last] steps whose command never came

    def state_sent(self, k: int, t: float) -> None:
        self.sent[k] = t
        while (old := next(iter(self.sent))) <= k - self.KEEP:  # in step order; k ends it
            del self.sent[old]  # never answered: missed for good
            self._missed(self.gone, old)

    @classmethod
    def _missed(cls, runs: list[list[int]], k: int) -> None:
        if runs and runs[-1][1] == k - 1:
            runs[-1][1] = k
        elif len(runs) < cls.RUNS:
            runs.append([k, k])

    def missed_runs(self, before: int) -> list[list[int]]:
        """The runs of steps, up to ``before`` (not included: a newer command may still be
        on its way), whose command never came: [first, last] each, the first RUNS of them."""
        runs = [list(r) for r in self.gone]
        for k in sorted(s for s in self.sent if s < before):
            self._missed(runs, k)
        return runs

    def take(self, k: int, efforts: tuple[float, ...], current_k: int, t: float) -> bool:
        """Step k's command arrived at ``t`` while step ``current_k`` runs; False for a
        repeat, a step long gone, or a step that is not one of ours."""
        sent = self.sent.pop(k, None)
        if sent is None:
            return False
        self.latencies.append(t - sent)
        self.received += 1
        if k != current_k:
            self.late += 1  # the next period began first: applied one period late (held)
        if self.newest is None or k > self.newest[0]:
            self.newest = (k, efforts)
        return True

    def latency_ms(self) -> dict[str, float]:
        """State out to command in: p50, p99, max (ms), as the statistics files give it."""
        q = self.latencies.quantile_ms
        return {"p50": q(0.5), "p99": q(0.99), "max": self.latencies.max_ms()}

    def clear(self) -> None:
        """A run is over (the counts go on over the node's life): its steps still waiting,
        but the newest, are missed."""
        self.gone = self.missed_runs(max(self.sent, default=0))
        self.sent.clear()
        self.newest = None
