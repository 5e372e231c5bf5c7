"""A latency histogram with constant memory, for the realtime loop's measurements."""

from __future__ import annotations


class LatencyHistogram:
    """Latencies in 10 us bins up to 1 s (overflow in the last bin) and the exact maximum:
    constant memory however long the run (a list grew 31 MB in 10 min)."""

    BIN_S = 1e-5
    BINS = 100_000

    def __init__(self) -> None:
        self.counts = [0] * (self.BINS + 1)
        self.n = 0
        self.max_s = 0.0

    def append(self, dt: float) -> None:
        self.counts[min(int(dt / self.BIN_S), self.BINS)] += 1
        self.n += 1
        self.max_s = max(self.max_s, dt)

    def quantile_ms(self, f: float) -> float:
        """The f-quantile in ms, to the bin's centre (NaN when empty)."""
        if not self.n:
            return float("nan")
        target, seen = f * (self.n - 1), 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen > target:
                return (i + 0.5) * self.BIN_S * 1e3
        return self.max_s * 1e3

    def max_ms(self) -> float:
        return self.max_s * 1e3 if self.n else float("nan")
