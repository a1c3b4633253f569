"""``identifier``: runs the paper's identification experiments over ROS and writes the results.

Everything goes through the graph (DESIGN.md): per experiment it sets the stiffness bits with
``clutch_manager/set_stiffness`` and waits until ``actuator_state`` shows them, clamps the other
joint (``plant/clamp``), resets the free joint to the initial condition (``plant/reset``), then
records ``joint_states`` for ``record_duration`` seconds of graph time while answering every
joint state with a zero ``torque_command`` stamped with that state's stamp (in lockstep this is
what advances the plant; in realtime it is a harmless zero). Both estimators run on the trace;
one IdentificationResult per estimator goes out on ``identification``. At the end it releases
the clamps and writes the identified parameters as a ROS parameter file for the controllers.

The procedure (:mod:`dvsa_ident.procedure`) runs on a worker thread against a
:class:`~dvsa_ident.ros_port.RosPort` with bounded waits; the executor spins in the main thread,
and the callbacks only move data (store a sample, send the zero).
"""
from __future__ import annotations

import threading
from typing import Any

from dvsa_common import names, qos
from dvsa_common.rosutil import declare, declare_dataclass, declare_field, from_ns, run_node, to_ns
from dvsa_control import registry
from dvsa_interfaces.msg import ActuatorState, IdentificationResult
from dvsa_sim.model import JOINTS, ActuatorParams, PlantEffects
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from .errors import PlanError
from .experiment import DEFAULT_BITS, METHODS, SIDES, Experiment, Outcome, plan_experiments
from .procedure import RunReport, Settings, describe_outcomes, run_plan, write_results
from .ros_port import RosPort, Timeouts


class IdentifierNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", names.NAMESPACE)
        super().__init__(names.IDENTIFIER, **kwargs)
        self.params = declare_dataclass(self, ActuatorParams)
        self.autostart = declare(self, "autostart", True, "run the identification once the plant is seen")
        self.output = declare(self, "output", "identified_params.yaml",
                              "path of the ROS parameter file written with the identified parameters")
        sides = declare(self, "sides", list(SIDES), "sides to identify: motor (load clamped), load (motor clamped)")
        bits_levels = declare(self, "bits_levels", list(DEFAULT_BITS),
                              "stiffness bits to identify at (1..7; bits 0 has no spring)")
        ics = declare(self, "initial_conditions", [0.1, 0.2],
                      "release deflections [rad], 0 < |IC| < 0.3, cycled over the experiments")
        every = declare(self, "all_combinations", False, "run every initial condition at every bits level")
        self.record_duration = declare(self, "record_duration", 3.0, "ringdown recorded per experiment "
                                       "[s of graph time]", minimum=0.01)
        self.skip_time = declare(self, "skip_time", 0.02, "graph time after the reset left out of the trace [s]: "
                                 "in realtime, states published before the reset may still be in flight",
                                 minimum=0.0)
        self.method = declare(self, "method", "log_decrement", "estimator whose values go into the "
                              "parameter file (the paper's is log_decrement)", choices=METHODS)
        self.min_cycles = declare(self, "min_cycles", 3, "fewest usable complete cycles accepted", minimum=1)
        self.service_timeout = declare(self, "service_timeout", 5.0, "wall seconds to wait for a service "
                                       "answer or for actuator_state to confirm it", minimum=0.01)
        self.plant_timeout = declare(self, "plant_timeout", 10.0, "wall seconds to wait for the plant's "
                                     "services and topics before a run", minimum=0.0)
        self.record_timeout = declare(self, "record_timeout", 60.0, "wall seconds allowed per recorded "
                                      "ringdown", minimum=0.01)
        # Known like the stiffness (catalogue), for coulomb_fit; the plant's profile file sets them too.
        efficiency = declare_field(self, PlantEffects, "gear_efficiency")
        counts = declare(self, "encoder_counts", 0, "encoder counts per revolution the coulomb_fit models "
                         "(0: angles not quantised)", minimum=0)
        friction = declare_field(self, PlantEffects, "coulomb_friction")  # the truth for F_c errors (0: none)
        self.truth_known = declare(self, "truth_known", True, "the physics parameters are the truth: "
                                   "report relative errors against them (else NaN)")
        try:
            self.plan = plan_experiments(sides, bits_levels, ics, every)
        except PlanError as exc:
            raise ValueError(f"identifier: {exc}") from None

        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._worker: threading.Thread | None = None
        self.runs: list[RunReport] = []
        self.settings = Settings(self.record_duration, self.min_cycles, self.truth_known, float(efficiency),
                                 int(counts), tuple(map(float, friction)) if any(friction) else None)

        self._command = JointState(name=list(JOINTS), effort=[0.0, 0.0])
        self._command_pub = self.create_publisher(JointState, names.TORQUE_COMMAND, qos.COMMAND)
        self._result_pub = self.create_publisher(IdentificationResult, names.IDENTIFICATION, qos.RESULTS)
        self.port = RosPort(self, self._answer, self._stop,
                            Timeouts(self.service_timeout, self.record_timeout, self.skip_time))
        self.create_subscription(JointState, names.JOINT_STATES, self._on_joint_states, qos.STREAM)
        self.create_subscription(ActuatorState, names.ACTUATOR_STATE, self._on_actuator_state, qos.STREAM)
        self.create_service(Trigger, names.IDENTIFIER_RUN, self._on_run)

        bad = [e for e in self.plan if not e.runnable]
        self.get_logger().info(
            f"{len(self.plan)} experiments ({', '.join(dict.fromkeys(e.side for e in self.plan))} x bits "
            f"{', '.join(map(str, bits_levels))}, IC {', '.join(f'{v:g}' for v in ics)} rad), "
            f"{self.record_duration:g} s each; {self.method} -> {self.output}"
            + ("" if self.truth_known else "; truth unknown: no relative errors"))
        for e in bad:
            self.get_logger().warning(f"{e.describe()} will not run: {e.problem}")
        if self.autostart:
            self.start_run()

    # -- public --------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        return self._worker is not None and self._worker.is_alive()

    def start_run(self) -> bool:
        """Start a run on the worker thread; False if one is running."""
        with self._lock:
            if self.busy or self._stop.is_set():
                return False
            report = RunReport(len(self.runs) + 1)
            self.runs.append(report)
            self._worker = threading.Thread(target=self._run, args=(report,), name="identifier", daemon=True)
            self._worker.start()
        return True

    def close(self) -> None:
        """Stop a run in progress (at its next bounded wait) and join the worker."""
        self._stop.set()
        self.port.stop_answering()
        if self._worker is not None:
            self._worker.join(timeout=2.0 + self.service_timeout)

    # -- callbacks: move data only --------------------------------------------------------------
    def _on_run(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self._stop.is_set():
            response.success, response.message = False, "shutting down"
        elif self.start_run():
            response.success = True
            response.message = f"started run {len(self.runs)}: {len(self.plan)} experiments"
        else:
            response.success = False
            running = self.runs[-1] if self.runs else None
            response.message = (f"busy: run {running.number} is at experiment "
                                f"{len(running.outcomes) // len(METHODS) + 1} of {len(self.plan)}"
                                if running else "busy")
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

    # -- the worker ------------------------------------------------------------------------------
    def _run(self, report: RunReport) -> None:
        log = self.get_logger()
        try:
            if not self.port.wait(lambda: not self.port.missing(), self.plant_timeout):
                report.error = (f"plant not found within {self.plant_timeout:g} s: missing "
                                f"{', '.join(self.port.missing())}. Start the plant and clutch_manager, "
                                "then call identifier/run to retry")
                log.error(report.error)
                return
            log.info(f"run {report.number}: plant found, {len(self.plan)} experiments")
            run_plan(self.port, self.plan, self.params, self.settings, report, stopped=self._stop.is_set,
                     on_outcomes=self._publish_outcomes, warn=log.warning)
            if report.error is None:
                report.output = write_results(report, self.method, self.output,
                                              controller_nodes(), log.warning)
            if report.error is not None:
                log.error(report.error)
            elif report.output is not None:
                log.info(f"identified parameters written to {report.output}")
        except Exception as exc:  # noqa: BLE001 - the node stays up and says what happened
            report.error = f"run {report.number} aborted: {type(exc).__name__}: {exc}"
            log.error(report.error)
        finally:
            self.port.stop_answering()
            report.done = True
            if report.error is None:
                log.info(f"run {report.number} done in {report.wall_time:.2f} s wall: "
                         f"{report.succeeded} of {len(report.outcomes)} estimates succeeded")

    def _publish_outcomes(self, exp: Experiment, outcomes: list[Outcome]) -> None:
        for o in outcomes:
            self._result_pub.publish(self._to_message(o))
        self._log_outcomes(exp, outcomes)

    def _to_message(self, o: Outcome) -> IdentificationResult:
        d = o.as_dict()
        msg = IdentificationResult()
        if self.port.latest_ns is not None:
            from_ns(self.port.latest_ns, msg.header.stamp)
        msg.side, msg.bits, msg.method, msg.message, msg.success = d["side"], min(max(d["bits"], 0), 255), \
            d["method"], d["message"], d["success"]
        msg.cycles = int(d["cycles"])
        for key in ("k_eq", "initial_condition", "damped_period", "damped_frequency", "natural_frequency",
                    "damping_ratio", "log_decrement", "inertia", "damping", "inertia_error", "damping_error",
                    "coulomb_friction", "coulomb_friction_error", "inertia_ci", "damping_ci", "coulomb_friction_ci"):
            if hasattr(msg, key):  # interfaces built before the coulomb_fit fields
                setattr(msg, key, float(d[key]))
        return msg

    def _log_outcomes(self, exp: Experiment, outcomes: list[Outcome]) -> None:
        level, line = describe_outcomes(exp, outcomes, len(self.plan))
        if level == "error":
            self.get_logger().error(line)
        elif level == "warning":
            self.get_logger().warning(line)
        else:
            self.get_logger().info(line)


def controller_nodes() -> tuple[str, ...]:
    """Every node the identified parameters are for: each registered controller's, and the generic one."""
    return (*(registry.node_name(k) for k in registry.names()), "controller")


def main(args: list[str] | None = None) -> int:
    return run_node(IdentifierNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
