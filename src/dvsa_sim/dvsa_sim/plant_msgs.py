"""The plant node's messages as plain values, and back (pure: duck-typed, no rclpy import).

Each function reads or fills the fields of one message type (``sensor_msgs/JointState``,
``dvsa_interfaces/ActuatorState``, the ``plant/reset`` request), so tests can hand it any object
with those fields. The node reuses one message per topic; these only set fields.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from dvsa_common.stamps import to_ns

from .actuator import Snapshot
from .commands import order_by_joint


def command(msg: Any) -> tuple[np.ndarray, int]:
    """A ``torque_command``: ([T_in, T_ext] [N*m], stamp of the state it answers [ns]).

    Raises InvalidCommandError for joint names or efforts that are not one finite value per joint.
    """
    return order_by_joint(msg.name, msg.effort, "torque_command effort"), to_ns(msg.header.stamp)


def reset_request(request: Any) -> tuple[list[float], list[float]]:
    """A ``plant/reset`` request: (position [rad], velocity [rad/s], zero if not given), [motor, load]."""
    return list(request.position), list(request.velocity) or [0.0, 0.0]


def fill_actuator_state(msg: Any, stamp: Any, s: Snapshot, watchdog_tripped: bool, late_steps: int,
                        skipped_steps: int, rejected_commands: int) -> Any:
    """``actuator_state`` of the snapshot ``s``, with the plant's counters; returns ``msg``."""
    msg.header.stamp = stamp
    msg.bits, msg.k_eq, msg.deflection, msg.spring_torque = s.bits, s.k_eq, s.deflection, s.spring_torque
    msg.engage_deflection = list(s.engage_deflection)
    msg.motor_clamped, msg.load_clamped, msg.watchdog_tripped = s.motor_clamped, s.load_clamped, watchdog_tripped
    msg.step = s.step
    msg.late_steps, msg.skipped_steps, msg.rejected_commands = late_steps, skipped_steps, rejected_commands
    return msg


def fill_joint_state(msg: Any, stamp: Any, measured: Sequence[float], s: Snapshot) -> Any:
    """``joint_states``: the ``measured`` angles [rad], the true velocities [rad/s], the applied torques [N*m]."""
    msg.header.stamp = stamp
    msg.position = measured
    msg.velocity = list(s.velocity)
    msg.effort = list(s.effort)
    return msg
