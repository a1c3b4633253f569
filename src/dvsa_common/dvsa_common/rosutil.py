"""Small rclpy helpers shared by every node: parameters, stamps, environment and spinning."""
from __future__ import annotations

import dataclasses
import os
import signal
import sys
import threading
import time
from typing import TYPE_CHECKING, Any, Callable, Sequence, TypeVar

import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions
from rclpy.node import Node
from rclpy.parameter import Parameter

from .stamps import NS_PER_S, set_ns, to_ns  # noqa: F401  (re-exported: the nodes import them from here)

if TYPE_CHECKING:
    import numpy as np


def keep_dds_local() -> None:
    """Keep DDS discovery on this host unless the user chose otherwise (DESIGN.md, Environment)."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def from_ns(ns: int, msg: Time | None = None) -> Time:
    """``msg`` (default: a new ``Time``) set to ``ns`` [ns since the epoch]."""
    return set_ns(msg or Time(), ns)


def declare(node: Node, name: str, default: Any, description: str, *,
            minimum: float | None = None, maximum: float | None = None,
            choices: Sequence[str] | None = None, read_only: bool = True) -> Any:
    """Declare a parameter once with its description and range; return its value, validated."""
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if minimum is not None or maximum is not None:
        lo = minimum if minimum is not None else -1e300
        hi = maximum if maximum is not None else 1e300
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(min(hi, 2**62)), step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    if choices:
        desc.additional_constraints = "one of: " + ", ".join(choices)
    value = node.declare_parameter(name, default, desc).value
    if choices and value not in choices:
        raise ValueError(f"parameter {name!r} must be one of {', '.join(choices)}, got {value!r}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if minimum is not None and value < minimum or maximum is not None and value > maximum:
            raise ValueError(f"parameter {name!r} must be in [{minimum}, {maximum}], got {value!r}")
    return value


def declare_numbers(node: Node, name: str, default: Sequence[float], description: str) -> "np.ndarray":
    """Declare a read-only parameter that may be a number or a list of numbers; return it as floats."""
    import numpy as np

    desc = ParameterDescriptor(description=description, read_only=True, dynamic_typing=True)
    value = node.declare_parameter(name, list(default), desc).value
    try:
        return np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"parameter {name!r} must be a number or a list of numbers, got {value!r}") from None


T = TypeVar("T")


def declare_field(node: Node, cls: type, name: str) -> Any:
    """Declare the dataclass field ``cls.name`` as a parameter, described by the field's ``metadata``.

    The metadata (made by :func:`dvsa_common.parameters.parameter`) give its ``description`` and
    optional ``minimum``/``maximum``, ``choices`` and ``read_only``, so a field's default, unit and
    range have one source.
    """
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    meta = f.metadata
    default = list(f.default) if isinstance(f.default, tuple) else f.default  # ROS arrays are lists
    return declare(node, f.name, default, meta.get("description", f.name), minimum=meta.get("minimum"),
                   maximum=meta.get("maximum"), choices=meta.get("choices"), read_only=meta.get("read_only", True))


def declare_dataclass(node: Node, cls: type[T]) -> T:
    """Declare one parameter per field of the dataclass ``cls`` and build it (``cls`` validates the whole)."""
    return cls(**{f.name: declare_field(node, cls, f.name) for f in dataclasses.fields(cls)})  # type: ignore[arg-type]


def take_newest(subscription: Any, msg: Any) -> tuple[Any, int]:
    """``msg`` or, if more samples wait in ``subscription``'s queue, the newest; and how many were passed over.

    A controller answers the newest state: after a host stall, the states queued meanwhile would
    only give commands the plant's watchdog refuses. (A depth-1 subscription would do this in DDS,
    but EventsExecutor delivers nothing on one with these wheels, so the queue is drained here,
    the way rclpy's executors take messages.)
    """
    from rclpy.exceptions import InvalidHandle

    skipped = 0
    try:
        with subscription.handle:
            while (taken := subscription.handle.take_message(subscription.msg_type, subscription.raw)) is not None:
                msg, skipped = taken[0], skipped + 1
    except InvalidHandle:  # destroyed after the executor took ``msg`` (a node being unloaded): nothing newer
        pass
    return msg, skipped


def make_executor(context: rclpy.context.Context | None = None) -> rclpy.executors.Executor:
    """EventsExecutor: half the CPU and latency of SingleThreadedExecutor here (notes/ros-on-pip.md)."""
    from rclpy.experimental.events_executor import EventsExecutor

    return EventsExecutor(context=context)


def spin_until_shutdown(executor: rclpy.executors.Executor, should_stop: Callable[[], bool] = lambda: False,
                        period: float = 0.1) -> None:
    """Spin in bounded slices: EventsExecutor.spin() without a timeout hangs with these wheels."""
    while rclpy.ok() and not should_stop():
        executor.spin_once(timeout_sec=period)


def apply_cpu_affinity(node: Node) -> None:
    """``cpu_affinity`` (as in ros2_control's controller_manager): pin this process to those CPUs.

    Two lockstep peers on one core exchange messages ~3x faster here than across two cores,
    where every message waits for a sleeping vCPU to wake (notes/ros-on-pip.md).
    """
    desc = ParameterDescriptor(description="CPUs this process may run on (empty: any)", read_only=True)
    cpus = node.declare_parameter("cpu_affinity", Parameter.Type.INTEGER_ARRAY, desc).value
    if not cpus:
        return
    available = os.sched_getaffinity(0)
    wrong = [c for c in cpus if c not in available]
    if wrong:
        raise ValueError(f"parameter 'cpu_affinity': CPUs {wrong} not available (this process may use "
                         f"{sorted(available)})")
    os.sched_setaffinity(0, set(cpus))
    node.get_logger().info(f"pinned to CPUs {sorted(set(cpus))}")


def flush_publishers(node: Node, timeout: float = 3.0) -> list[str]:
    """Wait (bounded) until every reliable subscriber acknowledged what ``node`` published.

    A node that stops drops what its reliable writers still owe: a lost packet is only repaired
    on the next heartbeat (~3 s in Fast DDS), so a recorder would miss the last commands.
    Returns the topics whose subscribers had not acknowledged everything in time.
    """
    from rclpy.duration import Duration
    from rclpy.qos import ReliabilityPolicy

    deadline = time.monotonic() + timeout
    late = []
    for pub in list(node.publishers):
        if pub.qos_profile.reliability != ReliabilityPolicy.RELIABLE or not pub.get_subscription_count():
            continue
        left = max(deadline - time.monotonic(), 0.0)
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            late.append(pub.topic_name)
    return late


def stop_on_signals() -> tuple[threading.Event, Callable[[], None]]:
    """An event set by SIGINT/SIGTERM, and the function restoring the previous handlers.

    rclpy's own signal handlers shut the context down at once, before a node could close its
    outputs or flush its publishers; with this, the spin loop ends and the nodes close first.
    """
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for s, handler in previous.items():
            signal.signal(s, handler)

    return stop, restore


def close_node(node: Node) -> None:
    """Close ``node``'s outputs (its ``close()``, if any), flush its publishers (bounded), destroy it."""
    close = getattr(node, "close", None)
    if callable(close):
        close()
    late = flush_publishers(node)
    if late:
        node.get_logger().warning(f"subscribers of {', '.join(late)} did not acknowledge everything "
                                  "within 3 s: they may miss the last messages")
    node.destroy_node()


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None,
             until: Callable[[], bool] = lambda: False) -> int:
    """Entry point body for a console script: init, build the node, spin until SIGINT/SIGTERM (or ``until()``).

    On SIGINT or SIGTERM the spin ends and the node closes, flushes (bounded) and is destroyed
    before rclpy shuts down (``stop_on_signals``).
    """
    keep_dds_local()
    rclpy.init(args=list(args) if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop, restore = stop_on_signals()
    node = None
    code = 0
    try:
        node = factory()
        apply_cpu_affinity(node)
        executor = make_executor()
        executor.add_node(node)
        spin_until_shutdown(executor, lambda: stop.is_set() or until())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - a node that cannot start says why and exits non-zero
        print(f"[FATAL] {exc}", file=sys.stderr)
        code = 1
    finally:
        if node is not None:
            close_node(node)
        restore()
        if rclpy.ok():
            rclpy.shutdown()
    return code
