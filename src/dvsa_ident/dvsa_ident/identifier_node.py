"""``identifier``: runs the paper's identification experiments over ROS and writes the results.

Everything goes through the graph (DESIGN.md): per experiment it sets the stiffness bits with
``clutch_manager/set_stiffness`` and waits until ``actuator_state`` shows them, clamps the other
joint (``plant/clamp``), resets the free joint to the initial condition (``plant/reset``), then
records ``joint_states`` for ``record_duration`` seconds of graph time while answering every
joint state with a zero ``torque_command`` stamped with that state's stamp (in lockstep this is
what advances the plant; in realtime it is a harmless zero). Both estimators run on the trace;
one IdentificationResult per estimator goes out on ``identification``. At the end it releases
the clamps and writes the identified parameters as a ROS parameter file for the controllers.

The experiments run on a worker thread as sequential steps with bounded waits; the executor
spins in the main thread, and the callbacks only move data (store a sample, send the zero).
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from dvsa_interfaces.msg import ActuatorState, IdentificationResult
from dvsa_interfaces.srv import Clamp, ResetState, SetStiffness
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from dvsa_common import names, qos
from dvsa_sim.model import JOINTS, ActuatorParams
from dvsa_common.rosutil import declare, declare_dataclass, from_ns, run_node, to_ns

from .errors import ExperimentError, OutputError, PlanError
from .experiment import (DEFAULT_BITS, METHODS, PARAMETERS, SIDES, SYMBOLS, Experiment, Outcome,
                         aggregate, bits_label, failed, identify, parameter_yaml, plan_experiments,
                         write_parameter_file)

POLL = 0.02  # [s] granularity of the worker's bounded waits (they also watch for close())


@dataclass
class RunReport:
    """What one run did: its outcomes (two per experiment), the file written, or why it stopped."""

    number: int
    outcomes: list[Outcome] = field(default_factory=list)
    output: Path | None = None
    error: str | None = None
    wall_time: float = 0.0
    done: bool = False

    @property
    def succeeded(self) -> int:
        return sum(o.success for o in self.outcomes)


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
        self.truth_known = declare(self, "truth_known", True, "the physics parameters are the truth: "
                                   "report relative errors against them (else NaN)")
        try:
            self.plan = plan_experiments(sides, bits_levels, ics, every)
        except PlanError as exc:
            raise ValueError(f"identifier: {exc}") from None

        self._lock = threading.Lock()
        self._state_cond = threading.Condition()
        self._stop = threading.Event()
        self._worker: threading.Thread | None = None
        self.runs: list[RunReport] = []
        # data moved by the callbacks (guarded by _lock / _state_cond)
        self._latest_ns: int | None = None
        self._answering = False
        self._recording = False
        self._record_after_ns = 0
        self._record_end_ns = 0
        self._joint = 0
        self._times: list[int] = []
        self._angles: list[float] = []
        self._bad_samples = 0
        self._recorded = threading.Event()
        self._plant_state: tuple[int, bool, bool] | None = None  # (bits, motor_clamped, load_clamped)
        self._skipped_steps = 0  # realtime plant: steps skipped after a stall (time jumps, physics does not)

        self._command = JointState(name=list(JOINTS), effort=[0.0, 0.0])
        self._command_pub = self.create_publisher(JointState, names.TORQUE_COMMAND, qos.COMMAND)
        self._result_pub = self.create_publisher(IdentificationResult, names.IDENTIFICATION, qos.RESULTS)
        self.create_subscription(JointState, names.JOINT_STATES, self._on_joint_states, qos.STREAM)
        self.create_subscription(ActuatorState, names.ACTUATOR_STATE, self._on_actuator_state, qos.STREAM)
        self._services_used = {
            names.SET_STIFFNESS: self.create_client(SetStiffness, names.SET_STIFFNESS),
            names.CLAMP: self.create_client(Clamp, names.CLAMP),
            names.RESET: self.create_client(ResetState, names.RESET),
        }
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
        with self._lock:
            self._answering = self._recording = False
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
        with self._state_cond:
            self._plant_state = (int(msg.bits), bool(msg.motor_clamped), bool(msg.load_clamped))
            self._skipped_steps = int(msg.skipped_steps)
            self._state_cond.notify_all()

    def _on_joint_states(self, msg: JointState) -> None:
        stamp = to_ns(msg.header.stamp)
        with self._lock:
            self._latest_ns = stamp
            if not self._answering:
                return
            if self._recording and stamp > self._record_after_ns and (not self._times or stamp > self._times[-1]):
                try:
                    angle = msg.position[list(msg.name).index(JOINTS[self._joint])]
                except (ValueError, IndexError):
                    self._bad_samples += 1
                else:
                    self._times.append(stamp)
                    self._angles.append(float(angle))
                    if stamp >= self._record_end_ns:
                        self._recording = False
                        self._recorded.set()
        self._answer(msg.header.stamp)

    def _answer(self, stamp: Any) -> None:
        self._command.header.stamp = stamp
        self._command_pub.publish(self._command)

    # -- the worker ------------------------------------------------------------------------------
    def _run(self, report: RunReport) -> None:
        start = time.monotonic()
        log = self.get_logger()
        try:
            missing = self._wait_for_plant(self.plant_timeout)
            if missing:
                report.error = (f"plant not found within {self.plant_timeout:g} s: missing {', '.join(missing)}. "
                                "Start the plant and clutch_manager, then call identifier/run to retry")
                log.error(report.error)
                return
            log.info(f"run {report.number}: plant found, {len(self.plan)} experiments")
            for exp in self.plan:
                if self._stop.is_set():
                    report.error = "stopped: the node is shutting down"
                    return
                outcomes = self._experiment(exp)
                report.outcomes += outcomes
                for o in outcomes:
                    self._result_pub.publish(self._to_message(o))
                self._log_outcomes(exp, outcomes)
            try:
                self._call(names.CLAMP, Clamp.Request(joint="none"), "clamp none")
            except ExperimentError as exc:
                log.warning(f"could not release the clamps after the run: {exc}")
            report.output = self._write(report)
        except Exception as exc:  # noqa: BLE001 - the node stays up and says what happened
            report.error = f"run {report.number} aborted: {type(exc).__name__}: {exc}"
            log.error(report.error)
        finally:
            with self._lock:
                self._answering = self._recording = False
            report.wall_time = time.monotonic() - start
            report.done = True
            if report.error is None:
                log.info(f"run {report.number} done in {report.wall_time:.2f} s wall: "
                         f"{report.succeeded} of {len(report.outcomes)} estimates succeeded")

    def _wait_for_plant(self, timeout: float) -> list[str]:
        """Wait (bounded) for the services and topics the experiments use; return what is missing."""
        ns = self.get_namespace().rstrip("/")

        def missing() -> list[str]:
            gone = [f"service {ns}/{n}" for n, c in self._services_used.items() if not c.service_is_ready()]
            for topic in (names.JOINT_STATES, names.ACTUATOR_STATE):
                if self.count_publishers(topic) == 0:
                    gone.append(f"topic {ns}/{topic} (no publisher)")
            return gone

        deadline = time.monotonic() + timeout
        while True:
            gone = missing()
            if not gone or time.monotonic() >= deadline or self._stop.wait(POLL):
                return gone

    def _experiment(self, exp: Experiment) -> list[Outcome]:
        params = self.params
        if not exp.runnable:
            return failed(exp, str(exp.problem), params.gear_ratio, params.k0)
        try:
            reply = self._call(names.SET_STIFFNESS, SetStiffness.Request(bits=exp.bits), f"set_stiffness({exp.bits})")
            if abs(reply.k_eq - exp.bits * params.k0) > 1e-9 * max(1.0, abs(reply.k_eq)):
                self.get_logger().warning(f"clutch_manager says K_eq {reply.k_eq:g} N*m/rad for bits {exp.bits}, "
                                          f"the identifier's k0 gives {exp.bits * params.k0:g}: using the latter")
            self._await_plant_state(lambda s: s[0] == exp.bits, f"actuator_state showing bits {exp.bits}")
            self._call(names.CLAMP, Clamp.Request(joint=exp.clamp), f"clamp {exp.clamp}")
            want = (exp.clamp == "motor", exp.clamp == "load")
            self._await_plant_state(lambda s: s[0] == exp.bits and s[1:] == want,
                                    f"actuator_state showing the {exp.clamp} clamped")
            t, x = self._release_and_record(exp)
        except ExperimentError as exc:
            return failed(exp, str(exc), params.gear_ratio, params.k0)
        truth = None
        if self.truth_known:
            i_name, b_name = PARAMETERS[exp.side]
            truth = (getattr(params, i_name), getattr(params, b_name))
        return identify(exp, t, x, params.gear_ratio, params.k0, truth, min_cycles=self.min_cycles)

    def _call(self, name: str, request: Any, what: str) -> Any:
        """Call a plant-side service with bounded waits; raise ExperimentError naming it if it fails."""
        client = self._services_used[name]
        full = f"{self.get_namespace().rstrip('/')}/{name}"
        if not self._wait(client.service_is_ready, self.service_timeout):
            raise ExperimentError(f"{what}: service {full} not available within {self.service_timeout:g} s "
                                  "(is the plant / clutch_manager running?)")
        answered = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _f: answered.set())
        if not self._wait(answered, self.service_timeout) and not future.done():
            client.remove_pending_request(future)
            raise ExperimentError(f"{what}: service {full} did not answer within {self.service_timeout:g} s")
        response = future.result()
        if response is None or not response.success:
            reason = getattr(response, "message", "no response")
            raise ExperimentError(f"{what} failed: {full} answered: {reason}")
        return response

    def _wait(self, condition: Callable[[], bool] | threading.Event, timeout: float) -> bool:
        """Wait until ``condition`` holds, at most ``timeout`` wall seconds, or until close()."""
        event = condition if isinstance(condition, threading.Event) else None
        check = event.is_set if event is not None else condition
        deadline = time.monotonic() + timeout
        while not check():
            left = deadline - time.monotonic()
            if self._stop.is_set() or left <= 0:
                return check()
            if event is not None:
                event.wait(min(POLL, left))
            else:
                time.sleep(min(0.002, left))
        return True

    def _await_plant_state(self, predicate: Callable[[tuple[int, bool, bool]], bool], what: str) -> None:
        deadline = time.monotonic() + self.service_timeout
        with self._state_cond:
            while not (self._plant_state is not None and predicate(self._plant_state)):
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set():
                    raise ExperimentError(f"no {what} within {self.service_timeout:g} s "
                                          f"(last seen: {self._describe_state()})")
                self._state_cond.wait(min(left, POLL))

    def _describe_state(self) -> str:
        s = self._plant_state
        if s is None:
            return "no actuator_state received"
        clamped = "motor" if s[1] else "load" if s[2] else "none"
        return f"bits {s[0]}, clamped {clamped}"

    def _release_and_record(self, exp: Experiment) -> tuple[np.ndarray, np.ndarray]:
        """Reset to the IC, then answer every state with zero torque and record the free joint."""
        with self._lock:
            self._times, self._angles, self._bad_samples = [], [], 0
            self._joint = JOINTS.index(exp.side)
            self._recorded.clear()
        position = list(exp.reset_position)
        self._call(names.RESET, ResetState.Request(position=position, velocity=[0.0, 0.0]),
                   f"reset to {position} rad")
        skip_ns, length_ns = int(round(self.skip_time * 1e9)), int(round(self.record_duration * 1e9))
        skipped_before = self._skipped_steps
        with self._lock:
            latest = self._latest_ns
            # samples stamped after the newest state seen when the reset was confirmed are post-reset
            self._record_after_ns = (latest if latest is not None else -1) + skip_ns
            self._record_end_ns = self._record_after_ns + length_ns
            self._answering = self._recording = True
        if latest is not None:
            self._answer(from_ns(latest))  # the plant may be waiting on a state we already have
        got = self._wait(self._recorded, self.record_timeout)
        with self._lock:
            self._answering = self._recording = False
            times, angles, bad = np.array(self._times, dtype=np.int64), np.array(self._angles), self._bad_samples
        if bad:
            self.get_logger().warning(f"{exp.describe()}: {bad} joint_states without the {exp.side} joint ignored")
        skipped = self._skipped_steps - skipped_before
        if skipped > 0:
            raise ExperimentError(f"the plant skipped {skipped} steps during the ringdown (a stall longer than "
                                  "its max_catch_up): its stamps no longer follow the physics, trace discarded")
        if not got:
            span = (times[-1] - times[0]) * 1e-9 if times.size > 1 else 0.0
            raise ExperimentError(f"recorded only {times.size} samples ({span:.3f} s of the {self.record_duration:g} s "
                                  f"of graph time) within record_timeout {self.record_timeout:g} s wall: "
                                  "is the plant stepping (lockstep: is anything else commanding it)?")
        return (times - times[0]) * 1e-9, angles

    def _to_message(self, o: Outcome) -> IdentificationResult:
        d = o.as_dict()
        msg = IdentificationResult()
        if self._latest_ns is not None:
            from_ns(self._latest_ns, msg.header.stamp)
        msg.side, msg.bits, msg.method, msg.message, msg.success = d["side"], min(max(d["bits"], 0), 255), \
            d["method"], d["message"], d["success"]
        msg.cycles = int(d["cycles"])
        for key in ("k_eq", "initial_condition", "damped_period", "damped_frequency", "natural_frequency",
                    "damping_ratio", "log_decrement", "inertia", "damping", "inertia_error", "damping_error"):
            setattr(msg, key, float(d[key]))
        return msg

    def _log_outcomes(self, exp: Experiment, outcomes: list[Outcome]) -> None:
        log = self.get_logger()
        head = f"{exp.index}/{len(self.plan)} {exp.side} bits {bits_label(exp.bits)} IC {exp.initial_condition:g} rad"
        if not any(o.success for o in outcomes):
            reasons = list(dict.fromkeys(o.message for o in outcomes))
            line = f"{head}: not identified: {' | '.join(reasons)}"
            if exp.runnable:
                log.error(line)
            else:
                log.warning(line)
            return
        sym_i, sym_b = SYMBOLS[exp.side]
        parts = []
        for o in outcomes:
            if o.success:
                err = "" if math.isnan(o.inertia_error) else \
                    f" ({100 * o.inertia_error:+.2g} %, {100 * o.damping_error:+.2g} %)"
                parts.append(f"{o.method}: {sym_i} {o.inertia:.6g}, {sym_b} {o.damping:.6g}{err}")
            else:
                parts.append(f"{o.method} failed: {o.message}")
        log.info(f"{head}: " + " | ".join(parts))

    def _write(self, report: RunReport) -> Path | None:
        log = self.get_logger()
        found = aggregate(report.outcomes, self.method)
        if not found:
            report.error = (f"no successful {self.method} experiment: {self.output} not written "
                            f"({len(report.outcomes) // len(METHODS)} experiments, all failed)")
            log.error(report.error)
            return None
        missing = [n for side in SIDES for n in PARAMETERS[side] if n not in found]
        if missing:
            log.warning(f"not identified: {', '.join(missing)} (no successful experiment on that side)")
        text = parameter_yaml(found, (names.LQR_CONTROLLER, names.CTC_CONTROLLER), self.method)
        try:
            path = write_parameter_file(self.output, text)
        except OutputError as exc:
            report.error = str(exc)
            log.error(report.error)
            return None
        summary = ", ".join(f"{n} {a.mean:.6g} (std {a.std:.2g}, n {a.count})" for n, a in found.items())
        log.info(f"identified parameters written to {path}: {summary}")
        return path


def main(args: list[str] | None = None) -> int:
    return run_node(IdentifierNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
