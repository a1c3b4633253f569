"""``plant``: the emulated DVSA as a ROS node (an adapter around the pure :class:`~dvsa_sim.plant.Plant`).

realtime: a loop thread (:class:`~dvsa_sim.realtime.RealtimeStepper`) steps on absolute 1 ms
deadlines and publishes every step.
lockstep: the plant publishes ``/clock`` and a state, then steps only when the command answering
that state's stamp arrives, inside the command callback (no thread hand-off); a state nobody
answered is announced again (:class:`~dvsa_sim.lockstep.LockstepWatch`).
Messages are converted by :mod:`dvsa_sim.plant_msgs`, the status assembled by :mod:`dvsa_sim.plant_status`.
"""
from __future__ import annotations

import threading
import time
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray
from dvsa_common import diagnostics, names, qos
from dvsa_common.rosutil import run_node
from dvsa_interfaces.msg import ClutchState
from dvsa_interfaces.srv import Clamp, ResetState
from rclpy._rclpy_pybind11 import RCLError
from rclpy.node import Node
from sensor_msgs.msg import JointState

from . import plant_msgs, plant_params, plant_status
from .clutch import plan_from_message
from .deadline import DeadlineScheduler
from .errors import DvsaInputError
from .lockstep import LockstepWatch
from .plant import Event, log_events
from .plant_outputs import PlantOutputs
from .realtime import RealtimeStepper


class PlantNode(Node):
    ANNOUNCE_PERIOD = 0.1  # lockstep: a state nobody answered is published again after this long [wall s]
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
        self.rejected = self._command_publishers = 0
        self.watch = LockstepWatch(self.ANNOUNCE_PERIOD, s.lockstep_timeout, time.monotonic())
        self.stepper: RealtimeStepper | None = None

        self.outputs = PlantOutputs(self, self.mode == "lockstep")
        self.create_subscription(JointState, names.TORQUE_COMMAND, self._on_command, qos.COMMAND)
        self.create_subscription(ClutchState, names.CLUTCH_STATE, self._on_clutch_state, qos.LATCHED)
        self.create_service(Clamp, names.CLAMP, self._on_clamp)
        self.create_service(ResetState, names.RESET, self._on_reset)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.DIAGNOSTICS)
        self.create_timer(self.DIAGNOSTICS_PERIOD, self._publish_diagnostics)

        self.get_logger().info(plant_params.describe(config))
        if self.mode == "lockstep":
            self._publish()
            self.create_timer(self.ANNOUNCE_PERIOD / 2, self._check_lockstep)
            return
        self.plant.start(self.get_clock().now().nanoseconds)
        self._publish()
        self.stepper = RealtimeStepper(DeadlineScheduler(self.actuator.dt, time.monotonic(), self.max_catch_up),
                                       self._advance, self.plant.skip, self._lock, self.get_logger().warning,
                                       ended=lambda exc: isinstance(exc, RCLError) and not self.context.ok())
        self.stepper.start()

    # -- stepping ------------------------------------------------------------------------------
    def _log(self, events: list[Event]) -> None:
        log_events(events, self.get_logger())

    def _advance(self) -> None:
        """One plant step with the held command (or zero), then publish the new state."""
        self._log(self.plant.step())
        self._publish()

    def _on_parameters_set(self, parameters: list[Any]) -> None:
        for p in parameters:
            if p.name == "lockstep_end":
                with self._lock:
                    if self.plant.set_end(plant_params.end_ns(p.value)):
                        self._publish()  # its answer was taken without stepping: ask for it again

    def _publish(self, announce: bool = False) -> None:
        if not announce:
            self._log(self.watch.new_state(time.monotonic(), self.plant.stamp_ns))
        self.outputs.publish(self.plant, self.stepper.scheduler if self.stepper is not None else None, self.rejected)
        now = time.monotonic()
        self.watch.sent(now)
        if not announce:
            self.plant.published(now)

    def _check_lockstep(self) -> None:
        with self._lock:
            announce, events = self.watch.check(time.monotonic(), self.plant.stamp_ns, self.plant.at_end,
                                                started=self.actuator.step_count > 0)
            self._log(events)
            if announce:
                self._publish(announce=True)

    def _publish_diagnostics(self) -> None:
        with self._lock:
            publishers = self.count_publishers(f"{names.NAMESPACE}/{names.TORQUE_COMMAND}")
            if (warning := plant_status.publishers_warning(publishers, self._command_publishers)) is not None:
                self.get_logger().warning(warning)
            self._command_publishers = publishers
            stamp = self.get_clock().now().to_msg()  # taken with the counts, for drift checks
            problems, values = plant_status.report(self.plant, self.stepper, self.watch, time.monotonic(),
                                                   self.rejected, publishers)
        status = diagnostics.report(f"{names.NAMESPACE}/{names.PLANT}", problems, "stepping", values)
        self._diagnostics_pub.publish(diagnostics.array(stamp, status))

    # -- inputs --------------------------------------------------------------------------------
    def _take(self, what: str, convert: Callable[[Any], Any], msg: Any) -> Any:
        """``convert(msg)``; None for an input it refuses (counted, and logged at most once a second)."""
        try:
            return convert(msg)
        except DvsaInputError as exc:
            self.rejected += 1
            self.get_logger().warning(f"{what} refused ({self.rejected} so far): {exc}", throttle_duration_sec=1.0)
            return None

    def _on_command(self, msg: JointState) -> None:
        if (command := self._take("torque_command", plant_msgs.command, msg)) is None:
            return
        with self._lock:
            if self.plant.lockstep and self.outputs.joint_subscribers() < self.min_subscribers:
                return  # the waiting state is announced again until everyone is matched
            taken, events = self.plant.offer_command(*command, time.monotonic())
            if self.plant.lockstep and taken:  # it stepped: publish the new state
                self._log(events)
                self._publish()

    def _on_clutch_state(self, msg: ClutchState) -> None:
        if (plan := self._take("clutch_state", plan_from_message, msg)) is None:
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
        else:
            response.success, response.message = True, message
            self.get_logger().info(log)
        return response

    def close(self) -> None:
        if self.stepper is not None:
            self.stepper.close()


def main(args: list[str] | None = None) -> int:
    return run_node(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
