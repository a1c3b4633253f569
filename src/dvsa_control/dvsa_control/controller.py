"""The one interface both controllers implement, and the plain values they take (pure, no ROS).

A controller answers one plant state per step: ``update(t, q, ref, clutch) -> [T_in, T_ext]``
with ``q = [theta_m, dtheta_m, theta_L, dtheta_L]`` [rad, rad/s]. The LQR servo
(:mod:`dvsa_control.lqr`) and computed-torque control (:mod:`dvsa_control.ctc`) both implement
:class:`Controller`, so one node class and one simulation loop drive either.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np
from dvsa_sim import model
from numpy.typing import ArrayLike

from .trajectory import CubicTrajectory, Reference

KINDS = ("lqr", "ctc", "mpc")


@dataclass(frozen=True)
class Clutch:
    """The clutches as the plant has them: ``bits`` 0..7 and each spring's rest deflection phi_n [rad]."""

    bits: int
    phi: np.ndarray = field(default_factory=lambda: np.zeros(model.N_SPRINGS))

    def switched(self, bits: int, deflection: float) -> "Clutch":
        """The clutches after switching to ``bits`` at ``deflection`` [rad] (eq. 3, as the plant does).

        A spring that engages stores phi_n = deflection; one that disengages forgets its phi_n.
        """
        bits = model.check_bits(bits)
        return Clutch(bits, model.switched_rest_deflections(self.bits, bits, self.phi, deflection))


@runtime_checkable
class Controller(Protocol):
    """A tracking controller of the DVSA, called once per plant step of ``dt``."""

    underactuated: bool

    def update(self, t: float, q: np.ndarray, ref: Reference, clutch: Clutch) -> np.ndarray:
        """Torques [T_in, T_ext] [N*m], saturated, answering state ``q`` at time ``t`` [s].

        Calling it twice with the same ``t`` answers the new ``q`` without advancing any
        internal state twice (a republished plant state).
        """
        ...

    def reset(self) -> None:
        """Forget internal state (the LQR integrator)."""
        ...


class ReferenceHolder:
    """The reference in force: the latest valid trajectory from its start time, else a hold.

    Before any trajectory the reference holds the first measured position. A trajectory with
    start ``None`` starts at the next sample's time (a stamp of zero on the ``reference`` topic).
    """

    def __init__(self) -> None:
        self.trajectory: CubicTrajectory | None = None
        self.start: float | None = None
        self._hold: np.ndarray | None = None

    def set(self, trajectory: CubicTrajectory, start: float | None) -> None:
        """Replace the trajectory; ``start`` [s, graph clock] or None for 'at the next sample'."""
        self.trajectory, self.start = trajectory, start

    def sample(self, t: float, q: ArrayLike, preview_steps: int = 0, dt: float = 1e-3) -> Reference:
        """The reference at ``t`` [s] given the measured state ``q`` (for the initial hold).

        ``preview_steps`` > 0 (a controller's ``preview_steps``) also fills ``Reference.preview``
        with the next ``preview_steps`` steps of ``dt`` [s].
        """
        q = np.asarray(q, dtype=float)
        if self._hold is None:
            self._hold = q[[0, 2]].copy()
        if self.trajectory is None:
            return Reference.hold(self._hold, preview_steps, dt)
        if self.start is None:
            self.start = t
        ref = self.trajectory.reference(t - self.start)
        if preview_steps > 0:
            ref = replace(ref, preview=self.trajectory.preview(t - self.start, preview_steps, dt))
        return ref


def make_controller(kind: str, params: model.ActuatorParams, dt: float, *, underactuated: bool = False,
                    q_weight: ArrayLike | None = None, r_weight: ArrayLike | None = None,
                    kp: ArrayLike | None = None, kd: ArrayLike | None = None) -> Controller:
    """Build the ``lqr`` or ``ctc`` controller with the given (or default) design parameters.

    ``q_weight``/``r_weight`` are for the LQR, ``kp``/``kd`` for the CTC; the others are ignored.
    """
    if kind == "lqr":
        from .lqr import DEFAULT_Q, DEFAULT_R, LqrServo

        return LqrServo(params, dt, DEFAULT_Q if q_weight is None else q_weight,
                        DEFAULT_R if r_weight is None else r_weight, underactuated=underactuated)
    if kind == "ctc":
        from .ctc import DEFAULT_KD, DEFAULT_KP, ComputedTorque

        return ComputedTorque(params, DEFAULT_KP if kp is None else kp, DEFAULT_KD if kd is None else kd,
                              dt, underactuated=underactuated)
    if kind == "mpc":
        from .mpc import MpcController

        return MpcController(params, dt, underactuated=underactuated)
    raise ValueError(f"controller kind must be one of {', '.join(KINDS)}, got {kind!r}")
