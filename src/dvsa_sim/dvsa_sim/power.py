"""Mechanical power and energy of the actuator's two inputs (paper Table 4): the one integration rule.

Per axis i (T_in on the motor, T_ext on the load), sampled at stamps t_k [s]:

- power ``P_i[k] = |T_i[k] * omega_i[k]|`` [W];
- energy ``E_i`` = trapezoid rule of ``P_i`` over the stamps [J];
- mean power ``E_i / T`` [W] (Table 4's "mean of the consumed power"), T the averaging window:
  by default the span of the stamps; Table 4 averages over the 3 s trajectory, so the bag metrics
  pass the reference's move duration as ``window`` (the energy is still that of every sample);
- signed work ``W_i`` = trapezoid rule of ``T_i * omega_i`` [J]: negative when an input brakes.

Both the bag metrics (``dvsa_bringup.metrics``, torques from ``joint_states.effort``) and the no-ROS
simulation (``dvsa_control.simulate.metrics``) use these. Pure numpy.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .errors import InvalidSignalError


def as_2d(x: Any, what: str) -> np.ndarray:
    """``x`` as an (n, k) float array (a 1-D signal is one column), or InvalidSignalError."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise InvalidSignalError(f"{what} must be 1-D or (n, k), got shape {arr.shape}")
    return arr


def power(torque: Any, velocity: Any) -> np.ndarray:
    """Mechanical power per axis ``|T_i * omega_i|`` [W], (n, k) like the inputs.

    Parameters
    ----------
    torque : (n, k) or (n,) torques [N*m].
    velocity : velocities [rad/s], same shape as ``torque``.

    Raises
    ------
    InvalidSignalError : the shapes differ or are not 1-D/2-D.
    """
    T, w = as_2d(torque, "torque"), as_2d(velocity, "velocity")
    if T.shape != w.shape:
        raise InvalidSignalError(f"torque {T.shape} and velocity {w.shape} must have the same shape")
    return np.abs(T * w)


def energy(t: Any, torque: Any, velocity: Any) -> np.ndarray:
    """Energy per axis ``E_i = integral of |T_i omega_i| dt`` [J], trapezoid rule over the stamps ``t`` [s].

    Zero with fewer than two samples.

    Raises
    ------
    InvalidSignalError : shapes differ, ``t`` has another length, or ``t`` decreases somewhere.
    """
    p = power(torque, velocity)
    tt = np.asarray(t, dtype=float).reshape(-1)
    if tt.size != len(p):
        raise InvalidSignalError(f"energy: {tt.size} times for {len(p)} samples")
    if tt.size > 1 and np.any(np.diff(tt) < 0):
        raise InvalidSignalError("energy: times must be non-decreasing")
    if tt.size < 2:
        return np.zeros(p.shape[1])
    return np.trapezoid(p, tt, axis=0)


def mean_power(t: Any, torque: Any, velocity: Any, window: float | None = None) -> np.ndarray:
    """Time-averaged power per axis [W]: :func:`energy` / T; NaN over a zero window.

    ``window`` is T [s]; None takes the span of the stamps, t_last - t_first.
    """
    e = energy(t, torque, velocity)
    tt = np.asarray(t, dtype=float).reshape(-1)
    span = float(tt[-1] - tt[0]) if tt.size > 1 else 0.0
    if window is not None:
        span = float(window)
    return e / span if span > 0 and np.isfinite(span) else np.full(e.shape, np.nan)


def signed_work(t: Any, torque: Any, velocity: Any) -> np.ndarray:
    """Signed work per axis ``W_i = integral of T_i omega_i dt`` [J] (trapezoid, as :func:`energy`)."""
    T, w = as_2d(torque, "torque"), as_2d(velocity, "velocity")
    if T.shape != w.shape:
        raise InvalidSignalError(f"torque {T.shape} and velocity {w.shape} must have the same shape")
    tt = np.asarray(t, dtype=float).reshape(-1)
    if tt.size != len(T):
        raise InvalidSignalError(f"signed_work: {tt.size} times for {len(T)} samples")
    return np.trapezoid(T * w, tt, axis=0) if tt.size > 1 else np.zeros(T.shape[1])
