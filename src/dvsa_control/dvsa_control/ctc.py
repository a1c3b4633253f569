"""Computed-torque control (paper Section 4.2, eqs. 24-28), fully actuated and underactuated.

Fully actuated (eq. 25): ``T = M_hat T_hat + B_hat theta' + K_hat theta + [-c, +c]`` with
``T_hat = theta_d'' - kd (theta' - theta_d') - kp (theta - theta_d)`` (eq. 27) and
``K_hat = N K_eq(bits) [[1, -1], [-1, 1]]`` taken at the bits of this step. The plant's spring
torque is ``N K_eq delta - c`` with the preload ``c = preload_torque(bits, phi)`` of the rest
deflections (eq. 3), so ``[-c, +c]`` cancels it too. With exact estimates every joint's error
obeys ``e'' + kd e' + kp e = 0`` (eq. 28).

Underactuated (``T_ext = 0``, track theta_L): theta_L is a flat output. With
``tau_s = N K_eq delta - c`` (measured state) the load's derivatives are functions of the state:

    y = theta_L,  y'' = (tau_s - B_L y') / I_L,  y''' = (N K_eq (theta_m' - theta_L') - B_L y'') / I_L

and ``y'''' = (N K_eq (theta_m'' - y'') - B_L y''') / I_L``. Choosing ``y'''' = v`` (computed torque
on the flat output) needs ``theta_m'' = (I_L v + B_L y''') / (N K_eq) + y''``, hence
``T_in = I_m theta_m'' + B_m theta_m' + tau_s``. With
``v = y_d'''' - a3 e''' - a2 e'' - a1 e' - a0 e`` and ``s^4 + a3 s^3 + a2 s^2 + a1 s + a0 = (s^2 + kd s + kp)^2``
(the load's kp, kd) the load error obeys ``(d^2/dt^2 + kd d/dt + kp)^2 e = 0``: the fully actuated
error dynamics, twice. A cubic reference has y_d'''' = 0 inside its segments. At bits 0 the load
is not connected to the motor (N K_eq = 0): the controller warns and holds zero torque.
"""
from __future__ import annotations

import logging
from typing import Callable

import numpy as np
from dvsa_sim import model
from dvsa_sim.model import ActuatorParams
from numpy.typing import ArrayLike

from .controller import Clutch, ControllerBase, Parameter
from .errors import GainError
from .plant_status import NOMINAL, PlantStatus
from .trajectory import Reference

DEFAULT_KP = (2500.0, 2500.0)
"""Proportional gains [1/s^2] for [motor, load]: omega_n = 50 rad/s (8 Hz), well below the 1 kHz
rate (omega dt = 0.05) and far above the 0.3 Hz content of the 3 s cubic."""
DEFAULT_KD = (100.0, 100.0)
"""Derivative gains [1/s]: 2 omega_n, critically damped (no overshoot of the error)."""


def check_gains(kp: ArrayLike, kd: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """kp, kd as arrays of 2 (a scalar applies to both joints), finite and > 0, or raise GainError."""
    out = []
    for values, name in ((kp, "kp"), (kd, "kd")):
        arr = np.asarray(values, dtype=float).reshape(-1)
        if arr.size == 1:
            arr = np.repeat(arr, 2)
        if arr.size != 2:
            raise GainError(f"CTC gain {name} must be a scalar or 2 values [motor, load], got {arr.size}")
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise GainError(f"CTC gain {name} must be finite and > 0 (a stable eq. 28), got {arr.tolist()}")
        out.append(arr)
    return out[0], out[1]


class ComputedTorque(ControllerBase):
    """Computed-torque tracking of eqs. 25-27 with the estimated M_hat, B_hat from ``params``.

    Stateless: ``reset`` does nothing; K_hat and the preload follow ``clutch`` at every step.

    Sampled-data correction: the plant holds T for ``dt`` while the spring torque keeps changing,
    so the spring terms are evaluated at mid-step, ``delta + delta' dt / 2``. Without it the held
    ``K_hat theta`` lags by dt/2, which takes N K_eq dt / 2 (0.1 N*m*s/rad at bits 7) off the
    motor's commanded damping I_m kd (0.5 N*m*s/rad): eq. 28 would be off by 11 % of the initial
    error instead of 0.9 %. ``dt = 0`` gives the paper's continuous law unchanged.
    """

    parameters = (
        Parameter("kp", DEFAULT_KP, "CTC proportional gain [1/s^2]: scalar or [motor, load]", numbers=True),
        Parameter("kd", DEFAULT_KD, "CTC derivative gain [1/s]: scalar or [motor, load]", numbers=True),
    )

    @classmethod
    def from_parameters(cls, params: ActuatorParams, dt: float, values, *, underactuated: bool = False,
                        warn: Callable[[str], None] | None = None) -> "ComputedTorque":
        kp, kd = check_gains(values["kp"], values["kd"])
        return cls(params, kp, kd, dt, underactuated, warn)

    def describe(self) -> list[str]:
        return [f"kp = {self.kp.tolist()} 1/s^2, kd = {self.kd.tolist()} 1/s; K_hat = N K_eq(bits) [[1, -1], [-1, 1]], "
                f"N K_eq = {[round(self.stiffness(b), 3) for b in range(8)]} N*m/rad for bits 0..7"]

    def __init__(self, params: ActuatorParams, kp: ArrayLike = DEFAULT_KP, kd: ArrayLike = DEFAULT_KD,
                 dt: float = 1e-3, underactuated: bool = False, warn: Callable[[str], None] | None = None) -> None:
        if not (np.isfinite(dt) and dt >= 0):
            raise GainError(f"CTC dt must be >= 0 s, got {dt!r}")
        self.params, self.dt, self.underactuated = params, float(dt), bool(underactuated)
        self.kp, self.kd = check_gains(kp, kd)
        self.warn = warn or logging.getLogger(__name__).warning
        self.mass = np.array([params.motor_inertia, params.load_inertia])
        self.damping = np.array([params.motor_damping, params.load_damping])
        kp_l, kd_l = self.kp[1], self.kd[1]
        # (s^2 + kd s + kp)^2 = s^4 + a3 s^3 + a2 s^2 + a1 s + a0
        self.flat_gains = np.array([kp_l**2, 2 * kd_l * kp_l, kd_l**2 + 2 * kp_l, 2 * kd_l])
        self._warned = False

    def reset(self) -> None:
        self._warned = False

    def stiffness(self, bits: int) -> float:
        """N K_eq(bits) [N*m/rad]."""
        return self.params.gear_ratio * model.k_eq(bits, self.params.k0)

    def update(self, t: float, q: np.ndarray, ref: Reference, clutch: Clutch,
               status: PlantStatus = NOMINAL) -> np.ndarray:
        """Torques [T_in, T_ext] [N*m], saturated; ``status`` is accepted for the common interface
        (no integrator, nothing to freeze)."""
        q = np.asarray(q, dtype=float)
        theta, omega = q[[0, 2]], q[[1, 3]]
        nk = self.stiffness(clutch.bits)
        c = model.preload_torque(clutch.bits, clutch.phi, self.params)
        if self.underactuated:
            return model.saturate(self._flat(q, ref, nk, c), self.params.torque_limit)
        t_hat = ref.acceleration - self.kd * (omega - ref.velocity) - self.kp * (theta - ref.position)
        mid_deflection = theta[0] - theta[1] + 0.5 * self.dt * (omega[0] - omega[1])
        k_theta = nk * mid_deflection * np.array([1.0, -1.0])
        torque = self.mass * t_hat + self.damping * omega + k_theta + np.array([-c, c])
        return model.saturate(torque, self.params.torque_limit)

    def _flat(self, q: np.ndarray, ref: Reference, nk: float, c: float) -> np.ndarray:
        if nk == 0.0:
            if not self._warned:
                self._warned = True
                self.warn("bits 0: no spring engaged, T_in cannot move the load; holding zero torque")
            return np.zeros(2)
        self._warned = False
        p = self.params
        tau_s = nk * (q[0] - q[2]) - c
        y1 = q[3]
        y2 = (tau_s - p.load_damping * y1) / p.load_inertia
        y3 = (nk * (q[1] - q[3]) - p.load_damping * y2) / p.load_inertia
        e = np.array([q[2] - ref.position[1], y1 - ref.velocity[1], y2 - ref.acceleration[1], y3 - ref.jerk[1]])
        v = -self.flat_gains @ e
        acc_m = (p.load_inertia * v + p.load_damping * y3) / nk + y2
        return np.array([p.motor_inertia * acc_m + p.motor_damping * q[1] + tau_s, 0.0])
