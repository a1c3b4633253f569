"""``plant``: the emulated DVSA as a ROS node (an adapter around the pure :class:`~dvsa_sim.plant.Plant`).

realtime: a loop thread steps on absolute 1 ms deadlines and publishes every step.
lockstep: the plant publishes ``/clock`` and a state, then steps only when the command answering
that state's stamp arrives, inside the command callback (no thread hand-off).
"""
from __future__ import annotations

import threading
import time
from typing import Any, Callable

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from dvsa_common import diagnostics, names, qos
from dvsa_common.rosutil import from_ns, run_node
from dvsa_interfaces.msg import ActuatorState, ClutchState
from dvsa_interfaces.srv import Clamp, ResetState
from rclpy._rclpy_pybind11 import RCLError
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from . import plant_msgs, plant_params
from .clutch import plan_from_message
from .deadline import DeadlineScheduler
from .errors import DvsaInputError
from .lockstep import LockstepWatch
from .model import JOINTS
from .plant import Event


class PlantNode(Node):
    # lockstep: a state nobody answered is published again after this long [wall s], so a
    # subscriber that matched after the first publish (discovery) still gets it.
    ANNOUNCE_PERIOD = 0.1
    DIAGNOSTICS_PERIOD = 1.0  # wall s

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", names.NAMESPACE)
        super().__init__(names.PLANT, **kwargs)
        config = plant_params.declare_all(self)
        s = config.settings
        self.mode, self.max_catch_up, self.min_subscribers = s.mode, s.max_catch_up, s.min_subscribers
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.plant = plant_params.make_plant(config)
        self.actuator = self.plant.actuator
        self._lock = threading.RLock()
        self.rejected = 0
        self.watch = LockstepWatch(self.ANNOUNCE_PERIOD, s.lockstep_timeout, time.monotonic())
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
        self.get_logger().info(plant_params.describe(config))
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
                    if self.plant.set_end(plant_params.end_ns(p.value)):
                        self._publish()  # its answer was taken without stepping: ask for it again

    def _publish(self, announce: bool = False) -> None:
        if not announce:
            self._log(self.watch.new_state(time.monotonic(), self.plant.stamp_ns))
        s = self.plant.snapshot()
        stamp = from_ns(self.plant.stamp_ns, Time())
        # Serializing for nobody costs a third of a lockstep step: skip topics without subscribers.
        if self._clock_pub is not None and self._clock_pub.get_subscription_count():
            self._clock_msg.clock = stamp
            self._clock_pub.publish(self._clock_msg)
        sch = self.scheduler
        plant_msgs.fill_actuator_state(self._state_msg, stamp, s, self.plant.tripped, sch.late_steps if sch else 0,
                                       sch.skipped_steps if sch else 0, self.rejected)
        if self._state_pub.get_subscription_count():
            self._state_pub.publish(self._state_msg)
        self._joint_pub.publish(plant_msgs.fill_joint_state(self._joint_msg, stamp, self.plant.measured_position(s), s))
        now = time.monotonic()
        self.watch.sent(now)
        if not announce:
            self.plant.published(now)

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
            announce, events = self.watch.check(time.monotonic(), self.plant.stamp_ns, self.plant.at_end,
                                              started=self.actuator.step_count > 0)
            self._log(events)
            if announce:
                self._publish(announce=True)

    # -- inputs --------------------------------------------------------------------------------
    def _reject(self, what: str, reason: str) -> None:
        self.rejected += 1
        self.get_logger().warning(f"{what} refused ({self.rejected} so far): {reason}", throttle_duration_sec=1.0)

    def _on_command(self, msg: JointState) -> None:
        try:
            torque, stamp_ns = plant_msgs.command(msg)
        except DvsaInputError as exc:
            self._reject("torque_command", str(exc))
            return
        with self._lock:
            if self.plant.lockstep and self._joint_pub.get_subscription_count() < self.min_subscribers:
                return  # the waiting state is announced again until everyone is matched
            taken, events = self.plant.offer_command(torque, stamp_ns, time.monotonic())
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
            sch = self.scheduler
            problems, values = self.plant.report(
                late=sch.late_steps if sch else 0, skipped=sch.skipped_steps if sch else 0,
                behind=sch.behind(time.monotonic()) if sch else 0, rejected=self.rejected, publishers=publishers,
                waiting=self.watch.timed_out)
        status = diagnostics.report(f"{names.NAMESPACE}/{names.PLANT}", problems, "stepping", values)
        self._diagnostics_pub.publish(diagnostics.array(stamp, status))

    def _on_clutch_state(self, msg: ClutchState) -> None:
        try:
            plan = plan_from_message(msg)
        except DvsaInputError as exc:
            self._reject("clutch_state", str(exc))
            return
        with self._lock:
            events = self.plant.set_plan(plan)
            self._log(events)
            if events:  # lockstep: the waiting state took the new bits before the next command
                self._publish()

    def _on_clamp(self, request: Clamp.Request, response: Clamp.Response) -> Clamp.Response:
        return self._change(response, lambda: self.actuator.clamp(request.joint), f"clamped: {request.joint}",
                            f"clamp {request.joint}")

    def _on_reset(self, request: ResetState.Request, response: ResetState.Response) -> ResetState.Response:
        position, velocity = plant_msgs.reset_request(request)
        message = f"reset to position {position}, velocity {velocity}"
        return self._change(response, lambda: self.actuator.reset(position, velocity), message, message)

    def _change(self, response: Any, change: Callable[[], None], message: str, log: str) -> Any:
        """A service's ``change`` of the actuator (lockstep: the waiting state shows it at once); its answer."""
        try:
            with self._lock:
                change()
                if self.mode == "lockstep":
                    self._publish()
        except DvsaInputError as exc:
            response.success, response.message = False, str(exc)
            return response
        response.success, response.message = True, message
        self.get_logger().info(log)
        return response

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


def main(args: list[str] | None = None) -> int:
    return run_node(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
