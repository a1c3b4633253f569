"""Type-one servo by LQR (paper Section 4.1, eqs. 16-23) with gain scheduling over the 8 bits levels.

The paper augments ``q' = A q + B u`` with ``xi' = r - C2 q`` (eq. 21) and designs
``u = -K q + K_I xi`` with ``lqr`` (eqs. 22-23). Here the plant holds each command for one step
of ``dt`` (zero-order hold), so the design is the discrete one of what actually runs:

    q_{k+1}  = Ad q_k + Bd u_k                 (Ad, Bd = dvsa_sim.model.zoh(A, B, dt): exact)
    xi_{k+1} = xi_k + dt (r_k - C2 q_k)        (the integrator the controller runs)

and ``K_hat = [K, -K_I] = control.dlqr(Phi, Gamma, Q, R)`` on that augmented pair. Since
``dt * sum(z'Qz + u'Ru)`` approximates the paper's ``integral(z'Qz + u'Ru) dt``, Q and R mean what
they mean in eq. 23, and the gains tend to ``lqr``'s as dt * |s| -> 0 for the fastest pole s. At
1 kHz they do not: the continuous design's fastest pole is 438 rad/s (dt * |s| = 0.44, bits 7),
and the dlqr gains are markedly lower (motor-row entries 30-40 % below ``lqr``'s, the gain matrix's
norm 27 %). Unlike a continuous design, this one is stable by construction at the actual rate.

The spring preload ``c = preload_torque(bits, phi)`` (rest deflections, eq. 3) is compensated
so the design model is exact after a switch: fully actuated, ``u += [-c, +c]``; underactuated,
the motor angle is shifted by ``c / (N K_eq)``, the deflection at which the spring is relaxed.

Computational delay (``delay_steps = d`` > 0): the command answering state k applies from step
k + d, so the design state carries the d commands in flight, ``z = [q, xi, u_{k-d}, .., u_{k-1}]``
with ``q_{k+1} = Ad q_k + Bd u_{k-d}``, and ``u_k = -K q + K_I xi - K_u [u_{k-d} .. u_{k-1}]``.
d = 0 is the design above, computed by the same code (lockstep results do not move).

Anti-windup (issue 14): the integrator stands still while the plant reports the watchdog tripped
or a joint clamped (:class:`~dvsa_control.plant_status.PlantStatus`), and while the command is
saturated in the direction the integration would push it (conditional integration). After a gap
(a stamp more than ``max_gap_steps`` after the previous one, or the first state after such a
freeze) the servo re-enters as it joins: ``xi`` is re-seeded so the command continues from the
torque the plant applies (zero after the watchdog), and the position error the gap left is taken
out of the integrator's reference and handed back along a cubic over ``reentry_time``, so the
servo catches up with the torque a smooth move needs instead of the one its gains give a step.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.linalg
from dvsa_sim import model
from dvsa_sim.model import ActuatorParams
from numpy.typing import ArrayLike

from .controller import Clutch, ControllerBase, Parameter
from .errors import DesignError, WeightError
from .plant_status import NOMINAL, PlantStatus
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
REALTIME_Q = (1.0e5, 10.0, 1.0e5, 10.0, 1.0e9, 1.0e9)
"""Q for a realtime graph, with ``delay_steps = 1``: the command lands 0-3 steps after its state
(latency jitter), and DEFAULT_Q's fast poles (~450 rad/s) then saturate at a single step of
mismatch. A tenth of the weights puts the integrator pole at ~100 rad/s still; measured on the
paper's reference with bits 2 -> 5 -> 7: worst-axis RMS 1.40e-3 rad and peak 0.41 N*m for actual
delays of 0, 1, 2 and 3 steps alike (DEFAULT_Q with delay_steps 1: 35 N*m at 0 and 2)."""
DEFAULT_MAX_GAP_STEPS = 5
"""A stamp more than this many steps after the previous one is a gap (re-entry), not a skipped state.
Below it the integrator takes the missed steps' worth of error in one go."""
DEFAULT_REENTRY_TIME = 0.3
"""[s] The error a gap left is handed back to the servo along a cubic over this long. A 0.5 s stop
in the middle of the paper's move leaves ~1.9 deg (33 mrad) behind; catching up along a cubic
needs a peak acceleration 6 e / T^2 = 2.2 rad/s^2, about 0.055 N*m on the 0.025 kg*m^2 of both
inertias, the size of what the move itself needs (measured peak 0.12 N*m with the servo's own
transients, against 35 N*m saturated without anti-windup)."""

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
    """One bits level's servo: ``u = -K q + K_I xi - K_u b`` (eq. 22; b the commands in flight)."""

    bits: int
    K: np.ndarray        # (m, 4) [N*m/rad, N*m*s/rad]
    K_I: np.ndarray      # (m, p) [N*m/(rad*s)]
    poles: np.ndarray    # eigenvalues of Phi - Gamma K_hat (inside the unit circle)
    underactuated: bool
    K_u: np.ndarray = field(default_factory=lambda: np.zeros((2, 0)))  # (m, d m) [-], d = delay_steps

    @property
    def delay_steps(self) -> int:
        return self.K_u.shape[1] // self.K.shape[0]


def augmented(params: ActuatorParams, bits: int, dt: float, underactuated: bool = False,
              delay_steps: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The discrete augmented pair (Phi, Gamma) over ``z = [q, xi, u_{k-d} .. u_{k-1}]`` (eq. 21 at ``dt``).

    With ``delay_steps = d = 0`` that is ``z = [q, xi]``; for d > 0 the plant takes the oldest
    command in flight and the new one enters at the end of the shift register.
    """
    a, b = model.state_space(params, bits)
    ad, bd = model.zoh(a, b, dt)
    c2 = _C2[1:] if underactuated else _C2
    bd = bd[:, :1] if underactuated else bd
    p, m = c2.shape[0], bd.shape[1]
    if delay_steps == 0:
        phi = np.block([[ad, np.zeros((4, p))], [-dt * c2, np.eye(p)]])
        gamma = np.vstack([bd, np.zeros((p, m))])
        return phi, gamma
    dm = delay_steps * m
    phi = np.zeros((4 + p + dm, 4 + p + dm))
    phi[:4, :4], phi[:4, 4 + p:4 + p + m] = ad, bd
    phi[4:4 + p, :4], phi[4:4 + p, 4:4 + p] = -dt * c2, np.eye(p)
    phi[4 + p:4 + p + dm - m, 4 + p + m:] = np.eye(dm - m)
    gamma = np.zeros((4 + p + dm, m))
    gamma[-m:] = np.eye(m)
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
                     r_weight: ArrayLike = DEFAULT_R, dt: float = 1e-3, underactuated: bool = False,
                     delay_steps: int = 0) -> ServoGains:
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
    delay_steps : int
        Steps d from a state to the step its command applies from (0: the same step). The
        commands in flight are not weighted in Q (they are the past, not an error).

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
    if int(delay_steps) != delay_steps or delay_steps < 0:
        raise DesignError(f"LQR design for bits {bits}: delay_steps must be an integer >= 0, got {delay_steps!r}")
    delay_steps = int(delay_steps)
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
    phi, gamma = augmented(params, bits, dt, underactuated, delay_steps)
    if delay_steps:
        q = scipy.linalg.block_diag(q, np.zeros((delay_steps * r.shape[0],) * 2))
    mode = _uncontrollable_mode(phi, gamma)
    if mode is not None:
        why = " (no spring engaged: T_in cannot move the load)" if underactuated and bits == 0 else ""
        raise DesignError(f"LQR design for bits {bits}: uncontrollable mode z = {mode:.6g}{why}")
    import control  # here, not at the top: importing python-control (scipy.signal) costs seconds at every
    # process start (dvsa, each node listing the registry), and only a gain design needs it

    try:
        k_hat, _, poles = control.dlqr(phi, gamma, q, r)
    except Exception as exc:  # noqa: BLE001 - slycot/scipy raise assorted types; say which bits
        raise DesignError(f"LQR design for bits {bits}: Riccati equation failed: {exc}") from None
    k_hat = np.asarray(k_hat)
    poles = np.linalg.eigvals(phi - gamma @ k_hat)
    if np.max(np.abs(poles)) >= 1.0 - 1e-9:
        raise DesignError(f"LQR design for bits {bits}: closed loop not stable "
                          f"(largest |pole| {np.max(np.abs(poles)):.9f}); Q must see every unstable mode")
    p = 1 if underactuated else 2
    if delay_steps == 0:
        return ServoGains(bits, k_hat[:, :4], -k_hat[:, 4:], poles, underactuated, np.zeros((p, 0)))
    return ServoGains(bits, k_hat[:, :4], -k_hat[:, 4:4 + p], poles, underactuated, k_hat[:, 4 + p:])


class LqrServo(ControllerBase):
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

    Parameters
    ----------
    params, dt, q_weight, r_weight, underactuated : as :func:`design_lqr_servo`.
    warn : where warnings go (default: this module's logger).
    delay_steps : int
        Commands apply ``delay_steps`` steps after the state they answer (0: lockstep, today's design).
    max_gap_steps : int
        A stamp more than this many steps after the previous is a gap: re-enter (module docstring).
    reentry_time : float
        [s] Over how long the error a gap left is handed back to the servo (0: at once).

    Attributes
    ----------
    frozen_steps, saturated_steps, reentries : int
        Updates whose integration was skipped because the plant was not applying our commands,
        because the command was saturated, and how many times the servo re-entered (diagnostics).
    """

    parameters = (
        Parameter("Q", DEFAULT_Q, "LQR Q over [theta_m, theta_m', theta_L, theta_L', xi_m, xi_L]: 6 diagonal or "
                  "36 row-major entries (realtime default: the weights that tolerate 0-3 steps of delay)",
                  numbers=True, realtime_default=REALTIME_Q),
        Parameter("R", DEFAULT_R, "LQR R over [T_in, T_ext] [1/(N*m)^2]: 2 diagonal or 4 row-major entries",
                  numbers=True),
        Parameter("delay_steps", 0, "steps from a state to the step its command applies from; the design "
                  "accounts for them (0 in lockstep, 1 in realtime by default)", 0, 10, realtime_default=1),
        Parameter("max_gap_steps", DEFAULT_MAX_GAP_STEPS, "a stamp more than this many steps after the previous "
                  "one is a gap after which the servo re-enters smoothly", 1, 10000),
        Parameter("reentry_time", DEFAULT_REENTRY_TIME, "[s] over how long the error a gap left is handed back "
                  "to the integrator after a re-entry (0: at once)", 0.0, 10.0),
    )

    @classmethod
    def from_parameters(cls, params: ActuatorParams, dt: float, values, *, underactuated: bool = False,
                        warn: Callable[[str], None] | None = None) -> "LqrServo":
        return cls(params, dt, weight_matrix(values["Q"], 6, "Q"), weight_matrix(values["R"], 2, "R"),
                   underactuated, warn, delay_steps=int(values["delay_steps"]),
                   max_gap_steps=int(values["max_gap_steps"]), reentry_time=float(values["reentry_time"]))

    def describe(self) -> list[str]:
        lines = []
        for bits, g in self.gains.items():
            if g is None:
                lines.append(f"bits {bits}: no gains ({self.unavailable[bits]})")
                continue
            slowest = float(np.max(np.abs(g.poles)))
            lines.append(f"bits {bits}: K = {np.round(g.K, 3).tolist()}, K_I = {np.round(g.K_I, 1).tolist()}, "
                         f"slowest pole |z| {slowest:.5f} ({np.log(slowest) / self.dt:.1f} 1/s)")
        return lines

    def diagnostics(self) -> dict[str, object]:
        return {"integrator_frozen_steps": self.frozen_steps, "saturated_steps": self.saturated_steps,
                "reentries": self.reentries}

    def __init__(self, params: ActuatorParams, dt: float = 1e-3, q_weight: ArrayLike = DEFAULT_Q,
                 r_weight: ArrayLike = DEFAULT_R, underactuated: bool = False,
                 warn: Callable[[str], None] | None = None, *, delay_steps: int = 0,
                 max_gap_steps: int = DEFAULT_MAX_GAP_STEPS, reentry_time: float = DEFAULT_REENTRY_TIME) -> None:
        if int(max_gap_steps) != max_gap_steps or max_gap_steps < 1:
            raise DesignError(f"LQR max_gap_steps must be an integer >= 1, got {max_gap_steps!r}")
        if not (np.isfinite(reentry_time) and reentry_time >= 0):
            raise DesignError(f"LQR reentry_time must be >= 0 s, got {reentry_time!r}")
        self.params, self.dt, self.underactuated = params, float(dt), bool(underactuated)
        self.delay_steps, self.max_gap_steps, self.reentry_time = int(delay_steps), int(max_gap_steps), float(reentry_time)
        self.warn = warn or logging.getLogger(__name__).warning
        self.gains: dict[int, ServoGains | None] = {}
        self.unavailable: dict[int, str] = {}
        for bits in range(model.MAX_BITS + 1):
            try:
                self.gains[bits] = design_lqr_servo(params, bits, q_weight, r_weight, dt, underactuated, delay_steps)
            except DesignError as exc:
                if not (underactuated and bits == 0):
                    raise
                self.gains[bits], self.unavailable[bits] = None, str(exc)
        self._c2 = _C2[1:] if underactuated else _C2
        self._m = 1 if underactuated else 2
        self.reset()

    def reset(self) -> None:
        self.xi: np.ndarray | None = None  # set at the first update (bumpless start)
        self._bits: int | None = None
        self._t_last: float | None = None
        self._pending = np.zeros(self.delay_steps * self._m)  # design inputs in flight, oldest first
        self._frozen = False                # the previous update saw the plant not applying our commands
        self._tripped = False               # ... because its watchdog applied zero torque
        self._last_u = np.zeros(2)          # the previous command
        self._reentry: tuple[float, np.ndarray] | None = None  # (start [s], error handed back [rad])
        self._before: tuple = self._snapshot()
        self._warned = False
        self.frozen_steps = self.saturated_steps = self.reentries = 0

    def _snapshot(self) -> tuple:
        return (self.xi, self._bits, self._pending, self._frozen, self._tripped, self._last_u, self._reentry,
                self._t_last)

    def update(self, t: float, q: np.ndarray, ref: Reference, clutch: Clutch,
               status: PlantStatus = NOMINAL) -> np.ndarray:
        """Torques [T_in, T_ext] [N*m] (saturated) answering state ``q`` at ``t`` [s].

        ``status`` is what the plant reports at this stamp (default: applying our commands,
        nothing clamped, which is every lockstep run): while it is ``frozen`` the integrator
        stands still, and the first state after it re-enters (module docstring).
        """
        if t == self._t_last:  # the same step again: answer it from the state it started with
            (self.xi, self._bits, self._pending, self._frozen, self._tripped, self._last_u, self._reentry,
             self._t_last) = self._before
        self._before = self._snapshot()
        steps = 1 if self._t_last is None else max(1, int(round((t - self._t_last) / self.dt)))
        gap = steps > self.max_gap_steps or (self._frozen and not status.frozen)
        self._t_last = t
        q = np.asarray(q, dtype=float)
        g = self.gains[clutch.bits]
        if g is None:
            if not self._warned:
                self._warned = True
                self.warn(f"bits {clutch.bits}: no spring engaged, T_in cannot move the load; holding zero torque")
            self._bits = clutch.bits
            if self.delay_steps:
                self._pending = np.concatenate([self._pending[self._m:], np.zeros(self._m)])
            self._frozen, self._tripped, self._last_u = status.frozen, status.watchdog_tripped, np.zeros(2)
            return np.zeros(2)
        self._warned = False
        c = model.preload_torque(clutch.bits, clutch.phi, self.params)
        d = self.delay_steps
        if self.underactuated:
            x = q.copy()  # the motor angle relative to where the engaged springs are relaxed
            x[0] -= c / (self.params.gear_ratio * model.k_eq(clutch.bits, self.params.k0))
            old = self.gains[self._bits] if self._bits is not None else None
            if self.xi is None:
                self.xi = np.linalg.solve(g.K_I, g.K @ x + (g.K_u @ self._pending if d else 0.0))
            elif gap:
                self._reenter(t, g, x, np.zeros(1), status, q, ref)
            elif old is not None and old is not g:
                if d:
                    self.xi = np.linalg.solve(g.K_I, old.K_I @ self.xi + (g.K - old.K) @ x
                                              + (g.K_u - old.K_u) @ self._pending)
                else:
                    self.xi = np.linalg.solve(g.K_I, old.K_I @ self.xi + (g.K - old.K) @ x)
            v = -g.K @ x + g.K_I @ self.xi
            if d:
                v = v - g.K_u @ self._pending
            u = np.array([v[0], 0.0])
            r = np.asarray(ref.position, dtype=float)[[1]]
        else:
            x = q
            preload = np.array([-c, c])
            if self.xi is None:
                self.xi = np.linalg.solve(g.K_I, g.K @ q + (g.K_u @ self._pending if d else 0.0))
            elif gap:
                self._reenter(t, g, x, preload, status, q, ref)
            if d:
                u = -g.K @ q + g.K_I @ self.xi - g.K_u @ self._pending + preload
            else:
                u = -g.K @ q + g.K_I @ self.xi + np.array([-c, c])
            r = np.asarray(ref.position, dtype=float)
        self._bits = clutch.bits
        limit = self.params.torque_limit
        out = model.saturate(u, limit)
        if self._reentry is not None:
            r = r - self._handed_back(t)
        if status.frozen:
            self.frozen_steps += 1  # the plant is not applying our commands: its error is not ours to integrate
        else:
            # Skipped states (a short stall) are integrated at once; after a gap the re-entry restarts it.
            step = self.dt if steps == 1 or gap else self.dt * steps
            increment = step * (r - self._c2 @ q)
            pushing = np.sign(g.K_I @ increment) == np.sign(u[:self._m])
            if np.any((np.abs(u[:self._m]) > limit) & pushing):
                self.saturated_steps += 1  # conditional integration: not deeper into the limit
            else:
                self.xi = self.xi + increment
        if d:
            design = out[:self._m] - (0.0 if self.underactuated else preload)
            self._pending = np.concatenate([self._pending[self._m:], design])
        self._frozen, self._tripped, self._last_u = status.frozen, status.watchdog_tripped, out
        return out

    def _reenter(self, t: float, g: ServoGains, x: np.ndarray, preload: np.ndarray, status: PlantStatus,
                 q: np.ndarray, ref: Reference) -> None:
        """Re-seed ``xi`` (and the commands in flight) so the command continues from what the plant applies."""
        if status.applied is not None:
            u0 = np.asarray(status.applied, dtype=float)
        else:
            u0 = np.zeros(2) if self._tripped else self._last_u
        design = u0[:self._m] - (0.0 if self.underactuated else preload)
        if self.delay_steps:
            self._pending = np.tile(design, self.delay_steps)
        self.xi = np.linalg.solve(g.K_I, design + g.K @ x + (g.K_u @ self._pending if self.delay_steps else 0.0))
        e0 = np.asarray(ref.position, dtype=float)[[1] if self.underactuated else [0, 1]] - self._c2 @ q
        self._reentry = (t, e0) if self.reentry_time > 0 else None
        self.reentries += 1

    def _handed_back(self, t: float) -> np.ndarray:
        """The part of the gap's error still taken out of the reference [rad]: e0 (1 - 3 s^2 + 2 s^3).

        The servo's reference starts where the plant is and joins the trajectory with zero slope
        after ``reentry_time``. (Matching the plant's velocity too, a Hermite blend, measured
        0.16 N*m peak instead of 0.12 N*m after a 0.5 s stop mid-move: the catch-up comes later
        and harder.)
        """
        start, e0 = self._reentry  # type: ignore[misc]
        s = (t - start) / self.reentry_time
        if s >= 1.0:
            self._reentry = None
            return np.zeros_like(e0)
        return e0 * (1.0 - s * s * (3.0 - 2.0 * s))
