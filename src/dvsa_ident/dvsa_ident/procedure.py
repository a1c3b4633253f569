"""The identification procedure of the paper's Section 3, against a small port (pure).

Per experiment: set the stiffness bits, clamp the other joint, reset the free joint to the
initial condition and record its ringdown under zero torque; both estimators run on the trace.
How that is done is the port's business: :class:`~dvsa_ident.ros_port.RosPort` goes through the
graph's services and topics (the ``identifier`` node), :class:`InProcessPort` steps the pure
plant core directly (tests, benchmarks, studies), as ``dvsa_control.simulate`` mirrors the
controller graph. One procedure, so both give the same tables.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Protocol, Sequence

import numpy as np
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams, bits_label
from dvsa_sim.plant import Plant

from .errors import ExperimentError, OutputError
from .experiment import (METHODS, PARAMETERS, SIDES, SYMBOLS, Experiment, Outcome, aggregate, failed, identify,
                         parameter_yaml, write_parameter_file)


class ActuatorPort(Protocol):
    """What the procedure needs of an actuator. Each call raises ExperimentError naming what failed."""

    def set_bits(self, bits: int) -> float:
        """Engage ``bits`` and return once the plant runs with them; returns K_eq [N*m/rad] as reported."""
        ...

    def clamp(self, joint: str) -> None:
        """Clamp ``motor`` or ``load`` (``none`` releases both) and return once the plant shows it."""
        ...

    def ringdown(self, joint: str, position: Sequence[float], duration: float) -> tuple[np.ndarray, np.ndarray]:
        """Reset to ``position`` [rad] at rest, apply zero torque, return (t [s] from 0, angle of ``joint`` [rad])."""
        ...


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


@dataclass(frozen=True)
class Settings:
    """How to run and judge the experiments (the identifier node's parameters)."""

    record_duration: float = 3.0  # [s of graph time] per ringdown
    min_cycles: int = 3
    truth_known: bool = True      # params are the truth: report relative errors against them
    # What coulomb_fit is told (catalogue values, known like the stiffness): eta and the encoder.
    gear_efficiency: float = 1.0  # (0, 1]
    encoder_counts: int = 0       # counts per revolution; 0: angles not quantised
    coulomb_friction: tuple[float, float] | None = None  # [motor, load] N*m truth for F_c errors


def run_experiment(port: ActuatorPort, exp: Experiment, params: ActuatorParams, settings: Settings,
                   warn: Callable[[str], None] = lambda _m: None) -> list[Outcome]:
    """One experiment through ``port``; a failure becomes failed outcomes that say why."""
    if not exp.runnable:
        return failed(exp, str(exp.problem), params.gear_ratio, params.k0)
    try:
        k_eq = port.set_bits(exp.bits)
        if abs(k_eq - exp.bits * params.k0) > 1e-9 * max(1.0, abs(k_eq)):
            warn(f"the plant side says K_eq {k_eq:g} N*m/rad for bits {exp.bits}, the identifier's k0 gives "
                 f"{exp.bits * params.k0:g}: using the latter")
        port.clamp(exp.clamp)
        t, x = port.ringdown(exp.side, exp.reset_position, settings.record_duration)
    except ExperimentError as exc:
        return failed(exp, str(exc), params.gear_ratio, params.k0)
    truth, friction = None, None
    if settings.truth_known:
        i_name, b_name = PARAMETERS[exp.side]
        truth = (getattr(params, i_name), getattr(params, b_name))
        if settings.coulomb_friction is not None:
            friction = settings.coulomb_friction[SIDES.index(exp.side)]
    resolution = 2 * np.pi / settings.encoder_counts if settings.encoder_counts else 0.0
    return identify(exp, t, x, params.gear_ratio, params.k0, truth, min_cycles=settings.min_cycles,
                    efficiency=settings.gear_efficiency, resolution=resolution, friction_truth=friction)


def run_plan(port: ActuatorPort, plan: Sequence[Experiment], params: ActuatorParams, settings: Settings,
             report: RunReport, *, stopped: Callable[[], bool] = lambda: False,
             on_outcomes: Callable[[Experiment, list[Outcome]], None] = lambda _e, _o: None,
             warn: Callable[[str], None] = lambda _m: None) -> RunReport:
    """Every experiment of ``plan`` in order, then release the clamps; fills and returns ``report``."""
    start = time.monotonic()
    try:
        for exp in plan:
            if stopped():
                report.error = "stopped: the node is shutting down"
                return report
            outcomes = run_experiment(port, exp, params, settings, warn)
            report.outcomes += outcomes
            on_outcomes(exp, outcomes)
        try:
            port.clamp("none")
        except ExperimentError as exc:
            warn(f"could not release the clamps after the run: {exc}")
    finally:
        report.wall_time = time.monotonic() - start
    return report


def write_results(report: RunReport, method: str, output: str | Path, nodes: Sequence[str],
                  warn: Callable[[str], None] = lambda _m: None) -> Path | None:
    """Write the identified parameters (``method``'s estimates) for ``nodes``; sets report.error if none."""
    found = aggregate(report.outcomes, method)
    if not found:
        report.error = (f"no successful {method} experiment: {output} not written "
                        f"({len(report.outcomes) // len(METHODS)} experiments, all failed)")
        return None
    missing = [n for side in SIDES for n in PARAMETERS[side] if n not in found]
    if missing:
        warn(f"not identified: {', '.join(missing)} (no successful experiment on that side)")
    try:
        return write_parameter_file(output, parameter_yaml(found, nodes, method))
    except OutputError as exc:
        report.error = str(exc)
        return None


def describe_outcomes(exp: Experiment, outcomes: Sequence[Outcome], planned: int) -> tuple[str, str]:
    """(log level, line) summing up one experiment's estimates for the log."""
    head = f"{exp.index}/{planned} {exp.side} bits {bits_label(exp.bits)} IC {exp.initial_condition:g} rad"
    if not any(o.success for o in outcomes):
        reasons = list(dict.fromkeys(o.message for o in outcomes))
        return ("error" if exp.runnable else "warning"), f"{head}: not identified: {' | '.join(reasons)}"
    sym_i, sym_b = SYMBOLS[exp.side]
    parts = []
    for o in outcomes:
        if o.success:
            err = "" if math.isnan(o.inertia_error) else f" ({100 * o.inertia_error:+.2g} %, {100 * o.damping_error:+.2g} %)"
            parts.append(f"{o.method}: {sym_i} {o.inertia:.6g}, {sym_b} {o.damping:.6g}{err}")
        else:
            parts.append(f"{o.method} failed: {o.message}")
    return "info", f"{head}: " + " | ".join(parts)


class InProcessPort:
    """The port on the pure plant core, stepped here with zero torque (no ROS, no waits).

    ``plant`` may carry sensors (encoder, noise): the recorded angle is the measured one, as the
    identifier sees it over ROS.
    """

    def __init__(self, plant: Plant) -> None:
        self.plant = plant

    def set_bits(self, bits: int) -> float:
        self.plant.plan = ClutchPlan(bits, self.plant.stamp_ns * 1e-9)
        self.plant.step()  # the plan takes effect on the next step, as on the graph
        return bits * self.plant.actuator.params.k0

    def clamp(self, joint: str) -> None:
        self.plant.actuator.clamp(joint)

    def ringdown(self, joint: str, position: Sequence[float], duration: float) -> tuple[np.ndarray, np.ndarray]:
        act, plant = self.plant.actuator, self.plant
        act.reset(list(position), [0.0, 0.0])
        plant.command = None  # no controller: zero torque
        n = int(round(duration / act.dt))
        side = 0 if joint == "motor" else 1
        x = np.empty(n + 1)
        for k in range(n + 1):
            x[k] = plant.measured_position(plant.snapshot())[side]
            if k < n:
                plant.step()
        return np.arange(n + 1) * act.dt, x
