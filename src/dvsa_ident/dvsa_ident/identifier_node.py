"""``identifier``: runs the paper's identification experiments over ROS and writes the results.

Everything goes through the graph (DESIGN.md): per experiment it sets the stiffness bits with
``clutch_manager/set_stiffness`` and waits until ``actuator_state`` shows them, clamps the other
joint (``plant/clamp``), resets the free joint to the initial condition (``plant/reset``), then
records ``joint_states`` for ``record_duration`` seconds of graph time while answering every
joint state with a zero ``torque_command`` stamped with that state's stamp (in lockstep this is
what advances the plant; in realtime it is a harmless zero). Both estimators run on the trace;
one IdentificationResult per estimator goes out on ``identification``. At the end it releases
the clamps and writes the identified parameters as a ROS parameter file for the controllers.

The procedure (:mod:`dvsa_ident.procedure`) runs on a worker thread (:class:`~dvsa_ident.worker.RunWorker`)
against a :class:`~dvsa_ident.ros_port.RosPort` with bounded waits; the executor spins in the main
thread, and the callbacks only move data (store a sample, send the zero, publish a result).
Parameters: :mod:`dvsa_ident.identifier_params`; messages: :mod:`dvsa_ident.identifier_msgs`.
"""
from __future__ import annotations

import threading
from typing import Any

from dvsa_common import names, qos
from dvsa_common.rosutil import from_ns, run_node, to_ns
from dvsa_interfaces.msg import ActuatorState, IdentificationResult
from dvsa_sim.model import JOINTS
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from . import identifier_params
from .experiment import Experiment, Outcome
from .identifier_msgs import fill_result
from .procedure import RunReport
from .ros_port import RosPort
from .worker import RunWorker


class IdentifierNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", names.NAMESPACE)
        super().__init__(names.IDENTIFIER, **kwargs)
        config = identifier_params.declare_all(self)
        self.plan = config.plan
        stop = threading.Event()  # ends a run at its next bounded wait (worker and port)
        self._command = JointState(name=list(JOINTS), effort=[0.0, 0.0])
        self._command_pub = self.create_publisher(JointState, names.TORQUE_COMMAND, qos.COMMAND)
        self._result_pub = self.create_publisher(IdentificationResult, names.IDENTIFICATION, qos.RESULTS)
        self.port = RosPort(self, self._answer, stop, config.timeouts)
        self.worker = RunWorker(self.port, config, self.get_logger(), self._publish_outcomes, stop)
        self.create_subscription(JointState, names.JOINT_STATES, self._on_joint_states, qos.STREAM)
        self.create_subscription(ActuatorState, names.ACTUATOR_STATE, self._on_actuator_state, qos.STREAM)
        self.create_service(Trigger, names.IDENTIFIER_RUN, self._on_run)

        head, *cannot_run = identifier_params.describe(config)
        self.get_logger().info(head)
        for line in cannot_run:
            self.get_logger().warning(line)
        if config.node.autostart:
            self.worker.start()

    # -- public --------------------------------------------------------------------------------
    @property
    def runs(self) -> list[RunReport]:
        """Every run's report, the newest last."""
        return self.worker.runs

    @property
    def busy(self) -> bool:
        return self.worker.busy

    def start_run(self) -> bool:
        """Start a run on the worker thread; False if one is running."""
        return self.worker.start()

    def close(self) -> None:
        """Stop a run in progress (at its next bounded wait) and join the worker."""
        self.worker.close()

    # -- callbacks: move data only --------------------------------------------------------------
    def _on_run(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.worker.request()
        return response

    def _on_actuator_state(self, msg: ActuatorState) -> None:
        self.port.on_actuator_state(int(msg.bits), bool(msg.motor_clamped), bool(msg.load_clamped),
                                    int(msg.skipped_steps))

    def _on_joint_states(self, msg: JointState) -> None:
        if self.port.on_joint_state(to_ns(msg.header.stamp), msg.name, msg.position):
            self._answer(to_ns(msg.header.stamp))

    def _answer(self, stamp_ns: int) -> None:
        from_ns(stamp_ns, self._command.header.stamp)
        self._command_pub.publish(self._command)

    def _publish_outcomes(self, exp: Experiment, outcomes: list[Outcome]) -> None:
        for o in outcomes:  # (worker thread) stamped with the newest state seen
            self._result_pub.publish(fill_result(IdentificationResult(), o, self.port.latest_ns))


def main(args: list[str] | None = None) -> int:
    return run_node(IdentifierNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
