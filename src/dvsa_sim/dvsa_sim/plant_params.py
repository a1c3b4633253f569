"""The plant node's parameters: one table, declared once, and the :class:`~dvsa_sim.plant.Plant` they make.

:class:`NodeSettings` is a dataclass whose fields describe themselves as node parameters
(:func:`dvsa_common.parameters.parameter`); with the truth (:class:`~dvsa_sim.model.ActuatorParams`,
:class:`~dvsa_sim.model.PlantEffects`) they are all the plant node reads. Plain: rclpy's
parameter API through :mod:`dvsa_common.rosutil`, no messages.
"""
from __future__ import annotations

from dataclasses import dataclass

from dvsa_common.parameters import parameter
from dvsa_common.rosutil import declare_dataclass
from rclpy.node import Node

from .model import ActuatorParams, PlantEffects
from .plant import Plant, Sensor

MODES = ("realtime", "lockstep")


@dataclass(frozen=True)
class NodeSettings:
    """How the plant steps and what its sensors add (node parameters)."""

    mode: str = parameter("realtime", "realtime: 1 kHz wall clock; lockstep: step per command, publish /clock",
                          choices=MODES)
    dt: float = parameter(0.001, "step [s]", 1e-5, 0.1)
    initial_bits: int = parameter(0, "clutches engaged until clutch_state says otherwise", 0, 7)
    command_timeout: float = parameter(0.05, "older commands give zero torque [s, graph time]", 0.0)
    lockstep_timeout: float = parameter(1.0, "lockstep: wall seconds without a command before saying so", 0.01)
    max_catch_up: int = parameter(200, "realtime: most late steps run back to back", 1)
    backlash_substeps: int = parameter(20, "RK4 sub-steps per step when backlash > 0", 1)
    encoder_counts: int = parameter(0, "measured angles quantized to 2*pi/counts (0: off)", 0)
    angle_noise: float = parameter(0.0, "std of white noise on measured angles [rad]", 0.0)
    noise_seed: int = parameter(1, "seed of the measurement noise", 0)
    min_subscribers: int = parameter(
        0, "lockstep: do not step until joint_states has this many matched subscribers (e.g. 2: controller "
        "and recorder), so a fast run loses nothing to discovery", 0)
    # Settable while running (dvsa sets it per scenario): a run that ends on a stamp, not on whenever
    # the orchestrator noticed the end and stopped the controller, records the same steps every time.
    lockstep_end: float = parameter(
        0.0, "lockstep: hold the state at the first stamp >= this [s, graph time] (commands answering it do "
        "not step; 0: never); a later value resumes", 0.0, read_only=False)

    @property
    def lockstep(self) -> bool:
        return self.mode == "lockstep"


@dataclass(frozen=True)
class PlantConfig:
    """Everything the node's parameters chose: the truth and the settings."""

    physics: ActuatorParams
    effects: PlantEffects  # the truth only: controllers never read these
    settings: NodeSettings


def end_ns(lockstep_end: float) -> int:
    """``lockstep_end`` [s] as the plant's ``end_ns`` [ns] (0: never)."""
    return int(round(float(lockstep_end) * 1e9))


def declare_all(node: Node) -> PlantConfig:
    """Declare every parameter of the plant node (the truth first)."""
    return PlantConfig(declare_dataclass(node, ActuatorParams), declare_dataclass(node, PlantEffects),
                       declare_dataclass(node, NodeSettings))


def make_plant(config: PlantConfig) -> Plant:
    """The pure plant core the parameters describe (at t = 0, bits ``initial_bits``)."""
    s = config.settings
    plant = Plant(config.physics, s.dt, s.initial_bits, command_timeout=s.command_timeout, lockstep=s.lockstep,
                  sensor=Sensor(s.encoder_counts, s.angle_noise, s.noise_seed),
                  backlash_substeps=s.backlash_substeps, effects=config.effects)
    plant.end_ns = end_ns(s.lockstep_end)
    return plant


def describe(config: PlantConfig) -> str:
    """The start-up line: mode, step, bits and the true physics."""
    p, s, effects = config.physics, config.settings, config.effects
    return (f"{s.mode} plant, dt {s.dt * 1e3:g} ms, bits {s.initial_bits}, N {p.gear_ratio:g}, "
            f"K0 {p.k0:g} N*m/rad, I_m {p.motor_inertia:g}, I_L {p.load_inertia:g}, "
            f"B_m {p.motor_damping:g}, B_L {p.load_damping:g}, limit {p.torque_limit:g} N*m, "
            f"backlash {p.backlash:g} rad" + (f"; non-ideal: {effects}" if effects.enabled else ""))
