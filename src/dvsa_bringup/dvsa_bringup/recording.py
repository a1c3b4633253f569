"""What the recorder records and how it subscribes (plain: QoS profiles and bytes, no node).

:data:`TOPICS` is the table of recorded topics; :func:`subscriptions` says which subscriptions take
one (a latched topic: a volatile and a transient-local one, paired by :class:`TwinFilter`);
:func:`qos_mismatches` compares a topic's publishers with what the bag's metadata says they offer.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Iterable

from diagnostic_msgs.msg import DiagnosticArray
from dvsa_common import names, qos
from dvsa_interfaces.msg import ActuatorState, ClutchState, IdentificationResult
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory


@dataclass(frozen=True)
class TopicSpec:
    """One recorded topic: name relative to ``/dvsa``, ROS type, subscription QoS, publishers' QoS."""

    name: str
    msgtype: str
    msg_class: type
    subscribe: QoSProfile
    offered: QoSProfile

    @property
    def latched(self) -> bool:
        """Taken both ways (volatile and transient-local): a publisher of either durability is recorded."""
        return self.subscribe.durability == DurabilityPolicy.TRANSIENT_LOCAL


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


def subscriptions(spec: TopicSpec) -> list[tuple[QoSProfile, bool | None]]:
    """The subscriptions that record ``spec``: (profile, None) for a plain one; a latched topic's
    (volatile profile, False) and (transient-local profile, True), whose deliveries a TwinFilter pairs."""
    if not spec.latched:
        return [(spec.subscribe, None)]
    return [(_durability(spec.subscribe, DurabilityPolicy.VOLATILE), False),
            (_durability(spec.subscribe, DurabilityPolicy.TRANSIENT_LOCAL), True)]


def qos_mismatches(spec: TopicSpec, infos: Iterable[Any]) -> list[str]:
    """A line for each publisher (rclpy ``TopicEndpointInfo``) whose reliability or durability differs from
    the bag's metadata (durability only on topics not taken both ways: a latched topic records either).

    Discovery reports only those two (history and depth come back UNKNOWN/0), so only they are compared.
    """
    want = (spec.offered.reliability, spec.offered.durability)
    out = []
    for info in infos:
        got = (info.qos_profile.reliability, info.qos_profile.durability)
        if got[0] != want[0] or (got[1] != want[1] and not spec.latched):
            out.append(f"{spec.name}: {info.node_namespace}/{info.node_name} offers {got[0].name}/{got[1].name}, "
                       f"the bag's metadata says {want[0].name}/{want[1].name}")
    return out


def closing_line(bag_path: Any, written: dict[str, int], writer: Any) -> str:
    """What the recorder says when its bag is closed: the counts and the writer's figures."""
    per_topic = ", ".join(f"{t} {n}" for t, n in written.items())
    return (f"closed {bag_path}: {sum(written.values())} messages ({per_topic}); max queue depth "
            f"{writer.max_depth}, dropped {writer.dropped}, {writer.flushes} flushes "
            f"(longest {1e3 * writer.flush_max:.1f} ms)")
