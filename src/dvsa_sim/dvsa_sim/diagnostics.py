"""What the nodes report on ``/diagnostics`` (diagnostic_msgs, as ROS drivers do), and its parts.

Counters and latencies are kept in bounded structures so an emulator left running for hours does
not grow: latency goes into a fixed-bin histogram, never into a list.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

# Levels are one byte (uint8 'byte' in the .msg): b'\x00' OK, b'\x01' WARN, b'\x02' ERROR.
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
HARDWARE_ID = "dvsa (emulated)"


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


def status(name: str, level: bytes, message: str, values: Mapping[str, object]) -> DiagnosticStatus:
    """One DiagnosticStatus; values are formatted as ROS tools show them (strings)."""
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=HARDWARE_ID,
                            values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])


def array(stamp, *statuses: DiagnosticStatus) -> DiagnosticArray:
    msg = DiagnosticArray(status=list(statuses))
    msg.header.stamp = stamp
    return msg


def values_of(msg: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in msg.values}


def _text(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
