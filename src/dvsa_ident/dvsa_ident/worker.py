"""The identifier's runs, one at a time on a thread of their own (plain: threads and a logger, no rclpy).

A run waits (bounded) for the plant on the graph, runs the plan through the port
(:func:`~dvsa_ident.procedure.run_plan`), writes the identified parameters and logs what happened;
the node's executor spins meanwhile, so the port's bounded waits see the samples arrive. The
``identifier`` node owns one :class:`RunWorker` and only moves messages to and from it.
"""
from __future__ import annotations

import threading
from typing import Any, Callable, Protocol

from dvsa_common import names
from dvsa_control import registry

from .experiment import METHODS, Experiment, Outcome
from .identifier_params import IdentifierConfig
from .procedure import ActuatorPort, RunReport, describe_outcomes, run_plan, write_results


class Logger(Protocol):
    """What a run logs through (an rclpy logger has these; one severity per call site)."""

    def info(self, message: str) -> Any: ...
    def warning(self, message: str) -> Any: ...
    def error(self, message: str) -> Any: ...


class GraphPort(ActuatorPort, Protocol):
    """The procedure's port over the graph (:class:`~dvsa_ident.ros_port.RosPort`): it also finds the plant."""

    def wait(self, condition: Callable[[], bool], timeout: float) -> bool: ...
    def missing(self) -> list[str]: ...
    def stop_answering(self) -> None: ...


def controller_nodes() -> tuple[str, ...]:
    """Every node the identified parameters are for: each registered controller's, and the generic one."""
    return (*registry.node_names(), names.CONTROLLER)


class RunWorker:
    """Runs the identification of ``config`` through ``port``, one run at a time.

    ``publish(exp, outcomes)`` sends each experiment's outcomes (the node: on ``identification``);
    ``stop`` ends a run at its next bounded wait (shared with the port). ``runs`` holds every
    run's :class:`~dvsa_ident.procedure.RunReport`, the newest last.
    """

    def __init__(self, port: GraphPort, config: IdentifierConfig, log: Logger,
                 publish: Callable[[Experiment, list[Outcome]], None], stop: threading.Event) -> None:
        self.port, self.config, self.log, self._publish, self._stop = port, config, log, publish, stop
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.runs: list[RunReport] = []

    @property
    def busy(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> bool:
        """Start a run on the worker thread; False if one is running or the node is stopping."""
        with self._lock:
            if self.busy or self._stop.is_set():
                return False
            report = RunReport(len(self.runs) + 1)
            self.runs.append(report)
            self._thread = threading.Thread(target=self._run, args=(report,), name="identifier", daemon=True)
            self._thread.start()
        return True

    def request(self) -> tuple[bool, str]:
        """What ``identifier/run`` answers: (started, message) after trying to start a run."""
        if self._stop.is_set():
            return False, "shutting down"
        plan = self.config.plan
        if self.start():
            return True, f"started run {len(self.runs)}: {len(plan)} experiments"
        running = self.runs[-1] if self.runs else None
        return False, (f"busy: run {running.number} is at experiment "
                       f"{len(running.outcomes) // len(METHODS) + 1} of {len(plan)}" if running else "busy")

    def close(self) -> None:
        """Stop a run in progress (at its next bounded wait) and join the thread."""
        self._stop.set()
        self.port.stop_answering()
        if self._thread is not None:
            self._thread.join(timeout=2.0 + self.config.node.service_timeout)

    # -- the thread ----------------------------------------------------------------------------------
    def _run(self, report: RunReport) -> None:
        log, port, c = self.log, self.port, self.config
        timeout = c.node.plant_timeout
        try:
            if not port.wait(lambda: not port.missing(), timeout):
                report.error = (f"plant not found within {timeout:g} s: missing "
                                f"{', '.join(port.missing())}. Start the plant and clutch_manager, "
                                "then call identifier/run to retry")
                log.error(report.error)
                return
            log.info(f"run {report.number}: plant found, {len(c.plan)} experiments")
            run_plan(port, c.plan, c.physics, c.settings, report, stopped=self._stop.is_set,
                     on_outcomes=self._outcomes, warn=log.warning)
            if report.error is None:
                report.output = write_results(report, c.node.method, c.node.output, controller_nodes(), log.warning)
            if report.error is not None:
                log.error(report.error)
            elif report.output is not None:
                log.info(f"identified parameters written to {report.output}")
        except Exception as exc:  # noqa: BLE001 - the node stays up and says what happened
            report.error = f"run {report.number} aborted: {type(exc).__name__}: {exc}"
            log.error(report.error)
        finally:
            port.stop_answering()
            report.done = True
            if report.error is None:
                log.info(f"run {report.number} done in {report.wall_time:.2f} s wall: "
                         f"{report.succeeded} of {len(report.outcomes)} estimates succeeded")

    def _outcomes(self, exp: Experiment, outcomes: list[Outcome]) -> None:
        self._publish(exp, outcomes)
        level, line = describe_outcomes(exp, outcomes, len(self.config.plan))
        if level == "error":  # one call site per severity (rclpy refuses two)
            self.log.error(line)
        elif level == "warning":
            self.log.warning(line)
        else:
            self.log.info(line)
