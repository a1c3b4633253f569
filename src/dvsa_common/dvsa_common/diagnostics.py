"""What the nodes report on ``/diagnostics`` (diagnostic_msgs, as ROS drivers do), and its parts.

Values are formatted as ROS tools show them; the bounded counters behind them live with the pure
cores that keep them (e.g. ``dvsa_sim.latency``).
"""
from __future__ import annotations

from typing import Mapping, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

# Levels are one byte (uint8 'byte' in the .msg): b'\x00' OK, b'\x01' WARN, b'\x02' ERROR.
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
HARDWARE_ID = "dvsa (emulated)"


def status(name: str, level: bytes, message: str, values: Mapping[str, object]) -> DiagnosticStatus:
    """One DiagnosticStatus; values are formatted as ROS tools show them (strings)."""
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=HARDWARE_ID,
                            values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])


def report(name: str, problems: Sequence[str], ok_message: str, values: Mapping[str, object]) -> DiagnosticStatus:
    """WARN naming every problem ("; "-joined), or OK with ``ok_message`` when there is none."""
    return status(name, WARN if problems else OK, "; ".join(problems) or ok_message, values)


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
