"""A PD controller with model feedforward for the DVSA: a third-party controller, registered as ``pd``.

Per joint, with ``e = theta - theta_d`` and the nominal model's inverse dynamics of the reference
(paper eqs. 7-8, gravity-free: the actuator moves in a horizontal plane)::

    T_in  = I_m theta_dm'' + B_m theta_dm' + tau_s(theta_dm - theta_dL) - kp_m e_m - kd_m e_m'
    T_ext = I_L theta_dL'' + B_L theta_dL' - tau_s(theta_dm - theta_dL) - kp_L e_L - kd_L e_L'

``tau_s`` is the spring torque of the reference's deflection at the clutches in force (their rest
deflections phi_n included: :func:`dvsa_sim.model.spring_torque`). With an exact model the
feedforward alone would track; the PD terms correct the model's errors and the ZOH sampling.
Both joints are needed: the underactuated variant (T_ext = 0) is refused.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np
from dvsa_control.controller import Clutch, ControllerBase, Parameter
from dvsa_control.plant_status import NOMINAL, PlantStatus
from dvsa_control.trajectory import Reference
from dvsa_sim import model
from dvsa_sim.model import ActuatorParams
from numpy.typing import ArrayLike

# omega = 50 rad/s, critically damped, on each joint's own inertia: kp = I omega^2, kd = 2 I omega.
DEFAULT_KP = (12.5, 50.0)
DEFAULT_KD = (0.5, 2.0)
KP_RANGE = (0.0, 500.0)   # N*m/rad
KD_RANGE = (0.0, 5.0)     # N*m*s/rad: kd dt / I_m < 1 at 1 kHz keeps the sampled loop well damped


class PdError(ValueError):
    """A gain or a setting the PD controller cannot use (the message names it and its range)."""


def check_gain(value: ArrayLike, name: str, bounds: tuple[float, float]) -> np.ndarray:
    """``value`` as [motor, load] (a scalar applies to both) within ``bounds``, or PdError."""
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 2)
    if arr.size != 2 or not np.all(np.isfinite(arr)):
        raise PdError(f"PD gain {name} must be a finite scalar or [motor, load], got {np.asarray(value).tolist()}")
    lo, hi = bounds
    if np.any(arr < lo) or np.any(arr > hi):
        raise PdError(f"PD gain {name} must be in [{lo:g}, {hi:g}], got {arr.tolist()}")
    return arr


class PdController(ControllerBase):
    """Joint PD plus inverse-dynamics feedforward of the reference on the nominal model ``params``."""

    parameters = (
        Parameter("kp", DEFAULT_KP, "PD proportional gain [N*m/rad]: scalar or [motor, load]",
                  minimum=KP_RANGE[0], maximum=KP_RANGE[1], numbers=True),
        Parameter("kd", DEFAULT_KD, "PD derivative gain [N*m*s/rad]: scalar or [motor, load]",
                  minimum=KD_RANGE[0], maximum=KD_RANGE[1], numbers=True),
    )

    def __init__(self, params: ActuatorParams, dt: float = 1e-3, kp: ArrayLike = DEFAULT_KP,
                 kd: ArrayLike = DEFAULT_KD) -> None:
        self.params, self.dt = params, float(dt)
        self.kp, self.kd = check_gain(kp, "kp", KP_RANGE), check_gain(kd, "kd", KD_RANGE)
        self.inertia = np.array([params.motor_inertia, params.load_inertia])
        self.damping = np.array([params.motor_damping, params.load_damping])

    @classmethod
    def from_parameters(cls, params: ActuatorParams, dt: float, values: Mapping[str, Any], *,
                        underactuated: bool = False, warn: Callable[[str], None] | None = None) -> "PdController":
        if underactuated:
            raise PdError("the PD example needs both inputs (T_in and T_ext): underactuated=True is not supported")
        return cls(params, dt, values["kp"], values["kd"])

    def describe(self) -> list[str]:
        return [f"PD kp = {self.kp.tolist()} N*m/rad, kd = {self.kd.tolist()} N*m*s/rad, "
                "feedforward: nominal inverse dynamics of the reference"]

    def feedforward(self, ref: Reference, clutch: Clutch) -> np.ndarray:
        """[T_in, T_ext] [N*m] that move the nominal model exactly along ``ref`` (eqs. 7-8 inverted)."""
        tau_s = model.spring_torque(ref.position[0] - ref.position[1], clutch.bits, clutch.phi, self.params)
        return self.inertia * ref.acceleration + self.damping * ref.velocity + tau_s * np.array([1.0, -1.0])

    def update(self, t: float, q: np.ndarray, ref: Reference, clutch: Clutch,
               status: PlantStatus = NOMINAL) -> np.ndarray:
        """Torques [T_in, T_ext] [N*m], saturated at the torque limit. Stateless: a repeated ``t`` is harmless."""
        q = np.asarray(q, dtype=float)
        error, rate = q[[0, 2]] - ref.position, q[[1, 3]] - ref.velocity
        torque = self.feedforward(ref, clutch) - self.kp * error - self.kd * rate
        return model.saturate(torque, self.params.torque_limit)
