"""The drive side's receipt of drive commands in realtime (the plant node and the drive
driver template): when each step's state went out, the latency of each step's command, how
many came, how many after their step had begun (applied a period late: zero-order hold),
and the newest one. Pure: the node passes the clock in."""

from __future__ import annotations

from .histogram import LatencyHistogram

Command = tuple[int, tuple[float, ...]]  # (step, efforts)


class CommandInbox:
    KEEP = 1000  # steps whose send time is remembered (a command older than that is void)

    def __init__(self) -> None:
        self.sent: dict[int, float] = {}
        self.latencies = LatencyHistogram()
        self.received = self.late = 0
        self.newest: Command | None = None

    def state_sent(self, k: int, t: float) -> None:
        self.sent[k] = t
        self.sent.pop(k - self.KEEP, None)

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
        self.sent.clear()
        self.newest = None
