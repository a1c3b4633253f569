"""Many closed-loop runs at once, as arrays (pure numpy): the fast path of robustness studies.

Each of S samples has its own true plant and its own controller model; both are stepped exactly
as :func:`dvsa_control.simulate.simulate` steps one run (that function is the reference, and
``test_batch.py`` holds the two to 1e-9 rad): per step k, at stamp ``t_k = k dt`` the clutch
plan's bits apply (eq. 3 rest deflections on a switch), the controller answers the measured
state, and the plant advances by its exact zero-order-hold transition for that bits level.

Arrays are "samples last": a state is (4, S), a per-level transition (4, 6, S) acting on
``[q; u]``, so each step is a handful of ``einsum`` and elementwise calls over S samples.

Only the laws that are plain array maths are batched (:data:`BATCHABLE`: the fully actuated
LQR servo and CTC on a linear plant); anything else (an MPC with a QP per step, the
underactuated laws, backlash) runs through the scalar ``simulate()`` (see :func:`batchable`).

The LQR design per sample and level is a discrete Riccati equation, solved for all samples at
once by the structure-preserving doubling algorithm (:func:`dare_batch`), checked against
``control.dlqr`` to 1e-8 relative.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from dvsa_sim import model
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams
from scipy.linalg import expm

from .ctc import DEFAULT_KD, DEFAULT_KP, check_gains
from .errors import DesignError
from .lqr import DEFAULT_Q, DEFAULT_R, _C2, check_weights, weight_matrix
from .trajectory import CubicTrajectory

BATCHABLE = ("lqr", "ctc")
DIVERGED_ERROR = 1.0
"""[rad] A run whose tracking error exceeds this (57 deg, 5.7 x the paper's whole move) has diverged."""


def batchable(kind: str, options: Mapping[str, Any], truth: ActuatorParams) -> bool:
    """Whether ``kind`` with ``options`` on ``truth`` runs here (else: scalar ``simulate()``)."""
    return (kind in BATCHABLE and not options.get("underactuated", False) and not options.get("delay_steps", 0)
            and truth.backlash == 0.0)


@dataclass(frozen=True)
class Schedule:
    """What every sample shares: per stamp k = 0..n the bits and the reference [motor, load]."""

    dt: float
    bits: np.ndarray       # (n+1,) int
    position: np.ndarray   # (n+1, 2) [rad]
    velocity: np.ndarray   # (n+1, 2) [rad/s]
    acceleration: np.ndarray  # (n+1, 2) [rad/s^2]
    motion_end: float      # [s] end of the reference's motion (its last waypoint)

    @property
    def steps(self) -> int:
        return len(self.bits) - 1

    @property
    def levels(self) -> tuple[int, ...]:
        return tuple(sorted(set(int(b) for b in self.bits)))


def schedule(trajectory: CubicTrajectory, plan: ClutchPlan | int, duration: float, dt: float = 1e-3) -> Schedule:
    """The stamps of a run as ``simulate()`` evaluates them (reference from t = 0, plan with dt/2 tolerance)."""
    plan = ClutchPlan(plan) if isinstance(plan, int) else plan
    n = int(round(duration / dt))
    t = np.arange(n + 1) * dt
    refs = [trajectory.reference(tk - 0.0) for tk in t]
    bits = np.array([plan.bits_at(tk, tolerance=0.5 * dt) for tk in t], dtype=int)
    return Schedule(dt, bits, np.array([r.position for r in refs]), np.array([r.velocity for r in refs]),
                    np.array([r.acceleration for r in refs]), trajectory.duration)


def discretize(params: Sequence[ActuatorParams], bits: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH (Ad (S,4,4), Bd (S,4,2)) of eq. 18 for each sample, equal samples computed once."""
    unique: dict[ActuatorParams, int] = {}
    index = np.array([unique.setdefault(p, len(unique)) for p in params])
    n, m = 4, 2
    block = np.zeros((len(unique), n + m, n + m))
    for p, i in unique.items():
        block[i, :n, :n], block[i, :n, n:] = model.state_space(p, bits)
    e = expm(block * dt)  # scipy: one exponential per stacked matrix
    return e[index, :n, :n], e[index, :n, n:]


def dare_batch(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, tol: float = 1e-13,
               max_iter: int = 60) -> np.ndarray:
    """Stabilizing solutions X (S,n,n) of ``X = A'XA - A'XB (R + B'XB)^-1 B'XA + Q`` for stacked A, B.

    Structure-preserving doubling (Chu, Fan, Lin, Wang 2004): ``H_k -> X`` quadratically, as
    ``rho(closed loop)^(2^k)``; at the servo's slowest pole (|z| ~ 0.9) about 10 iterations.

    Raises
    ------
    DesignError
        Not converged in ``max_iter`` doublings (a mode Q does not see, or not stabilizable).
    """
    s, n = a.shape[0], a.shape[1]
    eye = np.eye(n)
    g = b @ np.linalg.solve(r, np.swapaxes(b, 1, 2))
    h = np.broadcast_to(q, (s, n, n)).copy()
    ak = a.copy()
    for _ in range(max_iter):
        w = eye + g @ h
        wa = np.linalg.solve(w, ak)
        wg = np.linalg.solve(w, g)
        akt = np.swapaxes(ak, 1, 2)
        h_new = h + akt @ h @ wa
        g = g + ak @ wg @ akt
        ak = ak @ wa
        change = np.abs(h_new - h).max(axis=(1, 2)) / np.abs(h_new).max(axis=(1, 2))
        h = 0.5 * (h_new + np.swapaxes(h_new, 1, 2))
        if np.all(change < tol):
            return h
    raise DesignError(f"batched Riccati doubling did not converge in {max_iter} iterations "
                      f"(largest relative change {np.nanmax(change):.3g})")


def lqr_gains(estimates: Sequence[ActuatorParams], bits: int, dt: float, q_weight=DEFAULT_Q,
              r_weight=DEFAULT_R) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The servo gains of ``lqr.design_lqr_servo`` for every sample: K (S,2,4), K_I (S,2,2), poles (S,6)."""
    qw, rw = np.asarray(q_weight, float), np.asarray(r_weight, float)
    qm, rm = check_weights(weight_matrix(qw, 6, "Q") if qw.ndim < 2 else qw,
                           weight_matrix(rw, 2, "R") if rw.ndim < 2 else rw, bits)
    ad, bd = discretize(estimates, bits, dt)
    s = ad.shape[0]
    phi = np.zeros((s, 6, 6))
    phi[:, :4, :4], phi[:, 4:, :4], phi[:, 4:, 4:] = ad, -dt * _C2, np.eye(2)
    gamma = np.zeros((s, 6, 2))
    gamma[:, :4] = bd
    x = dare_batch(phi, gamma, qm, rm)
    gt = np.swapaxes(gamma, 1, 2)
    k_hat = np.linalg.solve(rm + gt @ x @ gamma, gt @ x @ phi)
    poles = np.linalg.eigvals(phi - gamma @ k_hat)
    return k_hat[:, :, :4], -k_hat[:, :, 4:], poles


@dataclass(frozen=True)
class Measurement:
    """Sensor model of the plant node's ``_measure``: angles quantized to 2 pi / counts, plus white noise.

    ``counts`` (S,) 0 means no quantization; ``noise`` (n+1, 2, S) is the angle noise [rad] added
    at each stamp (std times standard normals drawn per sample), or None. Velocities are exact.
    """

    counts: np.ndarray | None = None
    noise: np.ndarray | None = None

    def measure(self, q: np.ndarray, k: int) -> np.ndarray:
        if self.counts is None and self.noise is None:
            return q
        qm = q.copy()
        if self.counts is not None:
            res = np.where(self.counts > 0, 2 * np.pi / np.maximum(self.counts, 1), 1.0)
            quantized = np.round(q[0::2] / res) * res
            qm[0::2] = np.where(self.counts > 0, quantized, q[0::2])
        if self.noise is not None:
            qm[0::2] += self.noise[k]
        return qm


@dataclass
class BatchResult:
    """Per-sample figures of S runs (arrays of shape (S,) unless noted; errors over both axes).

    ``rms_error``, ``max_error`` (2, S) [rad] per axis [motor, load]; ``energy`` (2, S) [J] of
    |T omega| as ``simulate.metrics``; ``peak_torque`` [N*m]; ``time_at_limit`` [s] with any
    command at the torque limit; ``last_outside`` the last stamp whose worst-axis error exceeded
    the settling band (-1: never); ``diverged`` error above :data:`DIVERGED_ERROR` or not finite;
    ``spectral_radius`` the largest |pole| of the linear closed loop (design on truth) over the
    levels used. ``q`` (n+1, 4, S) and ``u`` (n+1, 2, S) only when recorded.
    """

    rms_error: np.ndarray
    max_error: np.ndarray
    energy: np.ndarray
    peak_torque: np.ndarray
    time_at_limit: np.ndarray
    last_outside: np.ndarray
    diverged: np.ndarray
    spectral_radius: np.ndarray
    q: np.ndarray | None = None
    u: np.ndarray | None = None


class _Law:
    """A batched control law: gains per level; ``torque`` answers measured ``qm`` (true ``q`` for rates)."""

    def start(self, level: int, qm: np.ndarray) -> None: ...

    def torque(self, k: int, level: int, qm: np.ndarray, q: np.ndarray, c_hat: np.ndarray) -> np.ndarray: ...

    def closed_loop(self, level: int, ad: np.ndarray, bd: np.ndarray) -> np.ndarray:
        """(S, nz, nz) the linear closed loop on the true (Ad, Bd), saturation and preload aside."""


class _LqrLaw(_Law):
    def __init__(self, est: Sequence[ActuatorParams], levels: Sequence[int], sched: Schedule, q_weight, r_weight):
        self.sched, self.dt = sched, sched.dt
        self.k, self.ki = {}, {}
        self.kz = {}
        for lvl in levels:
            k, ki, _ = lqr_gains(est, lvl, sched.dt, q_weight, r_weight)
            self.k[lvl], self.ki[lvl] = k, ki
            self.kz[lvl] = np.ascontiguousarray(np.concatenate([-k, ki], axis=2).transpose(1, 2, 0))
        self.z = None

    def start(self, level: int, qm: np.ndarray) -> None:
        xi = np.linalg.solve(self.ki[level], np.einsum("sij,js->si", self.k[level], qm)[:, :, None])[:, :, 0]
        self.z = np.concatenate([qm, xi.T])

    def torque(self, k, level, qm, q, c_hat):
        self.z[:4] = qm
        u = np.einsum("ijs,js->is", self.kz[level], self.z)
        u[0] -= c_hat
        u[1] += c_hat
        self.z[4:] += self.dt * (self.sched.position[k][:, None] - qm[0::2])
        return u

    def closed_loop(self, level: int, ad: np.ndarray, bd: np.ndarray) -> np.ndarray:
        s = ad.shape[0]
        m = np.zeros((s, 6, 6))
        m[:, :4, :4] = ad - bd @ self.k[level]
        m[:, :4, 4:] = bd @ self.ki[level]
        m[:, 4:, :4], m[:, 4:, 4:] = -self.dt * _C2, np.eye(2)
        return m


class _CtcLaw(_Law):
    def __init__(self, est: Sequence[ActuatorParams], levels: Sequence[int], sched: Schedule, kp, kd):
        self.sched, self.dt = sched, sched.dt
        self.kp, self.kd = (g[:, None] for g in check_gains(kp, kd))
        self.mass = np.array([[p.motor_inertia for p in est], [p.load_inertia for p in est]])
        self.damping = np.array([[p.motor_damping for p in est], [p.load_damping for p in est]])
        self.nk = {lvl: np.array([p.gear_ratio * model.k_eq(lvl, p.k0) for p in est]) for lvl in levels}

    def start(self, level, qm):
        pass

    def torque(self, k, level, qm, q, c_hat):
        s = self.sched
        theta, omega = qm[0::2], q[1::2]
        t_hat = s.acceleration[k][:, None] - self.kd * (omega - s.velocity[k][:, None]) \
            - self.kp * (theta - s.position[k][:, None])
        mid = theta[0] - theta[1] + 0.5 * self.dt * (omega[0] - omega[1])
        u = self.mass * t_hat + self.damping * omega
        spring = self.nk[level] * mid
        u[0] += spring - c_hat
        u[1] += -spring + c_hat
        return u

    def closed_loop(self, level, ad, bd):
        nk, h = self.nk[level], 0.5 * self.dt
        f = np.zeros((ad.shape[0], 2, 4))
        m, d, kp, kd = self.mass.T, self.damping.T, self.kp[:, 0], self.kd[:, 0]
        f[:, 0] = np.stack([-m[:, 0] * kp[0] + nk, -m[:, 0] * kd[0] + d[:, 0] + h * nk, -nk, -h * nk], axis=1)
        f[:, 1] = np.stack([-nk, -h * nk, -m[:, 1] * kp[1] + nk, -m[:, 1] * kd[1] + d[:, 1] + h * nk], axis=1)
        return ad + bd @ f


def _preload(bits: int, phi: np.ndarray, gear: np.ndarray, k0: np.ndarray) -> np.ndarray:
    """model.preload_torque for every sample: phi (3, S), gear ratio and K0 (S,) [N*m]."""
    on = np.array([2.0**i if b else 0.0 for i, b in enumerate(model.engaged(bits))])
    return gear * k0 * (on @ phi)


def simulate_batch(kind: str, truth: Sequence[ActuatorParams], estimates: Sequence[ActuatorParams],
                   sched: Schedule, options: Mapping[str, Any] | None = None,
                   measurement: Measurement | None = None, settle_band: float = 1e-3,
                   record: bool = False) -> BatchResult:
    """Run ``kind`` designed on ``estimates[i]`` against plant ``truth[i]`` for every sample i.

    Parameters
    ----------
    kind : ``lqr`` or ``ctc`` (:data:`BATCHABLE`), fully actuated.
    truth, estimates : S ActuatorParams each (the plant; the controller's model), backlash 0.
    sched : stamps, bits and reference (:func:`schedule`).
    options : the controller's registry parameters (``Q``, ``R`` for the LQR; ``kp``, ``kd`` for the CTC).
    measurement : sensor quantization and noise on the angles the controller sees.
    settle_band : [rad] worst-axis error band for the settling time (``last_outside``).
    record : keep the whole state and torque history (memory (n+1) x 6 x S floats).
    """
    options = dict(options or {})
    if len(truth) != len(estimates):
        raise ValueError(f"{len(truth)} true plants but {len(estimates)} controller models")
    for p in truth:
        if p.backlash != 0.0:
            raise ValueError("backlash > 0 is nonlinear: run it through simulate() (batchable() is False)")
    if kind == "lqr":
        law: _Law = _LqrLaw(estimates, sched.levels, sched, options.get("Q", DEFAULT_Q),
                            options.get("R", DEFAULT_R))
    elif kind == "ctc":
        law = _CtcLaw(estimates, sched.levels, sched, options.get("kp", DEFAULT_KP), options.get("kd", DEFAULT_KD))
    else:
        raise ValueError(f"{kind!r} cannot be batched (batchable: {', '.join(BATCHABLE)}); use simulate()")
    meas = measurement or Measurement()
    s, n, dt = len(truth), sched.steps, sched.dt
    disc = {lvl: discretize(truth, lvl, dt) for lvl in sched.levels}
    step = {lvl: np.ascontiguousarray(np.concatenate(disc[lvl], axis=2).transpose(1, 2, 0)) for lvl in disc}
    radius = np.zeros(s)
    for lvl, (ad, bd) in disc.items():
        radius = np.maximum(radius, np.abs(np.linalg.eigvals(law.closed_loop(lvl, ad, bd))).max(axis=1))
    gear_t, k0_t = (np.array([getattr(p, f) for p in truth]) for f in ("gear_ratio", "k0"))
    gear_h, k0_h = (np.array([getattr(p, f) for p in estimates]) for f in ("gear_ratio", "k0"))
    lim_h = np.array([p.torque_limit for p in estimates])
    lim_t = np.array([p.torque_limit for p in truth])
    limit = np.minimum(lim_h, lim_t)  # the controller saturates, then the plant (limits >= 0)

    w = np.zeros((6, s))  # [q; u + preload pair]: one einsum per step; starts at rest at 0 like simulate()
    q = w[:4]
    phi = np.zeros((3, s))
    c_t = c_h = np.zeros(s)
    sum_e2, max_e, energy = np.zeros((2, s)), np.zeros((2, s)), np.zeros((2, s))
    peak, at_limit, last_out = np.zeros(s), np.zeros(s), np.full(s, -1)
    qs = np.empty((n + 1, 4, s)) if record else None
    us = np.empty((n + 1, 2, s)) if record else None
    bits = int(sched.bits[0])
    with np.errstate(all="ignore"):  # a diverging sample overflows; it is flagged, not an error
        for k in range(n + 1):
            b = int(sched.bits[k])
            if b != bits or k == 0:
                if b != bits:
                    phi = _switch(bits, b, phi, q[0] - q[2])
                bits = b
                c_t, c_h = _preload(b, phi, gear_t, k0_t), _preload(b, phi, gear_h, k0_h)
            e = q[0::2] - sched.position[k][:, None]
            sum_e2 += e * e
            ae = np.abs(e)
            np.maximum(max_e, ae, out=max_e)
            last_out[np.maximum(ae[0], ae[1]) > settle_band] = k
            if record:
                qs[k] = q
            qm = meas.measure(q, k)
            if k == 0:
                law.start(b, qm)
            u = law.torque(k, b, qm, q, c_h)
            np.clip(u, -limit, limit, out=u)
            # Energy by dvsa_sim.power's rule (the bag metrics' and simulate()'s): trapezoid of |u_k omega_k|.
            energy += np.abs(u * q[1::2]) * (0.5 if k in (0, n) else 1.0)
            if record:
                us[k] = u
            if k == n:  # the answer to the last stamp is never applied within the run
                break
            au = np.abs(u)
            at_limit += np.maximum(au[0], au[1]) >= limit
            np.maximum(peak, np.maximum(au[0], au[1]), out=peak)
            w[4] = u[0] + c_t
            w[5] = u[1] - c_t
            w[:4] = np.einsum("ijs,js->is", step[b], w)
    rms = np.sqrt(sum_e2 / (n + 1))
    diverged = ~np.all(np.isfinite(max_e), axis=0) | (max_e.max(axis=0) > DIVERGED_ERROR)
    return BatchResult(rms, max_e, energy * dt, peak, at_limit * dt, last_out, diverged, radius, qs, us)


def _switch(old: int, new: int, phi: np.ndarray, deflection: np.ndarray) -> np.ndarray:
    """model.switched_rest_deflections for every sample: phi (3, S), deflection (S,)."""
    out = phi.copy()
    was = model.engaged(old)
    for i, on in enumerate(model.engaged(new)):
        if on and not was[i]:
            out[i] = deflection
        elif not on:
            out[i] = 0.0
    return out


class MeasuredController:
    """A scalar Controller behind the sensors of :class:`Measurement` (one sample): for ``simulate()``.

    ``counts`` per revolution (0: off) and ``noise`` (n+1, 2) [rad] as the batched path uses them,
    so a sample that falls back to the scalar path sees the same measurements.
    """

    def __init__(self, inner: Any, dt: float, counts: int = 0, noise: np.ndarray | None = None) -> None:
        self.inner, self.dt, self.underactuated = inner, dt, getattr(inner, "underactuated", False)
        self.meas = Measurement(None if not counts else np.array([float(counts)]),
                                None if noise is None else np.asarray(noise)[:, :, None])

    def reset(self) -> None:
        self.inner.reset()

    def update(self, t: float, q: np.ndarray, ref: Any, clutch: Any) -> np.ndarray:
        k = int(round(t / self.dt))
        return self.inner.update(t, self.meas.measure(np.asarray(q, float)[:, None], k)[:, 0], ref, clutch)
