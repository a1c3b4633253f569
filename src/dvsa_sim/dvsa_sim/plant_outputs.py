"""The plant node's three state topics: publishers and their reused messages, filled per step.

One place decides what a published state holds (``plant_msgs`` fills the fields) and which topic
is worth serializing: a topic without subscribers is skipped (that costs a third of a lockstep step).
"""
from __future__ import annotations

from typing import Any

from builtin_interfaces.msg import Time
from dvsa_common import names, qos
from dvsa_common.rosutil import from_ns
from dvsa_interfaces.msg import ActuatorState
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from . import plant_msgs
from .model import JOINTS


class PlantOutputs:
    """``joint_states``, ``actuator_state`` and (lockstep) ``/clock`` of one plant node."""

    def __init__(self, node: Any, lockstep: bool) -> None:
        self._clock_pub = node.create_publisher(Clock, names.CLOCK, qos.CLOCK) if lockstep else None
        self._state_pub = node.create_publisher(ActuatorState, names.ACTUATOR_STATE, qos.STREAM)
        self._joint_pub = node.create_publisher(JointState, names.JOINT_STATES, qos.STREAM)
        self._joint_msg, self._state_msg, self._clock_msg = JointState(name=list(JOINTS)), ActuatorState(), Clock()

    def joint_subscribers(self) -> int:
        return self._joint_pub.get_subscription_count()

    def publish(self, plant: Any, scheduler: Any, rejected: int) -> None:
        """The plant's current state, stamped with its time; ``scheduler``'s late/skipped counts (realtime)."""
        s = plant.snapshot()
        stamp = from_ns(plant.stamp_ns, Time())
        if self._clock_pub is not None and self._clock_pub.get_subscription_count():
            self._clock_msg.clock = stamp
            self._clock_pub.publish(self._clock_msg)
        late, skipped = (scheduler.late_steps, scheduler.skipped_steps) if scheduler is not None else (0, 0)
        plant_msgs.fill_actuator_state(self._state_msg, stamp, s, plant.tripped, late, skipped, rejected)
        if self._state_pub.get_subscription_count():
            self._state_pub.publish(self._state_msg)
        self._joint_pub.publish(plant_msgs.fill_joint_state(self._joint_msg, stamp, plant.measured_position(s), s))
