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
    t = np.arange(n + 1) * int(round(dt * 1e9)) * 1e-9  # the stamps as simulate() and the graph have them
    refs = [trajectory.reference(tk - 0.0) for tk in t]
    bits = np.array([plan.bits_at(tk, tolerance=0.5 * dt) for tk in t], dtype=int)
    return Schedule(dt, bits, np.array([r.position for r in refs]), np.array([r.velocity for r in refs]),
                    np.array([r.acceleration for r in refs]), trajectory.duration)


def discretize(params: Sequence[ActuatorParams], bits: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH (Ad (S,4,4), Bd (S,4,2)) of eq. 18 for each sample, equal samples computed once."""
    unique: dict[ActuatorParams, int] = {}
    by_id: dict[int, int] = {}  # the same object again (a study's one truth) skips hashing its fields
    index = np.array([by_id[id(p)] if id(p) in by_id else by_id.setdefault(id(p), unique.setdefault(p, len(unique)))
                      for p in params])
    n, m = 4, 2
    block = np.zeros((len(unique), n + m, n + m))
    for p, i in unique.items():
        block[i, :n, :n], block[i, :n, n:] = model.state_space(p, bits)
    e = expm_stack(block * dt)
    return e[index, :n, :n], e[index, :n, n:]


_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0, 129060195264000.0,
           10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152


def expm_stack(a: np.ndarray) -> np.ndarray:
    """exp of every matrix of ``a`` (S, n, n) as array operations over the stack: Pade 13 with
    scaling and squaring, each matrix scaled by its own ``||A^k||^(1/k)`` bound (Al-Mohy and
    Higham 2009, as scipy; without their extra ``ell`` term, which only adds squarings).

    ``scipy.linalg.expm`` takes stacks too but loops over them in Python (~30 us a matrix here,
    most of an LQR design per sample); this agrees with it to a few 1e-16 relative.
    """
    def norm(x: np.ndarray) -> np.ndarray:  # 1-norm of each matrix
        return np.abs(x).sum(axis=1).max(axis=1)

    a2 = a @ a
    a4 = a2 @ a2
    a6 = a4 @ a2
    a8 = a4 @ a4
    eta = np.maximum(norm(a8) ** (1 / 8), norm(a8 @ a2) ** (1 / 10))
    s = np.maximum(0, np.ceil(np.log2(np.maximum(eta, 1e-300) / _THETA13))).astype(int)
    f = (2.0 ** -s)[:, None, None]
    a, a2, a4, a6 = a * f, a2 * f**2, a4 * f**4, a6 * f**6
    b = _PADE13
    eye = np.eye(a.shape[-1])
    u = a @ (a6 @ (b[13] * a6 + b[11] * a4 + b[9] * a2) + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * eye)
    v = a6 @ (b[12] * a6 + b[10] * a4 + b[8] * a2) + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * eye
    r = np.linalg.solve(v - u, v + u)
    for i in range(int(s.max(initial=0))):
        more = s > i
        r[more] = r[more] @ r[more]
    return r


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
        both = np.linalg.solve(w, np.concatenate([ak, g], axis=2))  # one factorization for both
        wa, wg = both[:, :, :n], both[:, :, n:]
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
    k, ki, closed = _servo_gains(estimates, bits, dt, q_weight, r_weight)
    return k, ki, np.linalg.eigvals(closed)


def _servo_gains(estimates, bits, dt, q_weight, r_weight) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """K (S,2,4), K_I (S,2,2) and the designed closed loop (S,6,6) (its poles cost an eig: only on demand)."""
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
    return k_hat[:, :, :4], -k_hat[:, :, 4:], phi - gamma @ k_hat


@dataclass(frozen=True)
class Measurement:
    """Sensor model of the plant's ``dvsa_sim.plant.Sensor``: angles quantized to 2 pi / counts, plus white noise.

    ``counts`` (S,) 0 means no quantization; ``noise`` (n+1, 2, S) is the angle noise [rad] added
    at each stamp (std times standard normals drawn per sample), or None. Velocities are exact.
    """

    counts: np.ndarray | None = None
    noise: np.ndarray | None = None

    def __post_init__(self) -> None:
        # Per step only the rounding: the resolutions (the Sensor's 2 pi / counts) once.
        on = None if self.counts is None else np.asarray(self.counts) > 0
        res = None if on is None else np.where(on, 2 * np.pi / np.maximum(self.counts, 1), 1.0)
        object.__setattr__(self, "_res", res)
        object.__setattr__(self, "_some_exact", on is not None and not on.all())
        object.__setattr__(self, "_on", on)

    def measure(self, q: np.ndarray, k: int) -> np.ndarray:
        if self._res is None and self.noise is None:
            return q
        qm = q.copy()
        if self._res is not None:
            quantized = np.round(q[0::2] / self._res) * self._res
            qm[0::2] = np.where(self._on, quantized, q[0::2]) if self._some_exact else quantized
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
    """A batched control law: ``u = G[level] z`` over its own state vector ``z`` (samples last).

    ``z`` holds the measured state and whatever else the law adds linearly (the preload it
    cancels, feedforward, integrators), so one ``einsum`` answers a step for every sample.
    """

    def start(self, level: int, qm: np.ndarray, c_hat: np.ndarray) -> None: ...

    def switch(self, level: int, c_hat: np.ndarray) -> None:
        """The clutches changed: ``c_hat`` (S,) is the preload [N*m] the law now cancels."""

    def torque(self, k: int, level: int, qm: np.ndarray) -> np.ndarray:
        """(2, S) unsaturated torques answering the measured state ``qm`` (4, S) at stamp k."""

    def closed_loop(self, level: int, ad: np.ndarray, bd: np.ndarray) -> np.ndarray:
        """(S, nz, nz) the linear closed loop on the true (Ad, Bd), saturation and preload aside."""


class _LqrLaw(_Law):
    """``lqr.LqrServo`` (fully actuated, no delay): ``u = -K q + K_I xi - [c, -c]``, and the integrator
    ``xi += dt (r - theta)`` unless a torque beyond the limit would be pushed further (its
    conditional integration), z = [q; xi; c]."""

    def __init__(self, est: Sequence[ActuatorParams], levels: Sequence[int], sched: Schedule, q_weight, r_weight):
        self.sched, self.dt = sched, sched.dt
        self.limit = np.array([p.torque_limit for p in est])  # the servo's own limit (its anti-windup)
        self.k, self.ki, self.kit, self.g = {}, {}, {}, {}
        for lvl in levels:
            k, ki = _servo_gains(est, lvl, sched.dt, q_weight, r_weight)[:2]
            self.k[lvl], self.ki[lvl] = k, ki
            self.kit[lvl] = np.ascontiguousarray(ki.transpose(1, 2, 0))
            preload = np.broadcast_to(np.array([-1.0, 1.0])[None, :, None], (len(est), 2, 1))
            self.g[lvl] = np.ascontiguousarray(np.concatenate([-k, ki, preload], axis=2).transpose(1, 2, 0))
        self.z = np.zeros((7, len(est)))

    def start(self, level, qm, c_hat):
        xi = np.linalg.solve(self.ki[level], np.einsum("sij,js->si", self.k[level], qm)[:, :, None])[:, :, 0]
        self.z[:4], self.z[4:6], self.z[6] = qm, xi.T, c_hat

    def switch(self, level, c_hat):
        self.z[6] = c_hat

    def torque(self, k, level, qm):
        z = self.z
        z[:4] = qm
        u = np.einsum("ijs,js->is", self.g[level], z)
        inc = self.sched.position[k][:, None] - qm[0::2]
        inc *= self.dt
        beyond = np.abs(u) > self.limit
        if beyond.any():  # rare: only then is the direction of the increment needed
            push = np.einsum("ijs,js->is", self.kit[level], inc)
            hold = (beyond & (push * u > 0)).any(axis=0)
            inc[:, hold] = 0.0
        z[4:6] += inc
        return u

    def closed_loop(self, level: int, ad: np.ndarray, bd: np.ndarray) -> np.ndarray:
        s = ad.shape[0]
        m = np.zeros((s, 6, 6))
        m[:, :4, :4] = ad - bd @ self.k[level]
        m[:, :4, 4:] = bd @ self.ki[level]
        m[:, 4:, :4], m[:, 4:, 4:] = -self.dt * _C2, np.eye(2)
        return m


class _CtcLaw(_Law):
    """``ctc.ComputedTorque`` (fully actuated): ``u = M_hat (a - kd (omega - v) - kp (theta - p))
    + B_hat omega + K_hat (mid-step deflection) - [c, -c]``, linear in z = [q; c; a + kd v + kp p]."""

    def __init__(self, est: Sequence[ActuatorParams], levels: Sequence[int], sched: Schedule, kp, kd):
        self.sched, self.dt = sched, sched.dt
        self.kp, self.kd = check_gains(kp, kd)
        self.mass = np.array([[p.motor_inertia for p in est], [p.load_inertia for p in est]])
        self.damping = np.array([[p.motor_damping for p in est], [p.load_damping for p in est]])
        self.nk = {lvl: np.array([p.gear_ratio * model.k_eq(lvl, p.k0) for p in est]) for lvl in levels}
        # The reference's part of t_hat per stamp, (n+1, 2).
        self.feedforward = sched.acceleration + self.kd * sched.velocity + self.kp * sched.position
        self.g = {}
        for lvl in levels:
            g = np.zeros((2, 7, len(est)))
            g[:, :4] = self._state_gain(lvl).transpose(1, 2, 0)
            g[:, 4] = [[-1.0], [1.0]]
            g[0, 5], g[1, 6] = self.mass
            self.g[lvl] = g
        self.z = np.zeros((7, len(est)))

    def _state_gain(self, level: int) -> np.ndarray:
        """(S, 2, 4): the torques' dependence on [theta_m, omega_m, theta_L, omega_L]."""
        nk, h = self.nk[level], 0.5 * self.dt
        m, d, kp, kd = self.mass, self.damping, self.kp, self.kd
        f = np.zeros((nk.shape[0], 2, 4))
        f[:, 0] = np.stack([-m[0] * kp[0] + nk, -m[0] * kd[0] + d[0] + h * nk, -nk, -h * nk], axis=1)
        f[:, 1] = np.stack([-nk, -h * nk, -m[1] * kp[1] + nk, -m[1] * kd[1] + d[1] + h * nk], axis=1)
        return f

    def start(self, level, qm, c_hat):
        self.z[4] = c_hat

    def switch(self, level, c_hat):
        self.z[4] = c_hat

    def torque(self, k, level, qm):
        z = self.z
        z[:4] = qm
        z[5:7] = self.feedforward[k][:, None]
        return np.einsum("ijs,js->is", self.g[level], z)

    def closed_loop(self, level, ad, bd):
        return ad + bd @ self._state_gain(level)


def _preload(bits: int, phi: np.ndarray, gear: np.ndarray, k0: np.ndarray) -> np.ndarray:
    """model.preload_torque for every sample: phi (3, S), gear ratio and K0 (S,) [N*m]."""
    on = np.array([2.0**i if b else 0.0 for i, b in enumerate(model.engaged(bits))])
    return gear * k0 * (on @ phi)


BLOCK = 32
"""Stamps whose states and torques are buffered before the metrics take them in one go: the
per-step numpy calls are what bounds a step (a few us each, whatever S), so the loop keeps
only the law, the saturation and the transition; 32 x 6 x S floats stay in cache."""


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
    # [Ad | Bd | Bd (1, -1)] acting on w = [q; u; c]: the plant adds the preload pair (c, -c) to u.
    step = {lvl: np.concatenate([ad, bd, bd[:, :, :1] - bd[:, :, 1:]], axis=2) for lvl, (ad, bd) in disc.items()}
    shared = len({id(p) for p in truth}) == 1 or len(set(truth)) == 1  # one true plant: a matmul, 6x faster than einsum
    step = {lvl: m[0].copy() if shared else np.ascontiguousarray(m.transpose(1, 2, 0)) for lvl, m in step.items()}
    radius = np.zeros(s)
    for lvl, (ad, bd) in disc.items():
        radius = np.maximum(radius, np.abs(np.linalg.eigvals(law.closed_loop(lvl, ad, bd))).max(axis=1))
    gear_t, k0_t = (np.array([getattr(p, f) for p in truth]) for f in ("gear_ratio", "k0"))
    gear_h, k0_h = (np.array([getattr(p, f) for p in estimates]) for f in ("gear_ratio", "k0"))
    lim_h = np.array([p.torque_limit for p in estimates])
    lim_t = np.array([p.torque_limit for p in truth])
    limit = np.minimum(lim_h, lim_t)  # the controller saturates, then the plant (limits >= 0)

    w = np.zeros((7, s))  # [q; u; c]: starts at rest at 0 like simulate()
    q = w[:4]
    phi = np.zeros((3, s))
    acc = _Metrics(s, sched, settle_band, limit)
    hist = np.empty((6, n + 1 if record else min(BLOCK, n + 1), s))  # [q; u] by row: the metrics read rows
    first = 0  # stamp of hist[0]
    bits = int(sched.bits[0])
    with np.errstate(all="ignore"):  # a diverging sample overflows; it is flagged, not an error
        for k in range(n + 1):
            b = int(sched.bits[k])
            if b != bits or k == 0:
                if b != bits:
                    phi = _switch(bits, b, phi, q[0] - q[2])
                bits = b
                w[6] = _preload(b, phi, gear_t, k0_t)
                c_h = _preload(b, phi, gear_h, k0_h)
                if k:
                    law.switch(b, c_h)
            qm = meas.measure(q, k)
            if k == 0:
                law.start(b, qm, c_h)
            u = law.torque(k, b, qm)
            np.minimum(u, limit, out=w[4:6])
            np.maximum(w[4:6], -limit, out=w[4:6])
            hist[:, k - first] = w[:6]
            if k - first == hist.shape[1] - 1 or k == n:
                acc.add(first, hist[:, :k - first + 1])
                first = k + 1
            if k == n:  # the answer to the last stamp is never applied within the run
                break
            w[:4] = step[b] @ w if shared else np.einsum("ijs,js->is", step[b], w)
    qs, us = (hist[:4].transpose(1, 0, 2), hist[4:].transpose(1, 0, 2)) if record else (None, None)
    return acc.result(radius, qs, us)


class _Metrics:
    """The figures of :class:`BatchResult`, taken in blocks of stamps (errors, energy, limits)."""

    def __init__(self, s: int, sched: Schedule, band: float, limit: np.ndarray) -> None:
        self.sched, self.band, self.limit, self.n = sched, band, limit, sched.steps
        self.sum_e2, self.max_e, self.energy = np.zeros((2, s)), np.zeros((2, s)), np.zeros((2, s))
        self.peak, self.at_limit, self.last_out = np.zeros(s), np.zeros(s), np.full(s, -1)

    def add(self, first: int, block: np.ndarray) -> None:
        """Stamps ``first ..`` of ``block`` (6, L, S): rows q (4) and u (2), a column per stamp."""
        length, n = block.shape[1], self.n
        ref = self.sched.position[first:first + length]
        worst = None
        for axis in (0, 1):
            e = block[2 * axis] - ref[:, axis, None]
            self.sum_e2[axis] += np.einsum("ls,ls->s", e, e)
            np.abs(e, out=e)
            np.maximum(self.max_e[axis], e.max(axis=0), out=self.max_e[axis])
            worst = e if worst is None else np.maximum(worst, e, out=worst)
        outside = worst > self.band
        last = length - 1 - np.argmax(outside[::-1], axis=0)
        self.last_out = np.where(outside.any(axis=0), first + last, self.last_out)
        top = None
        for axis in (0, 1):
            u = block[4 + axis]
            # Energy by dvsa_sim.power's rule (the bag metrics' and simulate()'s): trapezoid of |u_k omega_k|.
            power = np.abs(u * block[1 + 2 * axis])
            self.energy[axis] += power.sum(axis=0)
            for i in {0, length - 1}:
                if first + i in (0, n):
                    self.energy[axis] -= 0.5 * power[i]
            au = np.abs(u[:max(0, min(length, n - first))])  # the last stamp's answer is never applied
            top = au if top is None else np.maximum(top, au, out=top)
        self.at_limit += np.count_nonzero(top >= self.limit, axis=0)
        np.maximum(self.peak, top.max(axis=0, initial=0.0), out=self.peak)

    def result(self, radius: np.ndarray, qs: np.ndarray | None, us: np.ndarray | None) -> BatchResult:
        dt = self.sched.dt
        rms = np.sqrt(self.sum_e2 / (self.n + 1))
        diverged = ~np.all(np.isfinite(self.max_e), axis=0) | (self.max_e.max(axis=0) > DIVERGED_ERROR)
        return BatchResult(rms, self.max_e, self.energy * dt, self.peak, self.at_limit * dt, self.last_out,
                           diverged, radius, qs, us)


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
        self.preview_steps = getattr(inner, "preview_steps", 0)  # simulate() gives an MPC its preview through this
        self.meas = Measurement(None if not counts else np.array([float(counts)]),
                                None if noise is None else np.asarray(noise)[:, :, None])

    def reset(self) -> None:
        self.inner.reset()

    def update(self, t: float, q: np.ndarray, ref: Any, clutch: Any) -> np.ndarray:
        k = int(round(t / self.dt))
        return self.inner.update(t, self.meas.measure(np.asarray(q, float)[:, None], k)[:, 0], ref, clutch)
