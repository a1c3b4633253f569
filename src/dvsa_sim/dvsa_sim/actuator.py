"""The emulated actuator as a plain object: state, clutches, clamps and one exact step.

The plant node is a thin ROS adapter around :class:`Actuator`; tests and the no-ROS reference
simulations drive it directly. Every method that takes outside input validates it first and
raises a :class:`~dvsa_sim.errors.DvsaInputError` without touching the state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import model
from .errors import InvalidCommandError, InvalidStateError
from .model import ActuatorParams, PlantEffects
from .nonideal import EffectStepper


@dataclass(frozen=True)
class Snapshot:
    """Everything the plant publishes about one step (plain values, SI units)."""

    step: int
    time: float
    position: tuple[float, float]
    velocity: tuple[float, float]
    effort: tuple[float, float]
    bits: int
    k_eq: float
    deflection: float
    spring_torque: float
    engage_deflection: tuple[float, float, float]
    motor_clamped: bool
    load_clamped: bool


def finite_vector(values: Sequence[float], length: int, what: str, error: type[Exception]) -> np.ndarray:
    """Return ``values`` as a float array of ``length`` finite entries, or raise ``error``."""
    if type(values) is np.ndarray and values.shape == (length,) and values.dtype == np.float64:
        if all(map(math.isfinite, values.tolist())):  # the per-step path: ~10x faster than np.isfinite
            return values.copy()
    try:
        arr = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise error(f"{what} must be {length} numbers: {exc}") from None
    if arr.size != length:
        raise error(f"{what} must have {length} entries [motor, load], got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise error(f"{what} must be finite, got {arr.tolist()}")
    return arr


class Actuator:
    """Two inertias coupled by three clutched springs, stepped at ``dt`` with zero-order hold.

    Parameters
    ----------
    params : the physical parameters.
    dt : step [s].
    bits : initial clutch configuration 0..7.
    backlash_substeps : RK4 sub-steps per step when ``params.backlash > 0`` (nonlinear case).
    effects : non-ideal effects (friction, gear efficiency, lag, delay). With all off (the
        default) a step is exactly today's: exact ZOH, or RK4 with backlash. With any on, the
        event-located exact stepping of :mod:`dvsa_sim.nonideal` runs instead (backlash
        included, as gap-edge events), and :meth:`step` returns the torques that acted. The
        effects keep a mode (sliding, stuck, gap zone) read from the state: change the state
        only through reset, clamp and set_bits, which rebuild it.
    """

    def __init__(self, params: ActuatorParams, dt: float = 1e-3, bits: int = 0,
                 backlash_substeps: int = 20, effects: PlantEffects | None = None) -> None:
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if backlash_substeps < 1:
            raise ValueError(f"backlash_substeps must be >= 1, got {backlash_substeps}")
        self.params = params
        self.dt = float(dt)
        self.backlash_substeps = int(backlash_substeps)
        self.q = np.zeros(4)
        self.phi = np.zeros(model.N_SPRINGS)
        self.bits = model.check_bits(bits)
        self.motor_clamped = False
        self.load_clamped = False
        self.step_count = 0
        self.applied = np.zeros(2)
        self._discrete: dict[tuple[int, bool, bool], tuple[np.ndarray, np.ndarray]] = {}
        self._preload_key: tuple[int, bytes] | None = None
        self._preload_value = 0.0
        self.effects = effects if effects is not None else PlantEffects()
        self._effects: EffectStepper | None = None
        if self.effects.enabled:
            self._effects = EffectStepper(params, self.effects, self.dt)
            # bound per instance, so the ideal 1 kHz path does not even test for effects
            self.step = self._step_with_effects  # type: ignore[method-assign]

    # -- inputs -------------------------------------------------------------------------------
    def set_bits(self, bits: int) -> None:
        """Switch all three clutches at once. A spring that engages stores phi_n = delta (eq. 3)."""
        new = model.check_bits(bits)
        self.phi = model.switched_rest_deflections(self.bits, new, self.phi, self.deflection)
        self.bits = new
        self._changed()

    def clamp(self, joint: str) -> None:
        """Hold ``motor`` or ``load`` at its current angle with zero velocity; ``none`` releases both."""
        model.check_joint(joint, model.CLAMP_CHOICES)
        self.motor_clamped = joint == "motor"
        self.load_clamped = joint == "load"
        self._hold_clamped()
        self._changed()

    def reset(self, position: Sequence[float], velocity: Sequence[float] = (0.0, 0.0)) -> None:
        """Place the joints at ``position`` [rad] and ``velocity`` [rad/s] with unloaded rest deflections."""
        pos = finite_vector(position, 2, "position", InvalidStateError)
        vel = finite_vector(velocity, 2, "velocity", InvalidStateError)
        self.q = np.array([pos[0], vel[0], pos[1], vel[1]])
        self.phi = np.zeros(model.N_SPRINGS)
        self._hold_clamped()
        self._changed()

    def _changed(self) -> None:
        if self._effects is not None:  # its mode (stuck, sliding, gap zone) is read from the state
            self._effects.invalidate()

    def _hold_clamped(self) -> None:
        if self.motor_clamped:
            self.q[1] = 0.0
        if self.load_clamped:
            self.q[3] = 0.0

    # -- dynamics -----------------------------------------------------------------------------
    def _zoh(self) -> tuple[np.ndarray, np.ndarray]:
        key = (self.bits, self.motor_clamped, self.load_clamped)
        if key not in self._discrete:
            a, b = model.clamped_state_space(self.params, *key)
            self._discrete[key] = model.zoh(a, b, self.dt)
        return self._discrete[key]

    def _preload(self) -> float:
        """model.preload_torque for the current bits and phi, recomputed only when they change."""
        key = (self.bits, self.phi.tobytes())
        if self._preload_key != key:
            self._preload_key, self._preload_value = key, model.preload_torque(self.bits, self.phi, self.params)
        return self._preload_value

    def step(self, torque: Sequence[float] = (0.0, 0.0)) -> np.ndarray:
        """Advance one ``dt`` holding ``torque = [T_in, T_ext]`` [N*m]; returns the saturated torques."""
        u = model.saturate(finite_vector(torque, 2, "torque", InvalidCommandError), self.params.torque_limit)
        held = self.q.copy()
        if self.params.backlash == 0.0:
            ad, bd = self._zoh()
            # The rest deflections act as a constant torque pair (+c on the motor, -c on the load).
            c = self._preload()
            self.q = ad @ self.q + bd @ (u + np.array([c, -c]))
        else:
            self._rk4(u)
        # A clamp is a hold, not a stiff spring: restore the angle exactly (expm rounds it).
        if self.motor_clamped:
            self.q[0:2] = held[0], 0.0
        if self.load_clamped:
            self.q[2:4] = held[2], 0.0
        self.applied = u
        self.step_count += 1
        return u

    def _step_with_effects(self, torque: Sequence[float] = (0.0, 0.0)) -> np.ndarray:
        """:meth:`step` with the effects on: returns the torques that acted, averaged over the step
        (the delayed command, and T_in through the lag) [N*m]."""
        u = model.saturate(finite_vector(torque, 2, "torque", InvalidCommandError), self.params.torque_limit)
        assert self._effects is not None
        held = self.q.copy()
        self.q, applied = self._effects.step(self.q, u, self.bits, self.phi,
                                             (self.motor_clamped, self.load_clamped))
        if self.motor_clamped:
            self.q[0:2] = held[0], 0.0
        if self.load_clamped:
            self.q[2:4] = held[2], 0.0
        self.applied = applied
        self.step_count += 1
        return applied

    def _rk4(self, u: np.ndarray) -> None:
        h = self.dt / self.backlash_substeps
        mask = np.array([not self.motor_clamped] * 2 + [not self.load_clamped] * 2, dtype=float)

        def f(q: np.ndarray) -> np.ndarray:
            return mask * model.accelerations(q, u, self.bits, self.phi, self.params)

        q = self.q
        for _ in range(self.backlash_substeps):
            k1 = f(q)
            k2 = f(q + 0.5 * h * k1)
            k3 = f(q + 0.5 * h * k2)
            k4 = f(q + h * k3)
            q = q + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.q = q

    # -- outputs ------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.step_count * self.dt

    @property
    def deflection(self) -> float:
        return float(self.q[0] - self.q[2])

    @property
    def spring_torque(self) -> float:
        return model.spring_torque(self.deflection, self.bits, self.phi, self.params)

    def snapshot(self) -> Snapshot:
        q = self.q
        return Snapshot(
            step=self.step_count, time=self.time,
            position=(float(q[0]), float(q[2])), velocity=(float(q[1]), float(q[3])),
            effort=(float(self.applied[0]), float(self.applied[1])),
            bits=self.bits, k_eq=model.k_eq(self.bits, self.params.k0),
            deflection=self.deflection, spring_torque=self.spring_torque,
            engage_deflection=tuple(float(p) for p in self.phi),  # type: ignore[arg-type]
            motor_clamped=self.motor_clamped, load_clamped=self.load_clamped,
        )
