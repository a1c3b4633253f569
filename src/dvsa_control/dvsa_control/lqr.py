"""Type-one servo by LQR (paper Section 4.1, eqs. 16-23) with gain scheduling over the 8 bits levels.

The paper augments ``q' = A q + B u`` with ``xi' = r - C2 q`` (eq. 21) and designs
``u = -K q + K_I xi`` with ``lqr`` (eqs. 22-23). Here the plant holds each command for one step
of ``dt`` (zero-order hold), so the design is the discrete one of what actually runs:

    q_{k+1}  = Ad q_k + Bd u_k                 (Ad, Bd = dvsa_sim.model.zoh(A, B, dt): exact)
    xi_{k+1} = xi_k + dt (r_k - C2 q_k)        (the integrator the controller runs)

and ``K_hat = [K, -K_I] = control.dlqr(Phi, Gamma, Q, R)`` on that augmented pair. Since
``dt * sum(z'Qz + u'Ru)`` approximates the paper's ``integral(z'Qz + u'Ru) dt``, Q and R mean what
they mean in eq. 23, and the gains tend to ``lqr``'s as dt -> 0; unlike a continuous design,
this one is stable by construction at the actual 1 kHz rate.

The spring preload ``c = preload_torque(bits, phi)`` (rest deflections, eq. 3) is compensated
so the design model is exact after a switch: fully actuated, ``u += [-c, +c]``; underactuated,
the motor angle is shifted by ``c / (N K_eq)``, the deflection at which the spring is relaxed.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import control
import numpy as np
from dvsa_sim import model
from dvsa_sim.model import ActuatorParams
from numpy.typing import ArrayLike

from .controller import Clutch
from .errors import DesignError, WeightError
from .trajectory import Reference

DEFAULT_Q = (1.0e6, 10.0, 1.0e6, 10.0, 1.0e10, 1.0e10)
"""Diagonal of Q over [theta_m, theta_m', theta_L, theta_L', xi_m, xi_L] (units rad, rad/s, rad*s).

"Higher values for Q and smaller for R" (paper 5.3), Bryson-style against R = 1/(N*m)^2:
1e6/rad^2 prices 1 mrad of angle error like 1 N*m of torque. Without feedforward the servo lags
a moving reference in proportion to its speed, and its slowest (integrator) pole, at about
sqrt(q_xi / q_theta), sets that lag: q_xi = 1e6 * 100^2 puts it at 92-103 rad/s at every bits
level (lag at most 0.088 deg on the paper's cubic, 5 deg/s peak; 1e7 gave 0.5 deg). q_omega = 10
damps the spring modes (fastest pole ~ 450 rad/s, well inside the 1 kHz design). The 10 deg
cubic needs < 0.4 N*m, far from the 35 N*m limit.
"""
DEFAULT_R = (1.0, 1.0)
"""Diagonal of R over [T_in, T_ext] [1/(N*m)^2]."""

_C2 = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


def weight_matrix(values: ArrayLike, n: int, name: str) -> np.ndarray:
    """An n x n weight from ``n`` diagonal entries or ``n*n`` row-major entries (ROS parameter lists)."""
    arr = np.asarray(values, dtype=float).reshape(-1)
    if arr.size == n:
        return np.diag(arr)
    if arr.size == n * n:
        return arr.reshape(n, n)
    raise WeightError(f"{name} must have {n} (diagonal) or {n * n} (full, row-major) entries, got {arr.size}")


def check_weights(q_weight: ArrayLike, r_weight: ArrayLike, bits: int | str = "any") -> tuple[np.ndarray, np.ndarray]:
    """Q (6x6, symmetric PSD) and R (2x2, symmetric PD) as arrays, or raise WeightError naming the problem."""
    where = f"LQR design for bits {bits}"
    q = np.asarray(q_weight, dtype=float)
    r = np.asarray(r_weight, dtype=float)
    for mat, name, n in ((q, "Q", 6), (r, "R", 2)):
        if mat.shape != (n, n):
            raise WeightError(f"{where}: {name} must be {n}x{n}, got shape {mat.shape}")
        if not np.all(np.isfinite(mat)):
            raise WeightError(f"{where}: {name} must be finite")
        if not np.allclose(mat, mat.T, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(mat).max())):
            raise WeightError(f"{where}: {name} must be symmetric")
    scale = max(1.0, np.abs(q).max())
    if np.linalg.eigvalsh(q).min() < -1e-10 * scale:
        raise WeightError(f"{where}: Q must be positive semi-definite (smallest eigenvalue "
                          f"{np.linalg.eigvalsh(q).min():.3g})")
    if np.linalg.eigvalsh(r).min() <= 0:
        raise WeightError(f"{where}: R must be positive definite (smallest eigenvalue {np.linalg.eigvalsh(r).min():.3g})")
    return q, r


@dataclass(frozen=True)
class ServoGains:
    """One bits level's servo: ``u = -K q + K_I xi`` (eq. 22) and its discrete closed-loop poles."""

    bits: int
    K: np.ndarray        # (m, 4) [N*m/rad, N*m*s/rad]
    K_I: np.ndarray      # (m, p) [N*m/(rad*s)]
    poles: np.ndarray    # eigenvalues of Phi - Gamma K_hat (inside the unit circle)
    underactuated: bool


def augmented(params: ActuatorParams, bits: int, dt: float, underactuated: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The discrete augmented pair (Phi, Gamma) over ``z = [q, xi]`` (eq. 21 sampled at ``dt``)."""
    a, b = model.state_space(params, bits)
    ad, bd = model.zoh(a, b, dt)
    c2 = _C2[1:] if underactuated else _C2
    bd = bd[:, :1] if underactuated else bd
    p, m = c2.shape[0], bd.shape[1]
    phi = np.block([[ad, np.zeros((4, p))], [-dt * c2, np.eye(p)]])
    gamma = np.vstack([bd, np.zeros((p, m))])
    return phi, gamma


def _uncontrollable_mode(phi: np.ndarray, gamma: np.ndarray) -> complex | None:
    """An eigenvalue of Phi that Gamma cannot reach (PBH test), or None."""
    n = phi.shape[0]
    for lam in np.linalg.eigvals(phi):
        test = np.hstack([lam * np.eye(n) - phi, gamma])
        s = np.linalg.svd(test, compute_uv=False)
        if s[-1] < 1e-9 * max(1.0, s[0]):
            return complex(lam)
    return None


def design_lqr_servo(params: ActuatorParams, bits: int, q_weight: ArrayLike = DEFAULT_Q,
                     r_weight: ArrayLike = DEFAULT_R, dt: float = 1e-3, underactuated: bool = False) -> ServoGains:
    """Design the type-one servo of eqs. 20-23 for one stiffness level.

    Parameters
    ----------
    params : ActuatorParams
        The (estimated) model.
    bits : int
        Clutch configuration 0..7 (K_eq = bits K0).
    q_weight : array (6, 6) or 6 diagonal entries
        Q over [theta_m, theta_m', theta_L, theta_L', xi_m, xi_L]; symmetric positive semi-definite.
    r_weight : array (2, 2) or 2 diagonal entries
        R over [T_in, T_ext]; symmetric positive definite.
    dt : float
        Controller period [s]; the plant holds each command for dt.
    underactuated : bool
        T_ext is not ours: design with B's first column, integral action on theta_L only, using
        Q without its xi_m row and column and R[0, 0].

    Returns
    -------
    ServoGains

    Raises
    ------
    WeightError
        Q or R malformed. DesignError: uncontrollable or unstable design (e.g. bits 0 underactuated).
    """
    bits = model.check_bits(bits)
    if not dt > 0:
        raise DesignError(f"LQR design for bits {bits}: dt must be > 0 s, got {dt}")
    q_w = np.asarray(q_weight, dtype=float)
    r_w = np.asarray(r_weight, dtype=float)
    try:
        q_w = weight_matrix(q_w, 6, "Q") if q_w.ndim < 2 else q_w
        r_w = weight_matrix(r_w, 2, "R") if r_w.ndim < 2 else r_w
    except WeightError as exc:
        raise WeightError(f"LQR design for bits {bits}: {exc}") from None
    q, r = check_weights(q_w, r_w, bits)
    if underactuated:
        keep = [0, 1, 2, 3, 5]
        q, r = q[np.ix_(keep, keep)], r[:1, :1]
    phi, gamma = augmented(params, bits, dt, underactuated)
    mode = _uncontrollable_mode(phi, gamma)
    if mode is not None:
        why = " (no spring engaged: T_in cannot move the load)" if underactuated and bits == 0 else ""
        raise DesignError(f"LQR design for bits {bits}: uncontrollable mode z = {mode:.6g}{why}")
    try:
        k_hat, _, poles = control.dlqr(phi, gamma, q, r)
    except Exception as exc:  # noqa: BLE001 - slycot/scipy raise assorted types; say which bits
        raise DesignError(f"LQR design for bits {bits}: Riccati equation failed: {exc}") from None
    k_hat = np.asarray(k_hat)
    poles = np.linalg.eigvals(phi - gamma @ k_hat)
    if np.max(np.abs(poles)) >= 1.0 - 1e-9:
        raise DesignError(f"LQR design for bits {bits}: closed loop not stable "
                          f"(largest |pole| {np.max(np.abs(poles)):.9f}); Q must see every unstable mode")
    return ServoGains(bits, k_hat[:, :4], -k_hat[:, 4:], poles, underactuated)


class LqrServo:
    """The gain-scheduled type-one servo: the gains of all 8 bits levels, designed once.

    ``update`` uses the gains of the bits the plant has at this step and must be called once per
    plant step of ``dt`` (the design's). Fully actuated, the integrator ``xi`` carries over a
    switch unchanged (the paper's servo). Underactuated, the single actuator's position gains
    change a lot with the stiffness (K_theta_m + K_theta_L: 2250 N*m/rad at bits 2, 1826 at bits 5),
    so an unchanged ``xi`` would step T_in by ~19 N*m at 2.6 deg; there ``xi`` is re-solved on a
    switch so that the gain change alone does not move the command (bumpless transfer).
    Underactuated at bits 0 (no gains) it warns once and holds zero torque with ``xi`` frozen.

    Bumpless start: the first update after ``reset`` sets ``xi`` so that ``-K q + K_I xi = 0``
    (at rest at zero that is ``xi = 0``); a servo started mid-motion then starts from a zero
    command instead of ``-K q`` (~ -35 N*m saturated at 2 deg), which is what lets it drop in
    for the CTC node on a running plant.
    """

    def __init__(self, params: ActuatorParams, dt: float = 1e-3, q_weight: ArrayLike = DEFAULT_Q,
                 r_weight: ArrayLike = DEFAULT_R, underactuated: bool = False,
                 warn: Callable[[str], None] | None = None) -> None:
        self.params, self.dt, self.underactuated = params, float(dt), bool(underactuated)
        self.warn = warn or logging.getLogger(__name__).warning
        self.gains: dict[int, ServoGains | None] = {}
        self.unavailable: dict[int, str] = {}
        for bits in range(model.MAX_BITS + 1):
            try:
                self.gains[bits] = design_lqr_servo(params, bits, q_weight, r_weight, dt, underactuated)
            except DesignError as exc:
                if not (underactuated and bits == 0):
                    raise
                self.gains[bits], self.unavailable[bits] = None, str(exc)
        self._c2 = _C2[1:] if underactuated else _C2
        self.reset()

    def reset(self) -> None:
        self.xi: np.ndarray | None = None  # set at the first update (bumpless start)
        self._bits: int | None = None
        self._t_last: float | None = None
        self._before: tuple[np.ndarray | None, int | None] = (None, None)
        self._warned = False

    def update(self, t: float, q: np.ndarray, ref: Reference, clutch: Clutch) -> np.ndarray:
        if t == self._t_last:  # the same step again: answer it from the state it started with
            self.xi, self._bits = self._before
        self._t_last, self._before = t, (self.xi, self._bits)
        q = np.asarray(q, dtype=float)
        g = self.gains[clutch.bits]
        if g is None:
            if not self._warned:
                self._warned = True
                self.warn(f"bits {clutch.bits}: no spring engaged, T_in cannot move the load; holding zero torque")
            self._bits = clutch.bits
            return np.zeros(2)
        self._warned = False
        c = model.preload_torque(clutch.bits, clutch.phi, self.params)
        if self.underactuated:
            x = q.copy()  # the motor angle relative to where the engaged springs are relaxed
            x[0] -= c / (self.params.gear_ratio * model.k_eq(clutch.bits, self.params.k0))
            old = self.gains[self._bits] if self._bits is not None else None
            if self.xi is None:
                self.xi = np.linalg.solve(g.K_I, g.K @ x)
            elif old is not None and old is not g:
                self.xi = np.linalg.solve(g.K_I, old.K_I @ self.xi + (g.K - old.K) @ x)
            u = np.array([(-g.K @ x + g.K_I @ self.xi)[0], 0.0])
            r = np.asarray(ref.position, dtype=float)[[1]]
        else:
            if self.xi is None:
                self.xi = np.linalg.solve(g.K_I, g.K @ q)
            u = -g.K @ q + g.K_I @ self.xi + np.array([-c, c])
            r = np.asarray(ref.position, dtype=float)
        self._bits = clutch.bits
        self.xi = self.xi + self.dt * (r - self._c2 @ q)
        return model.saturate(u, self.params.torque_limit)
