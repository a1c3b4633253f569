"""The controller node's parameters: one table, declared once, and the line that says what it will do.

The node's own settings are :class:`NodeSettings` (a dataclass whose fields describe themselves as
node parameters, :func:`dvsa_common.parameters.parameter`); the physics is
:class:`~dvsa_sim.model.ActuatorParams`; the control law's are its class's
:class:`~dvsa_control.controller.Parameter` list. Plain: rclpy's parameter API through
:mod:`dvsa_common.rosutil`, no messages.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dvsa_common.parameters import parameter
from dvsa_common.rosutil import declare, declare_dataclass, declare_numbers
from dvsa_sim.model import ActuatorParams
from rclpy.node import Node

from . import registry
from .loop import ControlLoop


@dataclass(frozen=True)
class NodeSettings:
    """How the node runs the loop (node parameters)."""

    dt: float = parameter(0.001, "controller period = plant step [s] (the LQR is designed for it)", 1e-5, 0.1)
    min_subscribers: int = parameter(
        0, "answer states only once torque_command has this many matched subscribers (e.g. 2: plant and "
        "recorder), so a fast lockstep run loses no command", 0)
    ramp_time: float = parameter(
        ControlLoop.DEFAULT_RAMP_TIME, "a controller (re)started on a running plant (first state not at t = 0) "
        "ramps its torque linearly from zero over this long [s], so a restart gives no torque step", 0.0)
    require_reference: bool = parameter(
        False, "answer no state before a reference arrived (scenarios: the trajectory then starts on the step "
        "it names, not on whichever step the latched reference met)")
    underactuated: bool = parameter(False, "T_ext is not ours: command T_in only (T_ext = 0) and track theta_L")


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the node's parameters chose: the kind and its class, the model, the settings, the design."""

    kind: str
    cls: type
    physics: ActuatorParams
    settings: NodeSettings
    design: dict[str, Any]  # the control law's own parameters by name


def declare_all(node: Node, kind: str | None) -> ControllerConfig:
    """Declare every parameter of a controller node; ``kind`` None: the ``kind`` parameter chooses.

    Raises ValueError when ``kind`` is given and the ``kind`` parameter names another, and
    :class:`~dvsa_control.errors.UnknownControllerError` for a kind the registry does not have.
    """
    chosen = declare(node, "kind", kind or "lqr", "the registered controller this node runs (entry point "
                     f"group {registry.GROUP}: {', '.join(registry.names())})")
    if kind and chosen != kind:
        raise ValueError(f"parameter 'kind': this is the {kind} controller's executable, got {chosen!r}; "
                         f"run `controller --ros-args -p kind:={chosen}` instead")
    cls = registry.get(chosen)  # unknown: the error lists the registered ones
    physics = declare_dataclass(node, ActuatorParams)
    settings = declare_dataclass(node, NodeSettings)
    realtime = not node.get_parameter("use_sim_time").value
    design = {p.name: declare_numbers(node, p.name, p.default_for(realtime), p.description) if p.numbers else
              declare(node, p.name, p.default_for(realtime), p.description, minimum=p.minimum, maximum=p.maximum)
              for p in cls.parameters}
    return ControllerConfig(chosen, cls, physics, settings, design)


def describe(config: ControllerConfig) -> str:
    """The start-up line: which controller, how actuated, and the model it was designed on."""
    p, s = config.physics, config.settings
    mode = "underactuated (T_in only, tracks theta_L)" if s.underactuated else "fully actuated"
    return (f"{config.kind} controller, {mode}, dt {s.dt * 1e3:g} ms, limit {p.torque_limit:g} N*m, "
            f"I_m {p.motor_inertia:g}, I_L {p.load_inertia:g}, B_m {p.motor_damping:g}, "
            f"B_L {p.load_damping:g}, N {p.gear_ratio:g}, K0 {p.k0:g}")
