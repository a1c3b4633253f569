"""Linear model-predictive control on the exact-ZOH model, gain-scheduled by bits (issue 15).

Per bits level the plant over one step of ``dt`` is ``x_{k+1} = Ad x_k + Bd u_k`` (dvsa_sim.model:
``state_space`` + ``zoh``, exactly what the plant integrates). The spring preload
``c = preload_torque(bits, phi)`` of the rest deflections (eq. 3) is a constant shift of the
motor angle: ``tau_s = N K_eq (theta_m - c / (N K_eq) - theta_L)``, so in the shifted state
``x = q - [c / (N K_eq), 0, 0, 0]`` the model is homogeneous and the inputs are the true
torques, bounded by a plain box ``|u| <= torque_limit``.

Over a horizon of H steps the condensed problem in ``U = [u_0 .. u_{H-1}]`` is

    min  sum_{i=1}^{H-1} e_i' Q e_i + e_H' P e_H + sum_{i=0}^{H-1} (u_i - u_ref,i)' R (u_i - u_ref,i)
    s.t. -torque_limit <= U <= torque_limit,      e_i = x_i - x_ref,i,  x_i = Ad^i x_0 + ...

with the reference's preview ``x_ref,i`` (positions and velocities of both joints) and ``P`` the
infinite-horizon (DARE) cost, so that unconstrained the plan is the LQR's. ``u_ref,i`` is the
least-squares input that carries the reference along the model, ``pinv(Bd) (x_ref,i+1 - Ad x_ref,i)``
(fully actuated): R then prices the deviation from the torque the reference needs, not the torque
itself, which would leave a tracking bias of about u / K (3e-3 deg at these weights). Underactuated
(T_ext = 0, Q on theta_L only) the motor's reference is not given, so ``u_ref = 0`` there, and
the motor's reference in the terminal cost is the relaxed spring's (``x_m = theta_L``).

Only ``q`` of the QP changes from step to step (``P``, the box, its factorization stay), so each
level is set up once in OSQP and each step is one ``update(q=...)`` and a warm-started ``solve()``.
A solve that does not report *solved* falls back to the previous plan shifted by one step
(clipped), counted in ``fallbacks``.

``delay_steps = d``: the answer to state k applies from step k + d (the plant holds the previous
torque meanwhile). The plan then starts from the state predicted d steps ahead with the commands
already sent, against the reference of those steps (the MPC form of the augmented design).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np
import osqp
import scipy.linalg
import scipy.sparse as sp
from dvsa_sim import model
from dvsa_sim.model import ActuatorParams
from numpy.typing import ArrayLike

from .controller import Clutch, ControllerBase, Parameter
from .errors import DesignError, WeightError
from .plant_status import NOMINAL, PlantStatus
from .trajectory import Reference

DEFAULT_HORIZON = 20
"""Steps of the plan (20 ms at 1 kHz): beyond the servo's 1/100 s time constant, and small enough
that update + solve stays near 0.1 ms (the realtime budget is ~0.2 ms of the 1 ms step)."""
DEFAULT_Q = (1.0e5, 10.0, 1.0e5, 10.0)
"""Diagonal of Q over the errors of [theta_m, theta_m', theta_L, theta_L'] [1/rad^2, s^2/rad^2]
(underactuated the motor entries are set to zero). With the preview's feedforward the weights
hardly move the lockstep error (paper reference: 1.1e-8 deg here, 2e-9 deg at the LQR's 1e6);
they set how hard the plan reacts to a surprise. 1e5 keeps it stable when the commands land up
to 2 steps later than designed for (realtime latency; 1e6 saturates at 2) and costs little at the
torque limit (saturation-*: 0.086 deg vs 0.070 deg at 1e6, CTC 0.49 deg)."""
DEFAULT_R = (1.0, 1.0)
"""Diagonal of R over [T_in, T_ext] deviations from the reference's torque [1/(N*m)^2]."""
DEFAULT_EPS = 1e-5
"""OSQP's absolute and relative tolerance. Measured on the paper's reference: 1e-5 gives 2e-9 deg
worst-axis RMS in ~10 iterations (1e-6: 4e-10 deg, ~15; 1e-4: 1.5e-8 deg, ~5 but 1.3e-5 deg max
error on the deflection reference). Polishing is off: it prints to stdout from C on every solve
and the tolerance alone is 5000x inside the 1e-5 deg target."""
DEFAULT_MAX_ITER = 200
"""ADMM iterations before a solve counts as failed (then the previous plan, shifted, is used)."""

_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)


@dataclass
class _Level:
    """One bits level's prepared problem: q_qp = F x0 + W xr (x0 shifted state, xr the reference rows)."""

    bits: int
    ad: np.ndarray
    bd: np.ndarray
    solver: osqp.OSQP
    F: np.ndarray            # (m H, 4)
    W: np.ndarray            # (m H, 4 (H + 1))
    delay_x: np.ndarray      # Ad^d (4, 4)
    delay_u: np.ndarray      # [Ad^(d-1) Bd, ..., Bd] (4, d m)


def _diag(values: ArrayLike, n: int, name: str) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim < 2:
        arr = arr.reshape(-1)
        if arr.size == n * n:
            arr = arr.reshape(n, n)
        elif arr.size == n:
            arr = np.diag(arr)
        else:
            raise WeightError(f"MPC {name} must have {n} (diagonal) or {n * n} (full, row-major) entries, got {arr.size}")
    if arr.shape != (n, n) or not np.all(np.isfinite(arr)) or not np.allclose(arr, arr.T):
        raise WeightError(f"MPC {name} must be a finite symmetric {n}x{n} matrix, got shape {arr.shape}")
    return arr


class MpcController(ControllerBase):
    """Gain-scheduled linear MPC of both joints (or of theta_L with T_in alone) with hard torque limits.

    Parameters
    ----------
    params : ActuatorParams
        The (estimated) model; ``torque_limit`` bounds both inputs.
    dt : float
        Controller period = plant step [s].
    horizon : int
        Plan length H [steps], >= 1.
    q_weight : 4 diagonal entries or 4x4
        Q over the errors of [theta_m, theta_m', theta_L, theta_L'], symmetric PSD.
    r_weight : 2 diagonal entries or 2x2
        R over [T_in, T_ext] [1/(N*m)^2], symmetric PD (underactuated: R[0, 0]).
    underactuated : bool
        T_ext = 0; track theta_L (Q's motor rows and columns are dropped).
    delay_steps : int
        Steps d between a state and the step its command applies from (0: the same step).
    eps, max_iter : OSQP tolerance and iteration limit per solve.
    warn : where warnings go (default: this module's logger).

    Raises
    ------
    WeightError, DesignError
        Malformed weights or horizon; a level whose DARE has no stabilizing solution.

    Attributes
    ----------
    preview_steps : int
        Steps of reference preview the caller must put in ``Reference.preview`` (H + d).
    solves, fallbacks : int
        QPs solved, and those not solved (the shifted previous plan was used).
    """

    parameters = (
        Parameter("horizon", DEFAULT_HORIZON, "plan length [steps]", 1, 100),
        Parameter("Q", DEFAULT_Q, "MPC Q over the errors of [theta_m, theta_m', theta_L, theta_L'] "
                  "[1/rad^2, s^2/rad^2]: 4 diagonal or 16 row-major entries", numbers=True),
        Parameter("R", DEFAULT_R, "MPC R over [T_in, T_ext] deviations from the reference's torque "
                  "[1/(N*m)^2]: 2 diagonal or 4 row-major entries", numbers=True),
        Parameter("delay_steps", 0, "steps from a state to the step its command applies from; the plan "
                  "accounts for them (0 in lockstep, 1 in realtime by default)", 0, 10, realtime_default=1),
        Parameter("eps", DEFAULT_EPS, "OSQP absolute and relative tolerance", 1e-12, 1e-2),
        Parameter("max_iter", DEFAULT_MAX_ITER, "OSQP iterations per step before the fallback", 1, 10000),
    )

    @classmethod
    def from_parameters(cls, params: ActuatorParams, dt: float, values, *, underactuated: bool = False,
                        warn: Callable[[str], None] | None = None) -> "MpcController":
        return cls(params, dt, int(values["horizon"]), values["Q"], values["R"], underactuated,
                   int(values["delay_steps"]), float(values["eps"]), int(values["max_iter"]), warn)

    def describe(self) -> list[str]:
        return [f"horizon {self.horizon} steps, delay {self.delay_steps} steps, OSQP eps {self.settings['eps_abs']:g}, "
                f"max_iter {self.settings['max_iter']}; one prepared problem per bits level"]

    def diagnostics(self) -> dict[str, object]:
        return {"solves": self.solves, "solver_fallbacks": self.fallbacks}

    def __init__(self, params: ActuatorParams, dt: float = 1e-3, horizon: int = DEFAULT_HORIZON,
                 q_weight: ArrayLike = DEFAULT_Q, r_weight: ArrayLike = DEFAULT_R, underactuated: bool = False,
                 delay_steps: int = 0, eps: float = DEFAULT_EPS, max_iter: int = DEFAULT_MAX_ITER,
                 warn: Callable[[str], None] | None = None) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise DesignError(f"MPC dt must be > 0 s, got {dt!r}")
        if int(horizon) != horizon or horizon < 1:
            raise DesignError(f"MPC horizon must be an integer >= 1 step, got {horizon!r}")
        if int(delay_steps) != delay_steps or delay_steps < 0:
            raise DesignError(f"MPC delay_steps must be an integer >= 0, got {delay_steps!r}")
        if not (np.isfinite(eps) and eps > 0):
            raise DesignError(f"MPC eps must be > 0, got {eps!r}")
        if int(max_iter) != max_iter or max_iter < 1:
            raise DesignError(f"MPC max_iter must be an integer >= 1, got {max_iter!r}")
        self.params, self.dt, self.underactuated = params, float(dt), bool(underactuated)
        self.horizon, self.delay_steps = int(horizon), int(delay_steps)
        self.preview_steps = self.horizon + self.delay_steps
        self.warn = warn or logging.getLogger(__name__).warning
        self.m = 1 if self.underactuated else 2
        q = _diag(q_weight, 4, "Q")
        r = _diag(r_weight, 2, "R")
        if np.linalg.eigvalsh(q).min() < -1e-10 * max(1.0, np.abs(q).max()):
            raise WeightError("MPC Q must be positive semi-definite")
        if np.linalg.eigvalsh(r).min() <= 0:
            raise WeightError("MPC R must be positive definite")
        if self.underactuated:
            q = q.copy()
            q[:2, :], q[:, :2] = 0.0, 0.0
            r = r[:1, :1]
        self.q_weight, self.r_weight = q, r
        self.settings = dict(verbose=False, eps_abs=eps, eps_rel=eps, max_iter=int(max_iter), polishing=False,
                             check_termination=5, warm_starting=True)
        self.levels: dict[int, _Level | None] = {}
        self.unavailable: dict[int, str] = {}
        for bits in range(model.MAX_BITS + 1):
            if self.underactuated and bits == 0:
                self.levels[bits] = None
                self.unavailable[bits] = "bits 0: no spring engaged, T_in cannot move the load"
                continue
            self.levels[bits] = self._prepare(bits)
        self.solves = 0
        self.fallbacks = 0
        self.reset()

    # -- design ------------------------------------------------------------------------------
    def _prepare(self, bits: int) -> _Level:
        h, m, d = self.horizon, self.m, self.delay_steps
        ad, bd = model.zoh(*model.state_space(self.params, bits), self.dt)
        bd = bd[:, :m]
        q, r = self.q_weight, self.r_weight
        try:
            terminal = scipy.linalg.solve_discrete_are(ad, bd, q, r)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise DesignError(f"MPC design for bits {bits}: no stabilizing terminal cost (DARE): {exc}") from None
        powers = [np.eye(4)]
        for _ in range(max(h, d)):
            powers.append(ad @ powers[-1])
        sx = np.vstack(powers[1:h + 1])
        su = np.zeros((4 * h, m * h))
        for i in range(h):
            for j in range(i + 1):
                su[4 * i:4 * i + 4, m * j:m * j + m] = powers[i - j] @ bd
        qbar = scipy.linalg.block_diag(*([q] * (h - 1) + [terminal]))
        rbar = np.kron(np.eye(h), r)
        hessian = su.T @ qbar @ su + rbar
        hessian = 0.5 * (hessian + hessian.T)
        # u_ref,i = pinv(Bd) (xr_{i+1} - Ad xr_i): a linear map of the reference rows xr_0..xr_H.
        ff = np.zeros((m * h, 4 * (h + 1)))
        if not self.underactuated:
            pinv = np.linalg.pinv(bd)
            for i in range(h):
                ff[m * i:m * i + m, 4 * i:4 * i + 4] = -pinv @ ad
                ff[m * i:m * i + m, 4 * i + 4:4 * i + 8] = pinv
        # q_qp = Su' Qbar (Sx x0 - Xr[1:]) - Rbar U_ref
        w = np.zeros((m * h, 4 * (h + 1)))
        w[:, 4:] = -su.T @ qbar
        w -= rbar @ ff
        limit = self.params.torque_limit
        solver = osqp.OSQP()
        solver.setup(sp.csc_matrix(np.triu(hessian)), np.zeros(m * h), sp.identity(m * h, format="csc"),
                     np.full(m * h, -limit), np.full(m * h, limit), **self.settings)
        delay_u = np.hstack([powers[d - 1 - j] @ bd for j in range(d)]) if d else np.zeros((4, 0))
        return _Level(bits, ad, bd, solver, su.T @ qbar @ sx, w, powers[d], delay_u)

    # -- per step ----------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the plans and the commands in flight (at rest: zero torque pending)."""
        self._plan: np.ndarray | None = None
        self._rows = np.empty((self.preview_steps + 1, 4))
        self._pending = np.zeros((self.delay_steps, self.m))
        self._level: _Level | None = None
        self._t_last: float | None = None
        self._before: tuple[np.ndarray, np.ndarray | None] = (self._pending, None)
        self._warned = False

    def _reference_rows(self, ref: Reference, shift: float) -> np.ndarray:
        """Reference states [theta_m - shift, theta_m', theta_L, theta_L'] at steps d .. d + H, (H + 1, 4)."""
        rows = self._rows  # reused: this runs every step
        rows[0, 0::2], rows[0, 1::2] = ref.position, ref.velocity
        have = 0
        if ref.preview is not None:
            have = min(len(ref.preview), rows.shape[0] - 1)
            rows[1:have + 1, 0::2] = ref.preview.positions[:have]
            rows[1:have + 1, 1::2] = ref.preview.velocities[:have]
        rows[have + 1:] = rows[have]  # no (or too short a) preview: hold the last sample known
        if self.underactuated:
            # Q ignores the motor, but the terminal cost (the DARE's value function) does not: give it
            # the motor state that goes with the load's, the relaxed spring (x_m = theta_L). The
            # motor's dynamic lead, (I_L theta_L'' + B_L theta_L') / (N K_eq), is left out: on the paper's
            # move at most 1.9e-4 rad (bits 2), and zero at rest, where a wrong motor reference would bias.
            rows[:, 0], rows[:, 1] = rows[:, 2], rows[:, 3]
        else:
            rows[:, 0] -= shift
        return rows[self.delay_steps:]

    def update(self, t: float, q: np.ndarray, ref: Reference, clutch: Clutch,
               status: PlantStatus = NOMINAL) -> np.ndarray:
        """Torques [T_in, T_ext] [N*m] within +-torque_limit, answering state ``q`` at ``t`` [s].

        ``ref.preview`` should hold ``preview_steps`` steps (else the last sample is held).
        ``status`` is accepted for the common controller interface; the MPC has no integrator.
        """
        if t == self._t_last:  # the same step again: start from the commands in flight before it
            self._pending, self._plan = self._before
        self._t_last, self._before = t, (self._pending, self._plan)
        level = self.levels[clutch.bits]
        if level is None:
            if not self._warned:
                self._warned = True
                self.warn(f"bits {clutch.bits}: no spring engaged, T_in cannot move the load; holding zero torque")
            self._commit(np.zeros(self.m), None)
            return np.zeros(2)
        self._warned = False
        nk = self.params.gear_ratio * model.k_eq(clutch.bits, self.params.k0)
        shift = model.preload_torque(clutch.bits, clutch.phi, self.params) / nk if nk > 0 else 0.0
        x0 = np.asarray(q, dtype=float).copy()
        x0[0] -= shift
        if self.delay_steps:
            x0 = level.delay_x @ x0 + level.delay_u @ self._pending.reshape(-1)
        xr = self._reference_rows(ref, shift)
        if level is not self._level and self._plan is not None:
            level.solver.warm_start(x=self._plan)  # a switch: start the new level from the plan in hand
        self._level = level
        level.solver.update(q=level.F @ x0 + level.W @ xr.reshape(-1))
        result = level.solver.solve(raise_error=False)
        self.solves += 1
        if result.info.status_val == _SOLVED:
            plan = result.x
        else:
            self.fallbacks += 1
            plan = self._shifted() if self._plan is not None else np.zeros(self.m * self.horizon)
        # OSQP meets the box to its tolerance (~1e-5 N*m): clip what is sent, so it never exceeds the limit.
        u = np.clip(plan[:self.m], -self.params.torque_limit, self.params.torque_limit)
        self._commit(u, plan)
        return np.array([u[0], 0.0]) if self.underactuated else u.copy()

    def _shifted(self) -> np.ndarray:
        plan = self._plan
        return np.concatenate([plan[self.m:], plan[-self.m:]])

    def _commit(self, u: np.ndarray, plan: np.ndarray | None) -> None:
        if self.delay_steps:
            self._pending = np.vstack([self._pending[1:], u])
        self._plan = plan
