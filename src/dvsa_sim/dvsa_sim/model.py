"""The DVSA's equations (paper eqs. 1-8): the one place every package takes them from.

State ``q = [theta_m, dtheta_m, theta_L, dtheta_L]`` [rad, rad/s], input ``u = [T_in, T_ext]`` [N*m].
Spring n (n = 0, 1, 2) has stiffness ``2**n * K0`` and is engaged when bit n of ``bits`` is set;
it stores its rest deflection ``phi_n`` (eq. 3) so that engaging it never makes the torque jump.

Pure: numpy and scipy only, no ROS.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from typing import Any, Mapping, Sequence

import numpy as np
from dvsa_common.parameters import parameter
from scipy.linalg import expm

from .errors import ConfigError, InvalidBitsError, UnknownJointError

N_SPRINGS = 3
MAX_BITS = 2**N_SPRINGS - 1
JOINTS = ("motor", "load")
CLAMP_CHOICES = ("motor", "load", "none")


@dataclass(frozen=True)
class ActuatorParams:
    """Physical parameters of the actuator (``config/dvsa.yaml``).

    Attributes
    ----------
    gear_ratio : N, planetary reduction between springs and shafts [-].
    k0 : stiffness of the smallest spring [N*m/rad]; spring n has ``2**n * k0``.
    motor_inertia, load_inertia : I_m, I_L [kg*m^2].
    motor_damping, load_damping : B_m, B_L [N*m*s/rad].
    torque_limit : saturation of both input torques [N*m].
    backlash : half-width of the springs' dead zone [rad]; 0 makes the plant linear.
    """

    # The metadata describe each field as a ROS parameter (dvsa_common.rosutil.declare_dataclass):
    # the plant (truth) and the controllers (nominal model) declare them from here.
    gear_ratio: float = parameter(4.0, "N, gear ratio between springs and shafts [-]", 0.0)
    k0: float = parameter(7.16, "stiffness of the smallest spring K0 [N*m/rad]", 0.0)
    motor_inertia: float = parameter(0.005, "I_m [kg*m^2]", 0.0)
    load_inertia: float = parameter(0.02, "I_L [kg*m^2]", 0.0)
    motor_damping: float = parameter(0.05, "B_m [N*m*s/rad]", 0.0)
    load_damping: float = parameter(0.1, "B_L [N*m*s/rad]", 0.0)
    torque_limit: float = parameter(35.0, "saturation of T_in and T_ext [N*m]", 0.0)
    backlash: float = parameter(0.0, "dead-zone half-width of every spring [rad] (0: linear, exact stepping)", 0.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"{f.name} must be a finite number, got {value!r}")
        for name in ("gear_ratio", "k0", "motor_inertia", "load_inertia", "torque_limit"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("motor_damping", "load_damping", "backlash"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)!r}")

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


# Non-ideal effects of the plant: name -> (default, description with unit, minimum, maximum).
# One table for the ROS declaration (plant_node) and for `PlantEffects.from_parameters`.
TORQUE_DELAY_STEPS_MAX = 10_000


@dataclass(frozen=True)
class PlantEffects:
    """Non-ideal effects of the emulated plant, all off by default (``config/profiles/``).

    Kept apart from ActuatorParams on purpose: controllers read ActuatorParams as their nominal
    model and never see these. Backlash stays in ActuatorParams (eq. 5 has it).

    Attributes
    ----------
    coulomb_friction : (motor, load) Coulomb friction torque F_c [N*m], >= 0. A sliding joint
        feels -F_c sign(omega); a joint at rest stays exactly at rest while the torque driving it
        is within +-F_c (static and sliding levels are equal).
    gear_efficiency : eta in (0, 1] of each planetary stage between a joint and the springs
        (the paper's Fig. 2 has one stage on the motor side, one on the load side). Standard
        lossy-mesh model: the spring torque a joint feels is eta*tau when the spring drives the
        joint (power flows spring -> joint) and tau/eta when the joint drives the spring; motor
        to load through both stages therefore passes eta**2 of the power.
    torque_lag : first-order time constant tau [s] of the motor torque: tau T' + T = T_in. Only
        T_in: T_ext is the environment's torque on the load, applied as commanded.
    torque_delay_steps : whole plant steps by which both applied torques lag their commands.
    """

    # Described as node parameters like ActuatorParams (dvsa_common.rosutil.declare_dataclass);
    # __post_init__ checks what a ROS range cannot (arrays, the open end of (0, 1]).
    coulomb_friction: tuple[float, float] = parameter(
        (0.0, 0.0), "Coulomb friction torque [motor, load] with stiction [N*m], each >= 0")
    gear_efficiency: float = parameter(
        1.0, "efficiency eta of each planetary stage of the spring transmission, by direction of power flow, "
        "in (0, 1] [-]", 0.0, 1.0)
    torque_lag: float = parameter(0.0, "first-order time constant of the motor torque T_in [s], >= 0", 0.0)
    torque_delay_steps: int = parameter(
        0, "transport delay of both applied torques [whole steps], >= 0", 0, TORQUE_DELAY_STEPS_MAX)

    def __post_init__(self) -> None:
        fc = self.coulomb_friction
        try:
            if isinstance(fc, (str, bytes)):
                raise TypeError
            pair = tuple(float(v) for v in fc)  # type: ignore[union-attr]
        except (TypeError, ValueError):
            raise ConfigError(f"coulomb_friction must be two numbers [motor, load] N*m, got {fc!r}") from None
        if len(pair) != 2 or not all(math.isfinite(v) and v >= 0 for v in pair):
            raise ConfigError(f"coulomb_friction must be two finite numbers in [0, inf) N*m "
                              f"[motor, load], got {list(fc)!r}")
        object.__setattr__(self, "coulomb_friction", pair)
        eta = self.gear_efficiency
        if isinstance(eta, bool) or not isinstance(eta, (int, float)) or not (0.0 < eta <= 1.0):
            raise ConfigError(f"gear_efficiency must be in (0, 1], got {eta!r}")
        lag = self.torque_lag
        if isinstance(lag, bool) or not isinstance(lag, (int, float)) or not (math.isfinite(lag) and lag >= 0):
            raise ConfigError(f"torque_lag must be in [0, inf) s, got {lag!r}")
        d, most = self.torque_delay_steps, TORQUE_DELAY_STEPS_MAX
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or not 0 <= d <= most:
            raise ConfigError(f"torque_delay_steps must be an integer in [0, {most}] steps, got {d!r}")
        object.__setattr__(self, "gear_efficiency", float(eta))
        object.__setattr__(self, "torque_lag", float(lag))
        object.__setattr__(self, "torque_delay_steps", int(d))

    @property
    def enabled(self) -> bool:
        """True when any effect differs from the ideal plant (the exact ZOH path is then left)."""
        return self != PlantEffects()

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> "PlantEffects":
        """PlantEffects from a flat parameter mapping (its field names); other keys ignored."""
        return cls(**{k: values[k] for k in cls.field_names() if k in values})

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


def check_bits(bits: object) -> int:
    """Return ``bits`` as an int, or raise InvalidBitsError naming the valid range."""
    if isinstance(bits, bool) or not isinstance(bits, (int, np.integer)):
        raise InvalidBitsError(f"bits must be an integer 0..{MAX_BITS}, got {bits!r}")
    if not 0 <= int(bits) <= MAX_BITS:
        raise InvalidBitsError(f"bits must be in 0..{MAX_BITS} (3 springs), got {int(bits)}")
    return int(bits)


def check_joint(joint: str, choices: Sequence[str] = JOINTS) -> str:
    if joint not in choices:
        raise UnknownJointError(f"unknown joint {joint!r}: expected one of {', '.join(choices)}")
    return joint


def bits_label(bits: int) -> str:
    """The three stiffness bits as the paper writes them (2^2 2^1 2^0), e.g. 5 -> '101'; else the number."""
    return format(int(bits), "03b") if 0 <= int(bits) <= MAX_BITS else str(int(bits))


def engaged(bits: int) -> tuple[bool, bool, bool]:
    """Clutch n is engaged when bit n is set (Table 1)."""
    return _engaged(check_bits(bits))


@functools.lru_cache(maxsize=None)
def _engaged(bits: int) -> tuple[bool, bool, bool]:
    # Called every plant step (spring torque, preload): 8 possible answers, so cache them.
    return tuple(bool(bits >> n & 1) for n in range(N_SPRINGS))  # type: ignore[return-value]


def switched_rest_deflections(old_bits: int, new_bits: int, phi: np.ndarray, deflection: float) -> np.ndarray:
    """phi after switching ``old_bits`` -> ``new_bits`` at ``deflection`` [rad] (eq. 3).

    A spring that engages stores the current deflection, so it engages unloaded; one that
    disengages forgets its rest deflection.
    """
    out = np.array(phi, dtype=float)
    was = engaged(old_bits)
    for n, on in enumerate(engaged(new_bits)):
        if on and not was[n]:
            out[n] = deflection
        elif not on:
            out[n] = 0.0
    return out


def spring_stiffnesses(bits: int, k0: float) -> np.ndarray:
    """Stiffness beta_n * 2**n * K0 of each spring [N*m/rad] (eq. 2 without N)."""
    return np.array([2**n * k0 if on else 0.0 for n, on in enumerate(engaged(bits))])


def k_eq(bits: int, k0: float) -> float:
    """Equivalent stiffness bits * K0 [N*m/rad] (eq. 6 without N; Table 1)."""
    return float(check_bits(bits) * k0)


def dead_zone(x: np.ndarray | float, half_width: float) -> np.ndarray | float:
    """Backlash: zero inside +-half_width, linear with unit slope outside."""
    if half_width == 0.0:
        return x
    return np.sign(x) * np.maximum(np.abs(x) - half_width, 0.0)


def spring_torque(deflection: float, bits: int, phi: np.ndarray, params: ActuatorParams) -> float:
    """tau_s = N * sum_n beta_n 2**n K0 dz(delta - phi_n) [N*m] (eq. 5).

    Positive tau_s pulls the motor back and drives the load forward (eqs. 7-8).
    """
    k = spring_stiffnesses(bits, params.k0)
    return float(params.gear_ratio * np.dot(k, dead_zone(deflection - np.asarray(phi), params.backlash)))


def preload_torque(bits: int, phi: np.ndarray, params: ActuatorParams) -> float:
    """c = N * sum_n beta_n 2**n K0 phi_n, so that (backlash 0) tau_s = N K_eq delta - c [N*m]."""
    return float(params.gear_ratio * np.dot(spring_stiffnesses(bits, params.k0), phi))


def state_space(params: ActuatorParams, bits: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A, B) of eq. 18 for ``q = [theta_m, dtheta_m, theta_L, dtheta_L]``."""
    nk = params.gear_ratio * k_eq(bits, params.k0)
    im, il = params.motor_inertia, params.load_inertia
    a = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-nk / im, -params.motor_damping / im, nk / im, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [nk / il, 0.0, -nk / il, -params.load_damping / il],
    ])
    b = np.array([[0.0, 0.0], [1.0 / im, 0.0], [0.0, 0.0], [0.0, 1.0 / il]])
    return a, b


def clamped_state_space(params: ActuatorParams, bits: int, motor_clamped: bool,
                        load_clamped: bool) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) with a clamped joint's rows zeroed: it keeps its angle and zero velocity."""
    a, b = state_space(params, bits)
    for clamped, rows in ((motor_clamped, (0, 1)), (load_clamped, (2, 3))):
        if clamped:
            a[list(rows), :] = 0.0
            b[list(rows), :] = 0.0
    return a, b


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization: expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]."""
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a, b
    e = expm(block * dt)
    return e[:n, :n], e[:n, n:]


def saturate(torque: np.ndarray, limit: float) -> np.ndarray:
    return np.clip(torque, -limit, limit)


def accelerations(q: np.ndarray, u: np.ndarray, bits: int, phi: np.ndarray,
                  params: ActuatorParams) -> np.ndarray:
    """dq/dt of eqs. 7-8 with the backlash dead zone (the nonlinear case)."""
    tau_s = spring_torque(q[0] - q[2], bits, phi, params)
    return np.array([
        q[1],
        (u[0] - params.motor_damping * q[1] - tau_s) / params.motor_inertia,
        q[3],
        (u[1] - params.load_damping * q[3] + tau_s) / params.load_inertia,
    ])
