"""Time stamps as integer nanoseconds (pure: works on rclpy and rosbags ``Time`` messages alike)."""
from __future__ import annotations

from typing import Any

NS_PER_S = 1_000_000_000


def to_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` (anything with ``sec`` and ``nanosec``) as ns since its epoch [int].

    The ``int()`` keeps the sum exact when a reader hands out NumPy integers (int32 ``sec`` would wrap).
    """
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def set_ns(stamp: Any, ns: int) -> Any:
    """Set ``stamp`` (a ``builtin_interfaces/Time``, or anything with ``sec`` and ``nanosec``) to ``ns``; return it."""
    stamp.sec, stamp.nanosec = divmod(int(ns), NS_PER_S)
    return stamp
