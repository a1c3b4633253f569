"""``controller`` (and ``lqr_controller``, ``ctc_controller``, ``mpc_controller``): one node for any controller.

The class comes from the registry (:mod:`dvsa_control.registry`, entry points ``dvsa.controllers``);
its parameters, and the node's, are declared by :mod:`dvsa_control.controller_params`. All kinds
have the same topics, so any drops in for another. Every joint state (the newest, when several
queued up) is answered with a ``torque_command`` stamped with the joint state's stamp, and the
sampled reference goes out on ``controller/desired``. Time is the joint state's stamp, never the
node's clock, so lockstep runs are deterministic. Callbacks convert messages
(:mod:`dvsa_control.controller_msgs`) and call the pure core (:class:`~dvsa_control.loop.ControlLoop`).
"""
from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from dvsa_common import diagnostics, names, qos
from dvsa_common.rosutil import run_node, take_newest, to_ns
from dvsa_interfaces.msg import ActuatorState, ClutchState
from dvsa_sim.clutch import plan_from_message
from dvsa_sim.errors import DvsaInputError
from dvsa_sim.model import JOINTS
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from . import controller_msgs as msgs
from . import controller_params, registry
from .errors import TrajectoryError
from .loop import ControlLoop, DuplicateFilter


class ControllerNode(Node):
    """The tracking controller node of a registered ``kind``; None: the ``kind`` parameter chooses."""

    def __init__(self, kind: str | None = None, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", names.NAMESPACE)
        super().__init__(registry.node_name(kind) if kind else names.CONTROLLER, **kwargs)
        config = controller_params.declare_all(self, kind)
        s = config.settings
        self.kind, self.dt, self.min_subscribers = config.kind, s.dt, s.min_subscribers
        self.controller = config.cls.from_parameters(config.physics, s.dt, config.design,
                                                     underactuated=s.underactuated, warn=self.get_logger().warning)
        self.loop = ControlLoop(self.controller, s.dt, s.ramp_time, s.require_reference)
        # states received (passed-over ones too), commands sent, inputs refused
        self.states = self.answered = self.refused_references = self.refused_clutch_states = 0
        self._pending: JointState | None = None  # the newest state, unanswered for want of its clutches
        self._command = JointState(name=list(JOINTS))
        self._desired = JointState(name=list(JOINTS))
        self._command_pub = self.create_publisher(JointState, names.TORQUE_COMMAND, qos.STREAM)
        self._desired_pub = self.create_publisher(JointState, names.DESIRED, qos.STREAM)
        self._joint_sub = self.create_subscription(JointState, names.JOINT_STATES, self._on_joint_state, qos.STREAM)
        self.create_subscription(ActuatorState, names.ACTUATOR_STATE, self._on_actuator_state, qos.STREAM)
        self.create_subscription(ClutchState, names.CLUTCH_STATE, self._on_clutch_state, qos.LATCHED)
        # Any publisher's reference is taken (volatile, as ros2 topic pub or a planner would send it), and
        # a latched one's also when it published before we matched; the filter drops the twin deliveries.
        self._references = DuplicateFilter()
        self.create_subscription(JointTrajectory, names.REFERENCE, lambda m: self._on_reference(m, False),
                                 qos.COMMAND_TOPIC, raw=True)
        # A volatile publisher cannot serve the latched subscription: that mismatch is expected, not a fault.
        self.create_subscription(JointTrajectory, names.REFERENCE, lambda m: self._on_reference(m, True),
                                 qos.LATCHED, raw=True,
                                 event_callbacks=SubscriptionEventCallbacks(incompatible_qos=lambda _e: None))
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.DIAGNOSTICS)
        # Wall clock: the status keeps coming while a lockstep run is paused.
        self.create_timer(1.0, self._publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME))
        for line in (controller_params.describe(config), *getattr(self.controller, "describe", lambda: [])()):
            self.get_logger().info(line)

    # -- inputs ----------------------------------------------------------------------------------
    def _on_actuator_state(self, msg: ActuatorState) -> None:
        stamp_ns, *status = msgs.plant_state(msg)
        self.loop.plant_state(stamp_ns, *status)
        if self._pending is not None and to_ns(self._pending.header.stamp) == stamp_ns:
            self._answer(self._pending)

    def _on_clutch_state(self, msg: ClutchState) -> None:
        try:  # the plant refuses the same plans: one that reached the gain schedule could kill us
            plan = plan_from_message(msg)
        except DvsaInputError as exc:
            self.refused_clutch_states += 1
            self.get_logger().warning(f"clutch_state refused, keeping the last valid plan: {exc}")
            return
        self.loop.set_plan(plan)
        if self._pending is not None:
            self._answer(self._pending)

    def _on_reference(self, data: bytes, latched: bool) -> None:
        if self._references.seen(data, latched, time.monotonic()):
            return
        try:
            trajectory, start = msgs.reference(deserialize_message(data, JointTrajectory))
        except TrajectoryError as exc:
            self.refused_references += 1
            self.get_logger().warning(f"reference refused, keeping the last valid one: {exc}")
            return
        self.loop.set_reference(trajectory, start)
        self.get_logger().info(msgs.describe_reference(trajectory, start))

    def _publish_diagnostics(self) -> None:
        problems, ok, values = msgs.status(self.kind, self.loop, self.states, self.answered, self.refused_references)
        status = diagnostics.report(f"{names.NAMESPACE}/{self.get_name()}", problems, ok, values)
        self._diagnostics_pub.publish(diagnostics.array(self.get_clock().now().to_msg(), status))

    def _on_joint_state(self, msg: JointState) -> None:
        msg, passed_over = take_newest(self._joint_sub, msg)
        self.states += 1 + passed_over
        self._answer(msg)

    def _answer(self, msg: JointState) -> None:
        """Answer ``msg``, or keep it pending until its clutches are known (actuator_state or plan)."""
        self._pending = None
        if self._command_pub.get_subscription_count() < self.min_subscribers:
            return  # lockstep: the plant announces the waiting state again
        try:
            stamp_ns, q, applied = msgs.joint_state(msg)
        except DvsaInputError as exc:
            self.get_logger().warning(f"joint state ignored: {exc}", throttle_duration_sec=1.0)
            return
        answer = self.loop.answer(stamp_ns, q, applied)
        if answer is None:
            if self.loop.waiting_for_reference:
                return
            self._pending = msg
            if self.loop.clutch is None:  # (later, its actuator_state just came second: the usual case)
                self.get_logger().info(f"no actuator_state or clutch_state for t = {stamp_ns * 1e-9:.3f} s yet: "
                                       "answering it once one arrives", throttle_duration_sec=1.0)
            return
        if answer.ramping_in:
            self.get_logger().info(f"joined a running plant at t = {stamp_ns * 1e-9:.3f} s: integrator at "
                                   f"zero, torque ramped up over {self.loop.ramp_time:g} s")
        msgs.fill_answer(self._command, self._desired, msg.header.stamp, answer)
        self._command_pub.publish(self._command)
        self.answered += 1
        self._desired_pub.publish(self._desired)


def main(args: list[str] | None = None) -> int:
    """``controller``: the kind comes from its ``kind`` parameter (``-p kind:=NAME``)."""
    return run_node(ControllerNode, args)


def lqr_main(args: list[str] | None = None) -> int:
    return run_node(lambda: ControllerNode("lqr"), args)


def ctc_main(args: list[str] | None = None) -> int:
    return run_node(lambda: ControllerNode("ctc"), args)


def mpc_main(args: list[str] | None = None) -> int:
    return run_node(lambda: ControllerNode("mpc"), args)
