"""The controller node's messages as plain values, and back (pure: duck-typed, no rclpy import).

Each function reads or fills the fields of one message type (``sensor_msgs/JointState``,
``dvsa_interfaces/ActuatorState``, ``trajectory_msgs/JointTrajectory``), so tests can hand it any
object with those fields. What the node reports on ``/diagnostics`` is assembled here too.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from dvsa_common.stamps import to_ns
from dvsa_sim.commands import order_by_joint
from dvsa_sim.errors import DvsaInputError

from .controller import Clutch
from .loop import Answer, ControlLoop
from .trajectory import CubicTrajectory


def plant_state(msg: Any) -> tuple[int, Clutch, bool, bool, bool]:
    """An ``actuator_state``: (stamp [ns], clutches, watchdog tripped, motor clamped, load clamped),
    the arguments of :meth:`ControlLoop.plant_state`."""
    return (to_ns(msg.header.stamp), Clutch(int(msg.bits), np.array(msg.engage_deflection, dtype=float)),
            msg.watchdog_tripped, msg.motor_clamped, msg.load_clamped)


def joint_state(msg: Any) -> tuple[int, np.ndarray, np.ndarray | None]:
    """A ``joint_states`` sample: (stamp [ns], q = [theta_m, theta_m', theta_L, theta_L'] [rad, rad/s],
    the applied torques [T_in, T_ext] [N*m] or None if it carries none usable).

    Raises DvsaInputError for joint names, positions or velocities that are not one finite value per joint.
    """
    pos = order_by_joint(msg.name, msg.position, "joint_states position")
    vel = order_by_joint(msg.name, msg.velocity, "joint_states velocity")
    try:  # the plant's applied torques, where a controller re-entering after a gap starts from
        applied = order_by_joint(msg.name, msg.effort, "joint_states effort")
    except DvsaInputError:
        applied = None
    return to_ns(msg.header.stamp), np.array([pos[0], vel[0], pos[1], vel[1]]), applied


def reference(msg: Any) -> tuple[CubicTrajectory, float | None]:
    """A ``reference``: the trajectory and its start [s, graph clock] (None: stamp 0, from the next state).

    Raises :class:`~dvsa_control.errors.TrajectoryError` for a trajectory that cannot be followed.
    """
    start_ns = to_ns(msg.header.stamp)
    return CubicTrajectory.from_message(msg), (start_ns * 1e-9 if start_ns else None)


def describe_reference(trajectory: CubicTrajectory, start: float | None) -> str:
    return (f"reference: {len(trajectory.times)} waypoints over {trajectory.duration:g} s, "
            + (f"from t = {start:.3f} s" if start is not None else "from the next joint state"))


def fill_answer(command: Any, desired: Any, stamp: Any, answer: Answer) -> None:
    """``torque_command`` (effort [T_in, T_ext] N*m) and ``controller/desired`` (theta_d [rad],
    theta_d' [rad/s], effort = theta_d'' [rad/s^2]), both stamped with the state's ``stamp``."""
    command.header.stamp = desired.header.stamp = stamp
    command.effort = answer.torque.tolist()
    ref = answer.reference
    desired.position, desired.velocity, desired.effort = (ref.position.tolist(), ref.velocity.tolist(),
                                                          ref.acceleration.tolist())


def status(kind: str, loop: ControlLoop, states: int, answered: int,
           refused_references: int) -> tuple[list[str], str, dict[str, object]]:
    """What ``/diagnostics`` says of the controller: (problems, message when none, values).

    ``states``: joint states received (passed-over ones included); ``answered``: commands sent.
    """
    clutch = loop.clutch
    values = {"kind": kind, "states_received": states, "commands_sent": answered,
              "states_skipped": loop.skipped_states, "references_refused": refused_references,
              "bits": clutch.bits if clutch else -1, **getattr(loop.controller, "diagnostics", dict)()}
    return ([] if clutch is not None else ["no actuator_state or clutch_state yet"]), "tracking", values
