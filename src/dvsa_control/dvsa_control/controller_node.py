"""``lqr_controller`` / ``ctc_controller``: one node class driving either :class:`Controller`.

Both have the same topics, so either drops in for the other (DESIGN.md). Every joint state is
answered with a ``torque_command`` stamped with the joint state's stamp, and the sampled
reference goes out on ``controller/desired`` (position theta_d [rad], velocity theta_d' [rad/s],
effort = acceleration theta_d'' [rad/s^2]). Time is the joint state's stamp, never the node's
clock, so lockstep runs are deterministic. Callbacks convert messages and call the pure core.
"""
from __future__ import annotations

import time
from typing import Any, Sequence

import numpy as np
from dvsa_interfaces.msg import ActuatorState, ClutchState
from diagnostic_msgs.msg import DiagnosticArray
from dvsa_common import diagnostics, names, qos
from dvsa_sim.clutch import plan_from_stamps
from dvsa_sim.commands import order_by_joint
from dvsa_sim.errors import DvsaInputError
from dvsa_sim.model import JOINTS, ActuatorParams
from dvsa_common.rosutil import declare, declare_dataclass, declare_numbers, run_node, take_newest, to_ns
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from .controller import KINDS, Clutch
from .ctc import DEFAULT_KD, DEFAULT_KP, ComputedTorque, check_gains
from .errors import TrajectoryError
from .loop import ControlLoop, DuplicateFilter
from .lqr import DEFAULT_Q, DEFAULT_R, LqrServo, weight_matrix
from .trajectory import CubicTrajectory

NODE_NAMES = {"lqr": names.LQR_CONTROLLER, "ctc": names.CTC_CONTROLLER}


class ControllerNode(Node):
    """The tracking controller node; ``kind`` is ``lqr`` or ``ctc``."""

    def __init__(self, kind: str, **kwargs: Any) -> None:
        if kind not in KINDS:
            raise ValueError(f"controller kind must be one of {', '.join(KINDS)}, got {kind!r}")
        kwargs.setdefault("namespace", names.NAMESPACE)
        super().__init__(NODE_NAMES[kind], **kwargs)
        self.kind = kind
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
        warn = self.get_logger().warning
        if kind == "lqr":
            q_w = weight_matrix(declare_numbers(self, "Q", DEFAULT_Q, "LQR Q over [theta_m, theta_m', theta_L, "
                                                "theta_L', xi_m, xi_L]: 6 diagonal or 36 row-major entries"), 6, "Q")
            r_w = weight_matrix(declare_numbers(self, "R", DEFAULT_R, "LQR R over [T_in, T_ext] [1/(N*m)^2]: "
                                                "2 diagonal or 4 row-major entries"), 2, "R")
            self.controller: LqrServo | ComputedTorque = LqrServo(params, self.dt, q_w, r_w, underactuated, warn)
        else:
            kp, kd = check_gains(
                declare_numbers(self, "kp", DEFAULT_KP, "CTC proportional gain [1/s^2]: scalar or [motor, load]"),
                declare_numbers(self, "kd", DEFAULT_KD, "CTC derivative gain [1/s]: scalar or [motor, load]"))
            self.controller = ComputedTorque(params, kp, kd, self.dt, underactuated, warn)
        self.loop = ControlLoop(self.controller, self.dt, self.ramp_time, self.require_reference)
        self.refused_references = 0
        self.refused_clutch_states = 0
        self.states = 0
        self.answered = 0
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
        self.create_subscription(JointTrajectory, names.REFERENCE, lambda m: self._on_reference(m, True),
                                 qos.LATCHED, raw=True)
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
        c = self.controller
        if isinstance(c, LqrServo):
            for bits, g in c.gains.items():
                if g is None:
                    log.warning(f"bits {bits}: no gains ({c.unavailable[bits]})")
                    continue
                slowest = float(np.max(np.abs(g.poles)))
                log.info(f"bits {bits}: K = {np.round(g.K, 3).tolist()}, K_I = {np.round(g.K_I, 1).tolist()}, "
                         f"slowest pole |z| {slowest:.5f} ({np.log(slowest) / self.dt:.1f} 1/s)")
        else:
            log.info(f"kp = {c.kp.tolist()} 1/s^2, kd = {c.kd.tolist()} 1/s; K_hat = N K_eq(bits) [[1, -1], [-1, 1]], "
                     f"N K_eq = {[round(c.stiffness(b), 3) for b in range(8)]} N*m/rad for bits 0..7")

    # -- inputs ----------------------------------------------------------------------------------
    def _on_actuator_state(self, msg: ActuatorState) -> None:
        self.loop.plant_clutch(to_ns(msg.header.stamp), Clutch(int(msg.bits), np.array(msg.engage_deflection, dtype=float)))

    def _on_clutch_state(self, msg: ClutchState) -> None:
        try:  # the plant refuses the same plans: one that reached the gain schedule could kill us
            plan = plan_from_stamps(msg.bits, to_ns(msg.stamp), [to_ns(t) for t in msg.schedule_stamps],
                                         list(msg.schedule_bits))
        except DvsaInputError as exc:
            self.refused_clutch_states += 1
            self.get_logger().warning(f"clutch_state refused, keeping the last valid plan: {exc}")
            return
        self.loop.set_plan(plan)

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
                  "states_skipped": self.loop.skipped_states, "references_refused": self.refused_references, "bits": self.loop.clutch.bits if self.loop.clutch else -1}
        level = diagnostics.OK if self.loop.clutch is not None else diagnostics.WARN
        message = "tracking" if self.loop.clutch is not None else "no actuator_state or clutch_state yet"
        status = diagnostics.status(f"{names.NAMESPACE}/{NODE_NAMES[self.kind]}", level, message, values)
        self._diagnostics_pub.publish(diagnostics.array(self.get_clock().now().to_msg(), status))

    def _on_joint_state(self, msg: JointState) -> None:
        msg, passed_over = take_newest(self._joint_sub, msg)
        self.states += 1 + passed_over
        if self._command_pub.get_subscription_count() < self.min_subscribers:
            return  # lockstep: the plant announces the waiting state again
        try:
            pos = order_by_joint(msg.name, msg.position, "joint_states position")
            vel = order_by_joint(msg.name, msg.velocity, "joint_states velocity")
        except DvsaInputError as exc:
            self.get_logger().warning(f"joint state ignored: {exc}", throttle_duration_sec=1.0)
            return
        stamp_ns = to_ns(msg.header.stamp)
        joining = self.loop.first_stamp_ns is None
        answer = self.loop.answer(stamp_ns, np.array([pos[0], vel[0], pos[1], vel[1]]))
        if answer is None:
            return
        if self.loop.clutch is None:
            self.get_logger().warning("no actuator_state or clutch_state yet: commanding zero torque",
                                      throttle_duration_sec=1.0)
        elif joining and self.loop.joined_running_plant and self.ramp_time > 0:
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


def lqr_main(args: list[str] | None = None) -> int:
    return run_node(lambda: ControllerNode("lqr"), args)


def ctc_main(args: list[str] | None = None) -> int:
    return run_node(lambda: ControllerNode("ctc"), args)
