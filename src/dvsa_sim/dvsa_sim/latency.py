"""Closed-loop latency in bounded memory (pure): a fixed-bin histogram, never a list.

An emulator left running for hours must not grow, so latencies go into fixed bins.
"""
from __future__ import annotations

import numpy as np


class LatencyHistogram:
    """Latencies [s] in fixed bins up to ``limit`` (one overflow bin beyond); percentiles from bins.

    ``resolution`` 10 us over 0..50 ms is 5000 counters: constant memory for any run length.
    """

    def __init__(self, resolution: float = 1e-5, limit: float = 0.05) -> None:
        self.resolution = resolution
        self.counts = np.zeros(int(round(limit / resolution)) + 1, dtype=np.int64)
        self.total = 0
        self.maximum = 0.0

    def add(self, latency: float) -> None:
        i = min(max(int(latency / self.resolution), 0), len(self.counts) - 1)
        self.counts[i] += 1
        self.total += 1
        if latency > self.maximum:
            self.maximum = latency

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile [s], to the bin's upper edge; NaN when empty."""
        if not self.total:
            return float("nan")
        i = int(np.searchsorted(np.cumsum(self.counts), q / 100.0 * self.total))
        if i >= len(self.counts) - 1:  # the overflow bin: all we know is the maximum
            return self.maximum
        return min((i + 1) * self.resolution, self.maximum)


class LatencyTracker:
    """Closed-loop latency of the plant: a command's arrival minus the publish of the state it answers.

    The publish times of the last ``ring`` states are kept (4 s at 1 kHz) to look a command's
    stamp up in O(1); the histograms cover the whole run and the window since :meth:`new_window`.
    """

    def __init__(self, dt: float, ring: int = 4096) -> None:
        self.dt_ns = int(round(dt * 1e9))
        self._stamp = np.full(ring, -1, dtype=np.int64)
        self._time = np.zeros(ring)
        self.published = 0
        self.commands = 0  # commands answering a state we published
        self.total = LatencyHistogram()
        self.window = LatencyHistogram()

    def state_published(self, stamp_ns: int, now: float) -> None:
        self.published += 1
        i = (stamp_ns // self.dt_ns) % len(self._stamp)
        self._stamp[i], self._time[i] = stamp_ns, now

    def command_arrived(self, stamp_ns: int, now: float) -> None:
        i = (stamp_ns // self.dt_ns) % len(self._stamp)
        if self._stamp[i] == stamp_ns:
            self.commands += 1
            latency = now - self._time[i]
            self.total.add(latency)
            self.window.add(latency)

    def new_window(self) -> None:
        self.window = LatencyHistogram()
