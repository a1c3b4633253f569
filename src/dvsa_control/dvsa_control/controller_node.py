"""``controller`` (and ``lqr_controller``, ``ctc_controller``, ``mpc_controller``): one node for any controller.

The class comes from the registry (:mod:`dvsa_control.registry`, entry points ``dvsa.controllers``);
its parameters are declared from its own :class:`~dvsa_control.controller.Parameter` list. All
kinds have the same topics, so any drops in for another. Every joint state (the newest, when
several queued up) is answered with a ``torque_command`` stamped with the joint state's stamp, and
the sampled reference goes out on ``controller/desired`` (position theta_d [rad], velocity
theta_d' [rad/s], effort = acceleration theta_d'' [rad/s^2]). Time is the joint state's stamp,
never the node's clock, so lockstep runs are deterministic. Callbacks convert messages and call
the pure core (:class:`~dvsa_control.loop.ControlLoop`).
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from dvsa_common import diagnostics, names, qos
from dvsa_common.rosutil import declare, declare_dataclass, declare_numbers, run_node, take_newest, to_ns
from dvsa_interfaces.msg import ActuatorState, ClutchState
from dvsa_sim.clutch import plan_from_stamps
from dvsa_sim.commands import order_by_joint
from dvsa_sim.errors import DvsaInputError
from dvsa_sim.model import JOINTS, ActuatorParams
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from . import registry
from .controller import Clutch
from .errors import TrajectoryError
from .loop import ControlLoop, DuplicateFilter
from .trajectory import CubicTrajectory


class ControllerNode(Node):
    """The tracking controller node of a registered ``kind``; None: the ``kind`` parameter chooses."""

    def __init__(self, kind: str | None = None, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", names.NAMESPACE)
        super().__init__(registry.node_name(kind) if kind else "controller", **kwargs)
        chosen = declare(self, "kind", kind or "lqr", "the registered controller this node runs (entry point "
                         f"group {registry.GROUP}: {', '.join(registry.names())})")
        if kind and chosen != kind:
            raise ValueError(f"parameter 'kind': this is the {kind} controller's executable, got {chosen!r}; "
                             f"run `controller --ros-args -p kind:={chosen}` instead")
        self.kind = chosen
        cls = registry.get(chosen)  # unknown: the error lists the registered ones
        params = declare_dataclass(self, ActuatorParams)
        self.dt = declare(self, "dt", 0.001, "controller period = plant step [s] (the LQR is designed for it)",
                          minimum=1e-5, maximum=0.1)
        self.min_subscribers = declare(
            self, "min_subscribers", 0, "answer states only once torque_command has this many matched "
            "subscribers (e.g. 2: plant and recorder), so a fast lockstep run loses no command", minimum=0)
        self.ramp_time = declare(
            self, "ramp_time", ControlLoop.DEFAULT_RAMP_TIME, "a controller (re)started on a running plant (first state not at t = 0) "
            "ramps its torque linearly from zero over this long [s], so a restart gives no torque step", minimum=0.0)
        self.require_reference = declare(
            self, "require_reference", False, "answer no state before a reference arrived (scenarios: the "
            "trajectory then starts on the step it names, not on whichever step the latched reference met)")
        underactuated = declare(self, "underactuated", False,
                                "T_ext is not ours: command T_in only (T_ext = 0) and track theta_L")
        realtime = not self.get_parameter("use_sim_time").value
        values = {p.name: declare_numbers(self, p.name, p.default_for(realtime), p.description) if p.numbers else
                  declare(self, p.name, p.default_for(realtime), p.description, minimum=p.minimum, maximum=p.maximum)
                  for p in cls.parameters}
        self.controller = cls.from_parameters(params, self.dt, values, underactuated=underactuated,
                                              warn=self.get_logger().warning)
        self.loop = ControlLoop(self.controller, self.dt, self.ramp_time, self.require_reference)
        self.refused_references = 0
        self.refused_clutch_states = 0
        self.states = 0
        self.answered = 0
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
        self._log_design(params, underactuated)

    def _log_design(self, params: Any, underactuated: bool) -> None:
        log = self.get_logger()
        mode = "underactuated (T_in only, tracks theta_L)" if underactuated else "fully actuated"
        log.info(f"{self.kind} controller, {mode}, dt {self.dt * 1e3:g} ms, limit {params.torque_limit:g} N*m, "
                 f"I_m {params.motor_inertia:g}, I_L {params.load_inertia:g}, B_m {params.motor_damping:g}, "
                 f"B_L {params.load_damping:g}, N {params.gear_ratio:g}, K0 {params.k0:g}")
        for line in getattr(self.controller, "describe", lambda: [])():
            log.info(line)

    # -- inputs ----------------------------------------------------------------------------------
    def _on_actuator_state(self, msg: ActuatorState) -> None:
        stamp_ns = to_ns(msg.header.stamp)
        self.loop.plant_state(stamp_ns, Clutch(int(msg.bits), np.array(msg.engage_deflection, dtype=float)),
                              msg.watchdog_tripped, msg.motor_clamped, msg.load_clamped)
        if self._pending is not None and to_ns(self._pending.header.stamp) == stamp_ns:
            self._answer(self._pending)

    def _on_clutch_state(self, msg: ClutchState) -> None:
        try:  # the plant refuses the same plans: one that reached the gain schedule could kill us
            plan = plan_from_stamps(msg.bits, to_ns(msg.stamp), [to_ns(t) for t in msg.schedule_stamps],
                                         list(msg.schedule_bits))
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
        msg = deserialize_message(data, JointTrajectory)
        try:
            trajectory = CubicTrajectory.from_message(msg)
        except TrajectoryError as exc:
            self.refused_references += 1
            self.get_logger().warning(f"reference refused, keeping the last valid one: {exc}")
            return
        start_ns = to_ns(msg.header.stamp)
        self.loop.set_reference(trajectory, start_ns * 1e-9 if start_ns else None)
        self.get_logger().info(f"reference: {len(trajectory.times)} waypoints over {trajectory.duration:g} s, "
                               + (f"from t = {start_ns * 1e-9:.3f} s" if start_ns else "from the next joint state"))

    def _publish_diagnostics(self) -> None:
        values = {"kind": self.kind, "states_received": self.states, "commands_sent": self.answered,
                  "states_skipped": self.loop.skipped_states, "references_refused": self.refused_references, "bits": self.loop.clutch.bits if self.loop.clutch else -1,
                  **getattr(self.controller, "diagnostics", dict)()}
        level = diagnostics.OK if self.loop.clutch is not None else diagnostics.WARN
        message = "tracking" if self.loop.clutch is not None else "no actuator_state or clutch_state yet"
        status = diagnostics.status(f"{names.NAMESPACE}/{self.get_name()}", level, message, values)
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
            pos = order_by_joint(msg.name, msg.position, "joint_states position")
            vel = order_by_joint(msg.name, msg.velocity, "joint_states velocity")
        except DvsaInputError as exc:
            self.get_logger().warning(f"joint state ignored: {exc}", throttle_duration_sec=1.0)
            return
        stamp_ns = to_ns(msg.header.stamp)
        try:  # the plant's applied torques, where a controller re-entering after a gap starts from
            applied = order_by_joint(msg.name, msg.effort, "joint_states effort")
        except DvsaInputError:
            applied = None
        joining = self.loop.first_stamp_ns is None
        answer = self.loop.answer(stamp_ns, np.array([pos[0], vel[0], pos[1], vel[1]]), applied)
        if answer is None:
            if self.loop.require_reference and self.loop.holder.trajectory is None:
                return
            self._pending = msg
            if self.loop.clutch is None:  # (later, its actuator_state just came second: the usual case)
                self.get_logger().info(f"no actuator_state or clutch_state for t = {stamp_ns * 1e-9:.3f} s yet: "
                                       "answering it once one arrives", throttle_duration_sec=1.0)
            return
        if joining and self.loop.joined_running_plant and self.ramp_time > 0:
            self.get_logger().info(f"joined a running plant at t = {stamp_ns * 1e-9:.3f} s: integrator at "
                                   f"zero, torque ramped up over {self.ramp_time:g} s")
        torque, ref = answer.torque, answer.reference
        self._command.header.stamp = msg.header.stamp
        self._command.effort = torque.tolist()
        self._command_pub.publish(self._command)
        self.answered += 1
        d = self._desired
        d.header.stamp = msg.header.stamp
        d.position, d.velocity, d.effort = ref.position.tolist(), ref.velocity.tolist(), ref.acceleration.tolist()
        self._desired_pub.publish(d)


def main(args: list[str] | None = None) -> int:
    """``controller``: the kind comes from its ``kind`` parameter (``-p kind:=NAME``)."""
    return run_node(ControllerNode, args)


def lqr_main(args: list[str] | None = None) -> int:
    return run_node(lambda: ControllerNode("lqr"), args)


def ctc_main(args: list[str] | None = None) -> int:
    return run_node(lambda: ControllerNode("ctc"), args)


def mpc_main(args: list[str] | None = None) -> int:
    return run_node(lambda: ControllerNode("mpc"), args)
