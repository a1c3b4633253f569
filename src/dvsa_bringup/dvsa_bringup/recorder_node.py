"""``recorder``: every graph topic, as serialized CDR, into a rosbag2 (MCAP by default); publishes nothing.

Parameter ``compression`` (``none``, ``zstd_fast``, ``zstd_small``: rosbag2's MCAP storage presets,
:data:`~dvsa_bringup.bag.writer.COMPRESSIONS`) compresses the MCAP chunks; every reader of the
project and any MCAP reader read them as they are.

An adapter: raw subscriptions hand the CDR bytes and the receive time to :class:`ThreadedBagWriter`,
which owns the bag (it flushes every ``flush_period`` s: a SIGKILL loses at most that plus the queue).
The bag folder is :func:`~dvsa_bringup.runs.resolve_output`'s. A message's log time is its receive
time [ns since the epoch, system clock], read in the callback as ``ros2 bag record`` does
(``MessageInfo.received_timestamp`` would crash the 7.1.6 EventsExecutor: ``SystemError``).

Every publisher is recorded whatever durability it offers, as ``ros2 bag record`` adapts its
request to the offers (rosbag2_transport ``adapt_request_to_offers``). rosbag2 picks one
durability when the first publishers appear; we subscribe twice instead, as the controllers do
(``dvsa_control.loop``): a VOLATILE subscription matches every publisher, latched or not, and a
TRANSIENT_LOCAL one gets what a latched publisher sent before we matched. No re-subscription, so
no gap while publishers come and go, and no dependence on who is discovered first. The two
deliveries of one latched message are paired and one is dropped (:class:`TwinFilter`).
"""
from __future__ import annotations

import sys
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray
from dvsa_interfaces.msg import ActuatorState, ClutchState, IdentificationResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from dvsa_common import names, qos
from dvsa_common.rosutil import declare, run_node

from .bag import TypeLibrary
from .bag.writer import COMPRESSIONS, STORAGES, ThreadedBagWriter, to_bag_qos
from .runs import resolve_output


@dataclass(frozen=True)
class TopicSpec:
    """One recorded topic: name relative to ``/dvsa``, ROS type, subscription QoS, publishers' QoS."""

    name: str
    msgtype: str
    msg_class: type
    subscribe: QoSProfile
    offered: QoSProfile


# Subscriptions are at least as deep as the publishers (STREAM: reliable, 1000 deep; no loss at
# 1 kHz, notes/ros-on-pip.md); ``offered`` is what each publisher offers, for ros2 bag play.
TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(names.JOINT_STATES, "sensor_msgs/msg/JointState", JointState, qos.STREAM, qos.STREAM),
    TopicSpec(names.TORQUE_COMMAND, "sensor_msgs/msg/JointState", JointState, qos.STREAM, qos.STREAM),
    TopicSpec(names.ACTUATOR_STATE, "dvsa_interfaces/msg/ActuatorState", ActuatorState, qos.STREAM, qos.STREAM),
    TopicSpec(names.CLUTCH_STATE, "dvsa_interfaces/msg/ClutchState", ClutchState, qos.LATCHED, qos.LATCHED),
    TopicSpec(names.DESIRED, "sensor_msgs/msg/JointState", JointState, qos.STREAM, qos.STREAM),
    TopicSpec(names.REFERENCE, "trajectory_msgs/msg/JointTrajectory", JointTrajectory, qos.LATCHED, qos.LATCHED),
    TopicSpec(names.IDENTIFICATION, "dvsa_interfaces/msg/IdentificationResult", IdentificationResult,
              qos.RESULTS, qos.RESULTS),
    TopicSpec(names.DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", DiagnosticArray, qos.DIAGNOSTICS,
              qos.DIAGNOSTICS),
    TopicSpec(names.CLOCK, "rosgraph_msgs/msg/Clock", Clock,
              QoSProfile(history=qos.CLOCK.history, depth=1000, reliability=qos.CLOCK.reliability,
                         durability=qos.CLOCK.durability), qos.CLOCK),
)


class TwinFilter:
    """Pairs the deliveries of one message by the volatile and the transient-local subscription.

    ``keep(data, latched, now)`` is False for the second of a pair: the same bytes already taken
    by the *other* subscription within ``window`` [s] and not yet paired. Twins arrive within the
    delivery latency (ms; this host stalls up to 66 ms, notes/ros-on-pip.md), a replay on matching
    within a discovery round; 2 s bounds both with margin. Equal messages on one subscription are
    never paired with each other, so a publisher re-sending the same message is recorded each time.
    """

    def __init__(self, window: float = 2.0, capacity: int = 256) -> None:
        self.window, self.capacity = window, capacity
        self._unpaired: OrderedDict[bytes, list[float]] = OrderedDict()  # data -> [volatile, latched] times
        self.dropped = 0

    def keep(self, data: bytes, latched: bool, now: float) -> bool:
        while self._unpaired:  # forget what is older than the window
            oldest = next(iter(self._unpaired.values()))
            if now - max(oldest) <= self.window:
                break
            self._unpaired.popitem(last=False)
        times = self._unpaired.get(data)
        other, mine = (0, 1) if latched else (1, 0)
        if times is not None and now - times[other] <= self.window:
            del self._unpaired[data]
            self.dropped += 1
            return False
        times = [float("-inf"), float("-inf")]
        times[mine] = now
        self._unpaired[data] = times
        self._unpaired.move_to_end(data)
        if len(self._unpaired) > self.capacity:
            self._unpaired.popitem(last=False)
        return True


TWIN_DEPTH = 100
"""Depth of both subscriptions of a latched topic: a latched publisher keeps 1, but a burst (a user's
references sent back to back) must not overwrite one before the callback takes it."""


def _durability(profile: QoSProfile, durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(history=profile.history, depth=max(profile.depth, TWIN_DEPTH), reliability=profile.reliability,
                      durability=durability)


class RecorderNode(Node):
    """Subscribes raw to every graph topic and writes them to a rosbag2; publishes nothing."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", names.NAMESPACE)
        super().__init__(names.RECORDER, **kwargs)
        output = declare(self, "output", "", "bag folder to create (must not exist); empty: "
                         "<runs_dir>/<UTC time>_<suffix>/bag")
        runs_dir = declare(self, "runs_dir", "runs", "folder of the run folders when output is empty")
        suffix = declare(self, "suffix", "run", "run folder name after the UTC time (letters, digits, _.-)")
        storage = declare(self, "storage", "mcap", "bag storage", choices=tuple(STORAGES))
        flush_period = declare(self, "flush_period", 0.5, "seconds between chunk closes/commits: "
                               "at most this much is lost on SIGKILL", minimum=0.01, maximum=60.0)
        compression = declare(self, "compression", "none", "MCAP chunk compression (sqlite3: none only); "
                              + "; ".join(f"{c.name}: {c.meaning}" for c in COMPRESSIONS.values()),
                              choices=tuple(COMPRESSIONS))
        self.bag_path = resolve_output(output, runs_dir, suffix)
        connections = [(self.resolve_topic_name(spec.name), spec.msgtype, to_bag_qos(spec.offered)) for spec in TOPICS]
        self.writer = ThreadedBagWriter(self.bag_path, connections, TypeLibrary.for_graph(), storage, flush_period,
                                        on_error=lambda msg: self.get_logger().error(msg), compression=compression)
        try:
            self._subs = []
            for i, spec in enumerate(TOPICS):
                if spec.subscribe.durability != DurabilityPolicy.TRANSIENT_LOCAL:
                    self._subs.append(self.create_subscription(spec.msg_class, spec.name, self._callback(i),
                                                               spec.subscribe, raw=True))
                    continue
                twins = TwinFilter()  # one per topic: latched topics take both durabilities
                self._subs.append(self.create_subscription(
                    spec.msg_class, spec.name, self._callback(i, twins, False),
                    _durability(spec.subscribe, DurabilityPolicy.VOLATILE), raw=True))
                # A volatile publisher cannot match this one, by design (the volatile twin takes it):
                # rclpy would warn "incompatible QoS" for each, so the event is taken silently.
                self._subs.append(self.create_subscription(
                    spec.msg_class, spec.name, self._callback(i, twins, True),
                    _durability(spec.subscribe, DurabilityPolicy.TRANSIENT_LOCAL), raw=True,
                    event_callbacks=SubscriptionEventCallbacks(incompatible_qos=lambda _event: None)))
        except BaseException:
            self.writer.close()  # leave a complete (empty) bag, not an open one
            raise
        self._closed = False
        self._checked: set[int] = set()
        self.create_timer(1.0, self._check_publisher_qos)
        self.get_logger().info(f"recording {len(TOPICS)} topics to {self.bag_path} ({storage}, compression "
                               f"{compression}, flush every {flush_period:g} s)")

    def _callback(self, index: int, twins: TwinFilter | None = None, latched: bool = False) -> Callable[[bytes], None]:
        put, now = self.writer.put, time.time_ns
        if twins is None:
            def on_message(data: bytes) -> None:
                put(index, now(), data)
            return on_message

        def on_either(data: bytes) -> None:
            if twins.keep(data, latched, time.monotonic()):
                put(index, now(), data)

        return on_either

    def _check_publisher_qos(self) -> None:
        """Warn once per topic if a publisher's reliability or durability differs from the bag's metadata
        (durability only on topics not taken both ways: a latched topic records either).

        Discovery reports only those two (history and depth come back UNKNOWN/0), so only they are compared.
        """
        for i, spec in enumerate(TOPICS):
            infos = [] if i in self._checked else self.get_publishers_info_by_topic(self.resolve_topic_name(spec.name))
            if not infos:
                continue
            self._checked.add(i)
            want = (spec.offered.reliability, spec.offered.durability)
            either = spec.subscribe.durability == DurabilityPolicy.TRANSIENT_LOCAL  # recorded either way
            for info in infos:
                got = (info.qos_profile.reliability, info.qos_profile.durability)
                if got[0] != want[0] or (got[1] != want[1] and not either):
                    self.get_logger().warning(
                        f"{spec.name}: {info.node_namespace}/{info.node_name} offers {got[0].name}/{got[1].name}, "
                        f"the bag's metadata says {want[0].name}/{want[1].name}")

    def counts(self) -> dict[str, int]:
        """Messages received per topic (full names), so far."""
        return self.writer.received_counts()

    def written_counts(self) -> dict[str, int]:
        """Messages written to the bag per topic (full names), so far."""
        return self.writer.written_counts()

    @property
    def max_queue_depth(self) -> int:
        return self.writer.max_depth

    def close(self) -> None:
        """Drain the queue, close the bag and log the counts (idempotent)."""
        if self._closed:
            return
        self._closed = True
        written = self.writer.close()
        per_topic = ", ".join(f"{t} {n}" for t, n in written.items())
        w = self.writer
        self._say(f"closed {self.bag_path}: {sum(written.values())} messages ({per_topic}); max queue depth "
                  f"{w.max_depth}, dropped {w.dropped}, {w.flushes} flushes (longest {1e3 * w.flush_max:.1f} ms)")

    def _say(self, text: str) -> None:
        """Log ``text``; after SIGINT/SIGTERM the context is gone and rosout with it: print it instead."""
        if self.context.ok():
            self.get_logger().info(text)
        else:
            print(f"[INFO] [{time.time():.9f}] [{self.get_namespace().strip('/')}.{self.get_name()}]: {text}",
                  file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    return run_node(RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
