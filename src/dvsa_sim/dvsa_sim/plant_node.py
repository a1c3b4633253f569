"""``plant``: the emulated DVSA as a ROS node (an adapter around the pure :class:`~dvsa_sim.plant.Plant`).

realtime: a loop thread steps on absolute 1 ms deadlines and publishes every step.
lockstep: the plant publishes ``/clock`` and a state, then steps only when the command answering
that state's stamp arrives, inside the command callback (no thread hand-off).
"""
from __future__ import annotations

import threading
import time
from typing import Any

from builtin_interfaces.msg import Time
from dvsa_interfaces.msg import ActuatorState, ClutchState
from dvsa_interfaces.srv import Clamp, ResetState
from rclpy._rclpy_pybind11 import RCLError
from rclpy.node import Node
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rosgraph_msgs.msg import Clock
from dvsa_common import diagnostics, names, qos
from dvsa_common.rosutil import declare, declare_dataclass, from_ns, run_node, to_ns
from sensor_msgs.msg import JointState

from .clutch import plan_from_stamps
from .commands import order_by_joint
from .deadline import DeadlineScheduler
from .errors import DvsaInputError
from .model import JOINTS, ActuatorParams, PlantEffects
from .plant import Event, Plant, Sensor


class PlantNode(Node):
    # lockstep: a state nobody answered is published again after this long [wall s], so a
    # subscriber that matched after the first publish (discovery) still gets it.
    ANNOUNCE_PERIOD = 0.1
    DIAGNOSTICS_PERIOD = 1.0  # wall s

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", names.NAMESPACE)
        super().__init__(names.PLANT, **kwargs)
        params = declare_dataclass(self, ActuatorParams)
        effects = declare_dataclass(self, PlantEffects)  # the truth only: controllers never read these
        self.mode = declare(self, "mode", "realtime", "realtime: 1 kHz wall clock; lockstep: step per command, publish /clock",
                            choices=("realtime", "lockstep"))
        dt = declare(self, "dt", 0.001, "step [s]", minimum=1e-5, maximum=0.1)
        bits = declare(self, "initial_bits", 0, "clutches engaged until clutch_state says otherwise", minimum=0, maximum=7)
        command_timeout = declare(self, "command_timeout", 0.05, "older commands give zero torque [s, graph time]", minimum=0.0)
        self.lockstep_timeout = declare(self, "lockstep_timeout", 1.0, "lockstep: wall seconds without a command before saying so", minimum=0.01)
        self.max_catch_up = declare(self, "max_catch_up", 200, "realtime: most late steps run back to back", minimum=1)
        substeps = declare(self, "backlash_substeps", 20, "RK4 sub-steps per step when backlash > 0", minimum=1)
        encoder_counts = declare(self, "encoder_counts", 0, "measured angles quantized to 2*pi/counts (0: off)", minimum=0)
        angle_noise = declare(self, "angle_noise", 0.0, "std of white noise on measured angles [rad]", minimum=0.0)
        seed = declare(self, "noise_seed", 1, "seed of the measurement noise", minimum=0)
        self.min_subscribers = declare(
            self, "min_subscribers", 0, "lockstep: do not step until joint_states has this many matched "
            "subscribers (e.g. 2: controller and recorder), so a fast run loses nothing to discovery", minimum=0)

        # Settable while running (dvsa sets it per scenario): a run that ends on a stamp, not on whenever
        # the orchestrator noticed the end and stopped the controller, records the same steps every time.
        lockstep_end = declare(
            self, "lockstep_end", 0.0, "lockstep: hold the state at the first stamp >= this [s, graph time] "
            "(commands answering it do not step; 0: never); a later value resumes", minimum=0.0, read_only=False)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.plant = Plant(params, dt, bits, command_timeout=command_timeout, lockstep=self.mode == "lockstep",
                           sensor=Sensor(encoder_counts, angle_noise, seed), backlash_substeps=substeps,
                           effects=effects)
        self.actuator = self.plant.actuator
        self.plant.end_ns = int(round(lockstep_end * 1e9))
        self._lock = threading.RLock()
        self.rejected = 0
        self.lockstep_waits = 0
        self._last_publish = time.monotonic()
        self._waiting_since = self._last_publish
        self._timed_out = False
        self._command_publishers = 0

        self._clock_pub = self.create_publisher(Clock, names.CLOCK, qos.CLOCK) if self.mode == "lockstep" else None
        self._state_pub = self.create_publisher(ActuatorState, names.ACTUATOR_STATE, qos.STREAM)
        self._joint_pub = self.create_publisher(JointState, names.JOINT_STATES, qos.STREAM)
        self._joint_msg = JointState(name=list(JOINTS))
        self._state_msg = ActuatorState()
        self._clock_msg = Clock()
        self.create_subscription(JointState, names.TORQUE_COMMAND, self._on_command, qos.COMMAND)
        self.create_subscription(ClutchState, names.CLUTCH_STATE, self._on_clutch_state, qos.LATCHED)
        self.create_service(Clamp, names.CLAMP, self._on_clamp)
        self.create_service(ResetState, names.RESET, self._on_reset)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.create_timer(self.DIAGNOSTICS_PERIOD, self._publish_diagnostics)

        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.scheduler: DeadlineScheduler | None = None
        self.get_logger().info(
            f"{self.mode} plant, dt {dt * 1e3:g} ms, bits {bits}, N {params.gear_ratio:g}, K0 {params.k0:g} N*m/rad, "
            f"I_m {params.motor_inertia:g}, I_L {params.load_inertia:g}, B_m {params.motor_damping:g}, "
            f"B_L {params.load_damping:g}, limit {params.torque_limit:g} N*m, backlash {params.backlash:g} rad"
            + (f"; non-ideal: {effects}" if effects.enabled else ""))
        if self.mode == "realtime":
            self.plant.start(self.get_clock().now().nanoseconds)
            self._publish()
            self.scheduler = DeadlineScheduler(self.actuator.dt, time.monotonic(), self.max_catch_up)
            self._reported_skips = 0
            # A loop thread on absolute deadlines: an executor timer stepping the same way measured
            # no better here (latency and jitter are set by the host's load), and rclpy timers drop ticks.
            self._thread = threading.Thread(target=self._realtime_loop, name="plant-loop", daemon=True)
            self._thread.start()
        else:
            self._publish()
            self.create_timer(self.ANNOUNCE_PERIOD / 2, self._check_lockstep)

    # -- stepping ------------------------------------------------------------------------------
    def _log(self, events: list[Event]) -> None:
        for e in events:  # rclpy wants one severity per call site
            if e.level == "warning":
                self.get_logger().warning(e.message)
            else:
                self.get_logger().info(e.message)

    def _advance(self) -> None:
        """One plant step with the held command (or zero), then publish the new state."""
        self._log(self.plant.step())
        self._publish()
        if self.plant.at_end:
            self.get_logger().info(f"lockstep_end: holding the state at t = {self.plant.stamp_ns * 1e-9:.3f} s")

    def _on_parameters_set(self, parameters: list[Any]) -> None:
        for p in parameters:
            if p.name == "lockstep_end":
                with self._lock:
                    held = self.plant.at_end
                    self.plant.end_ns = int(round(float(p.value) * 1e9))
                    if held and not self.plant.at_end:
                        self._publish()  # its answer was taken without stepping: ask for it again

    def _publish(self, announce: bool = False) -> None:
        if not announce:
            self._waiting_since = time.monotonic()
            if self._timed_out:
                self._timed_out = False
                self.get_logger().info(f"lockstep: a command arrived, stepping again from t = {self.plant.stamp_ns * 1e-9:.3f} s")
        s = self.plant.snapshot()
        stamp = from_ns(self.plant.stamp_ns, Time())
        # Serializing for nobody costs a third of a lockstep step: skip topics without subscribers.
        if self._clock_pub is not None and self._clock_pub.get_subscription_count():
            self._clock_msg.clock = stamp
            self._clock_pub.publish(self._clock_msg)
        m = self._state_msg
        m.header.stamp = stamp
        m.bits, m.k_eq, m.deflection, m.spring_torque = s.bits, s.k_eq, s.deflection, s.spring_torque
        m.engage_deflection = list(s.engage_deflection)
        m.motor_clamped, m.load_clamped, m.watchdog_tripped = s.motor_clamped, s.load_clamped, self.plant.tripped
        m.step = s.step
        if self.scheduler is not None:
            m.late_steps, m.skipped_steps = self.scheduler.late_steps, self.scheduler.skipped_steps
        m.rejected_commands = self.rejected
        if self._state_pub.get_subscription_count():
            self._state_pub.publish(m)
        j = self._joint_msg
        j.header.stamp = stamp
        j.position = self.plant.measured_position(s)
        j.velocity = list(s.velocity)
        j.effort = list(s.effort)
        self._joint_pub.publish(j)
        self._last_publish = time.monotonic()
        if not announce:
            self.plant.published(self._last_publish)

    def _realtime_loop(self) -> None:
        while not self._stop.is_set():
            wait = self.scheduler.next_deadline() - time.monotonic()
            if wait > 0 and self._stop.wait(wait):
                break
            try:
                self._run_due()
            except RCLError:
                if self.context.ok():
                    raise
                return  # the context was shut down under us (an embedding program): close() follows

    def _run_due(self) -> None:
        """Run every step due by now (absolute deadlines: late ones back to back, counted)."""
        before = self.scheduler.skipped_steps
        due = self.scheduler.due(time.monotonic())
        with self._lock:
            self.plant.skip(self.scheduler.skipped_steps - before)
            for _ in range(due):
                self._advance()
        if self.scheduler.skipped_steps != self._reported_skips:
            self._reported_skips = self.scheduler.skipped_steps
            self.get_logger().warning(
                f"fell more than {self.max_catch_up} steps behind: skipped {self._reported_skips} steps "
                f"({self._reported_skips * self.actuator.dt:.3f} s of emulated time) so far")

    def _check_lockstep(self) -> None:
        with self._lock:
            now = time.monotonic()
            if now - self._last_publish < self.ANNOUNCE_PERIOD or self.plant.at_end:
                return  # at the end nobody needs to answer: no announce (its answers would vary in number)
            if now - self._waiting_since >= self.lockstep_timeout and not self._timed_out:
                self._timed_out = True
                self.lockstep_waits += 1
                text = (f"lockstep: no command answering t = {self.plant.stamp_ns * 1e-9:.3f} s for "
                        f"{now - self._waiting_since:.1f} s; holding the state until a controller answers")
                # Before any step, waiting is how a run starts (its controller is started after the plant).
                # (Two call sites: an rclpy logger call site keeps one severity.)
                if self.actuator.step_count:
                    self.get_logger().warning(text)
                else:
                    self.get_logger().info(text)
            self._publish(announce=True)

    # -- inputs --------------------------------------------------------------------------------
    def _reject(self, what: str, reason: str) -> None:
        self.rejected += 1
        self.get_logger().warning(f"{what} refused ({self.rejected} so far): {reason}", throttle_duration_sec=1.0)

    def _on_command(self, msg: JointState) -> None:
        try:
            torque = order_by_joint(msg.name, msg.effort, "torque_command effort")
        except DvsaInputError as exc:
            self._reject("torque_command", str(exc))
            return
        with self._lock:
            if self.plant.lockstep and self._joint_pub.get_subscription_count() < self.min_subscribers:
                return  # the waiting state is announced again until everyone is matched
            taken, events = self.plant.offer_command(torque, to_ns(msg.header.stamp), time.monotonic())
            if self.plant.lockstep and taken:  # it stepped: publish the new state
                self._log(events)
                self._publish()

    def _publish_diagnostics(self) -> None:
        with self._lock:
            publishers = self.count_publishers(f"{names.NAMESPACE}/{names.TORQUE_COMMAND}")
            if publishers > 1 and publishers != self._command_publishers:
                self.get_logger().warning(f"{publishers} publishers on torque_command: the command with the "
                                          "newest stamp wins; stop all but one controller")
            self._command_publishers = publishers
            stamp = self.get_clock().now().to_msg()  # taken with the counts, for drift checks
            status = self._status(publishers)
        self._diagnostics_pub.publish(diagnostics.array(stamp, status))

    def _status(self, publishers: int) -> DiagnosticStatus:
        sch = self.scheduler
        problems, values = self.plant.report(
            late=sch.late_steps if sch else 0, skipped=sch.skipped_steps if sch else 0,
            behind=sch.behind(time.monotonic()) if sch else 0, rejected=self.rejected, publishers=publishers,
            waiting=self._timed_out)
        level = diagnostics.WARN if problems else diagnostics.OK
        return diagnostics.status(f"{names.NAMESPACE}/{names.PLANT}", level, "; ".join(problems) or "stepping", values)

    def _on_clutch_state(self, msg: ClutchState) -> None:
        try:
            plan = plan_from_stamps(msg.bits, to_ns(msg.stamp), [to_ns(t) for t in msg.schedule_stamps],
                                    list(msg.schedule_bits))
        except DvsaInputError as exc:
            self._reject("clutch_state", str(exc))
            return
        with self._lock:
            events = self.plant.set_plan(plan)
            self._log(events)
            if events:  # lockstep: the waiting state took the new bits before the next command
                self._publish()

    def _on_clamp(self, request: Clamp.Request, response: Clamp.Response) -> Clamp.Response:
        try:
            with self._lock:
                self.actuator.clamp(request.joint)
                self._republish_if_waiting()
        except DvsaInputError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success, response.message = True, f"clamped: {request.joint}"
        self.get_logger().info(f"clamp {request.joint}")
        return response

    def _on_reset(self, request: ResetState.Request, response: ResetState.Response) -> ResetState.Response:
        velocity = list(request.velocity) or [0.0, 0.0]
        try:
            with self._lock:
                self.actuator.reset(list(request.position), velocity)
                self._republish_if_waiting()
        except DvsaInputError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success = True
        response.message = f"reset to position {list(request.position)}, velocity {velocity}"
        self.get_logger().info(response.message)
        return response

    def _republish_if_waiting(self) -> None:
        if self.mode == "lockstep":
            self._publish()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


def main(args: list[str] | None = None) -> int:
    return run_node(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
