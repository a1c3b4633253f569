"""The identifier node's parameters: one table, declared once, and what they make of the run.

:class:`NodeSettings` is a dataclass whose fields describe themselves as node parameters
(:func:`dvsa_common.parameters.parameter`); :func:`declare_all` declares them with the physics
(:class:`~dvsa_sim.model.ActuatorParams`) and the catalogue values the ``coulomb_fit`` is told,
and turns them into the experiment plan, the procedure's :class:`~dvsa_ident.procedure.Settings`
and the port's :class:`~dvsa_ident.ros_port.Timeouts`. Plain: rclpy's parameter API through
:mod:`dvsa_common.rosutil`, no messages.
"""
from __future__ import annotations

from dataclasses import dataclass

from dvsa_common.parameters import parameter
from dvsa_common.rosutil import declare_dataclass, declare_field
from dvsa_sim.model import ActuatorParams, PlantEffects
from rclpy.node import Node

from .errors import PlanError
from .experiment import DEFAULT_BITS, METHODS, SIDES, Experiment, plan_experiments
from .procedure import Settings
from .ros_port import Timeouts


@dataclass(frozen=True)
class NodeSettings:
    """What to identify, how long to wait, where to write (node parameters)."""

    autostart: bool = parameter(True, "run the identification once the plant is seen")
    output: str = parameter("identified_params.yaml",
                            "path of the ROS parameter file written with the identified parameters")
    sides: tuple[str, ...] = parameter(SIDES, "sides to identify: motor (load clamped), load (motor clamped)")
    bits_levels: tuple[int, ...] = parameter(DEFAULT_BITS, "stiffness bits to identify at (1..7; bits 0 has no spring)")
    initial_conditions: tuple[float, ...] = parameter(
        (0.1, 0.2), "release deflections [rad], 0 < |IC| < 0.3, cycled over the experiments")
    all_combinations: bool = parameter(False, "run every initial condition at every bits level")
    record_duration: float = parameter(3.0, "ringdown recorded per experiment [s of graph time]", 0.01)
    skip_time: float = parameter(0.02, "graph time after the reset left out of the trace [s]: in realtime, "
                                 "states published before the reset may still be in flight", 0.0)
    method: str = parameter("log_decrement", "estimator whose values go into the parameter file (the paper's "
                            "is log_decrement)", choices=METHODS)
    min_cycles: int = parameter(3, "fewest usable complete cycles accepted", 1)
    service_timeout: float = parameter(5.0, "wall seconds to wait for a service answer or for actuator_state "
                                       "to confirm it", 0.01)
    plant_timeout: float = parameter(10.0, "wall seconds to wait for the plant's services and topics before a run",
                                     0.0)
    record_timeout: float = parameter(60.0, "wall seconds allowed per recorded ringdown", 0.01)
    # Known like the stiffness (catalogue), for coulomb_fit; the plant's profile file sets them too.
    encoder_counts: int = parameter(0, "encoder counts per revolution the coulomb_fit models (0: angles not "
                                    "quantised)", 0)
    truth_known: bool = parameter(True, "the physics parameters are the truth: report relative errors against "
                                  "them (else NaN)")


@dataclass(frozen=True)
class IdentifierConfig:
    """Everything the node's parameters chose."""

    physics: ActuatorParams
    node: NodeSettings
    plan: list[Experiment]
    settings: Settings   # the procedure's
    timeouts: Timeouts   # the port's


def declare_all(node: Node) -> IdentifierConfig:
    """Declare every parameter of the identifier node; ValueError for a plan with nothing to run."""
    physics = declare_dataclass(node, ActuatorParams)
    s = declare_dataclass(node, NodeSettings)
    efficiency = declare_field(node, PlantEffects, "gear_efficiency")
    friction = declare_field(node, PlantEffects, "coulomb_friction")  # the truth for F_c errors (0: none)
    try:
        plan = plan_experiments(s.sides, s.bits_levels, s.initial_conditions, s.all_combinations)
    except PlanError as exc:
        raise ValueError(f"identifier: {exc}") from None
    settings = Settings(s.record_duration, s.min_cycles, s.truth_known, float(efficiency), int(s.encoder_counts),
                        tuple(map(float, friction)) if any(friction) else None)
    return IdentifierConfig(physics, s, plan, settings, Timeouts(s.service_timeout, s.record_timeout, s.skip_time))


def describe(config: IdentifierConfig) -> list[str]:
    """The start-up line, then one line per experiment of the plan that cannot run (a warning each)."""
    s, plan = config.node, config.plan
    head = (f"{len(plan)} experiments ({', '.join(dict.fromkeys(e.side for e in plan))} x bits "
            f"{', '.join(map(str, s.bits_levels))}, IC {', '.join(f'{v:g}' for v in s.initial_conditions)} rad), "
            f"{s.record_duration:g} s each; {s.method} -> {s.output}"
            + ("" if s.truth_known else "; truth unknown: no relative errors"))
    return [head, *(f"{e.describe()} will not run: {e.problem}" for e in plan if not e.runnable)]
