"""Clutch plans: the bits in effect now and the switches still to come (pure, no ROS).

The clutch manager publishes a plan; the plant and the controllers evaluate the same plan at
each step's time, so a scheduled switch lands on the same step everywhere.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

from dvsa_common.stamps import to_ns

from .errors import InvalidScheduleError
from .model import check_bits

MAX_SCHEDULE_ENTRIES = 1000
LATEST_TIME = float(2**31 - 1)  # [s] the last second builtin_interfaces/Time (int32 sec) can carry


@dataclass(frozen=True)
class ClutchPlan:
    """``bits`` from time ``since`` [s] on, then ``schedule`` = ((t_i, bits_i), ...), t strictly increasing."""

    bits: int
    since: float = 0.0
    schedule: tuple[tuple[float, int], ...] = ()

    def bits_at(self, t: float, tolerance: float = 0.0) -> int:
        """The bits in effect at ``t``; a switch within ``tolerance`` before t counts as passed."""
        current = self.bits
        for when, bits in self.schedule:
            if when <= t + tolerance:
                current = bits
            else:
                break
        return current

    def advanced(self, t: float, tolerance: float = 0.0) -> "ClutchPlan":
        """The same plan with the switches at or before ``t`` folded into ``bits``."""
        passed = [(w, b) for w, b in self.schedule if w <= t + tolerance]
        if not passed:
            return self
        rest = tuple((w, b) for w, b in self.schedule if w > t + tolerance)
        return ClutchPlan(passed[-1][1], passed[-1][0], rest)


def validate_schedule(times: Sequence[float], bits: Sequence[int], now: float,
                      tolerance: float = 0.0) -> tuple[tuple[float, int], ...]:
    """Check a stiffness schedule and return it as ((t, bits), ...), or raise InvalidScheduleError.

    ``times`` [s, graph clock] must be finite, at most LATEST_TIME, strictly increasing and not before ``now``.
    """
    if len(times) == 0:
        raise InvalidScheduleError("empty schedule: give at least one (time, bits) pair")
    if len(times) != len(bits):
        raise InvalidScheduleError(f"{len(times)} times but {len(bits)} bits: they must pair up")
    if len(times) > MAX_SCHEDULE_ENTRIES:
        raise InvalidScheduleError(f"{len(times)} entries: at most {MAX_SCHEDULE_ENTRIES} per schedule")
    for i, t in enumerate(times):
        if not math.isfinite(t):
            raise InvalidScheduleError(f"times[{i}] = {t} is not finite")
        if t > LATEST_TIME:
            raise InvalidScheduleError(f"times[{i}] = {t} s is beyond the graph clock's range (at most {LATEST_TIME:.0f} s)")
        if i and t <= times[i - 1]:
            raise InvalidScheduleError(f"times must be strictly increasing: times[{i}] = {t} <= times[{i-1}] = {times[i-1]}")
    if times[0] < now - tolerance:
        raise InvalidScheduleError(f"times[0] = {times[0]:.6f} s is in the past (now {now:.6f} s)")
    checked = []
    for i, b in enumerate(bits):
        try:
            checked.append(check_bits(int(b)))
        except Exception as exc:  # noqa: BLE001 - reworded with the index
            raise InvalidScheduleError(f"bits[{i}]: {exc}") from None
    return tuple(zip((float(t) for t in times), checked))


def plan_from_stamps(bits: int, since_ns: int, stamps_ns: Sequence[int], schedule_bits: Sequence[int]) -> ClutchPlan:
    """The plan a ``clutch_state`` message carries (stamps in ns), or raise InvalidScheduleError.

    Plant and controllers both read the message with this, so they refuse the same plans: bits
    outside 0..7, stamps and bits that do not pair up, switches not strictly increasing in time.
    Switches in the past are allowed here (a latched plan is older than its reader).
    """
    if len(stamps_ns) != len(schedule_bits):
        raise InvalidScheduleError(f"{len(stamps_ns)} schedule stamps but {len(schedule_bits)} bits: they must pair up")
    try:
        now_bits = check_bits(int(bits))
    except Exception as exc:  # noqa: BLE001 - reworded as a schedule error
        raise InvalidScheduleError(f"bits: {exc}") from None
    times = [int(t) * 1e-9 for t in stamps_ns]
    schedule = validate_schedule(times, list(schedule_bits), -math.inf) if times else ()
    return ClutchPlan(now_bits, int(since_ns) * 1e-9, schedule)


def plan_from_message(msg: Any) -> ClutchPlan:
    """The plan of a ``dvsa_interfaces/ClutchState`` (or anything with its fields): :func:`plan_from_stamps`."""
    return plan_from_stamps(msg.bits, to_ns(msg.stamp), [to_ns(t) for t in msg.schedule_stamps],
                            list(msg.schedule_bits))
