"""Closed-loop simulation without ROS, stepped exactly as the lockstep graph steps (pure).

Per step k, as ``dvsa_sim.plant_node`` does it: at stamp ``t_k = k dt`` the plant applies
``plan.bits_at(t_k, tolerance=dt/2)`` (eq. 3 on a switch) and publishes its state; the controller
answers that state with the bits and rest deflections of that stamp; the plant steps with the
answer. This is the baseline the ROS graph is compared against.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from dvsa_sim.actuator import Actuator
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams
from dvsa_sim.power import energy, mean_power
from numpy.typing import ArrayLike

from .controller import Clutch, Controller, ReferenceHolder
from .trajectory import CubicTrajectory


@dataclass(frozen=True)
class SimResult:
    """Samples at stamps ``t = k dt``, k = 0..n.

    Attributes
    ----------
    t : (n+1,) [s]
    q : (n+1, 4) published state [theta_m, theta_m', theta_L, theta_L'] [rad, rad/s]
    u : (n+1, 2) torques applied from stamp k to k+1 (the answer to q[k], saturated) [N*m]
    reference : (n+1, 2) reference positions [motor, load] [rad]
    reference_velocity : (n+1, 2) [rad/s]
    bits : (n+1,) bits in effect at stamp k
    """

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray
    reference: np.ndarray
    reference_velocity: np.ndarray
    bits: np.ndarray

    @property
    def error(self) -> np.ndarray:
        """Tracking error theta - theta_d of [motor, load], (n+1, 2) [rad]."""
        return self.q[:, [0, 2]] - self.reference


def simulate(controller: Controller, trajectory: CubicTrajectory, plan: ClutchPlan | int, duration: float,
             params: ActuatorParams | None = None, dt: float = 1e-3,
             initial: ArrayLike = (0.0, 0.0, 0.0, 0.0), delay_steps: int = 0) -> SimResult:
    """Run ``controller`` on the true plant for ``duration`` [s] with the reference starting at t = 0.

    A controller with a ``preview_steps`` attribute > 0 (MPC) gets the reference's preview over
    that many steps in ``Reference.preview``.

    Parameters
    ----------
    controller : any Controller (reset first).
    trajectory : the reference, started at stamp 0.
    plan : the ClutchPlan (or constant bits) the clutch manager would publish.
    duration : simulated time [s]; n = round(duration / dt) steps.
    params : the true plant (default ActuatorParams()); the controller has its own estimates.
    dt : plant step [s].
    initial : initial [theta_m, theta_m', theta_L, theta_L'], springs unloaded (as a plant reset).
    delay_steps : the answer to the state of stamp k applies from step k + delay_steps; the plant
        holds the previous torque meanwhile (zero before the first answer lands). 0 is lockstep.
    """
    if int(delay_steps) != delay_steps or delay_steps < 0:
        raise ValueError(f"delay_steps must be an integer >= 0, got {delay_steps!r}")
    plan = ClutchPlan(plan) if isinstance(plan, int) else plan
    x0 = np.asarray(initial, dtype=float)
    act = Actuator(params or ActuatorParams(), dt, bits=plan.bits_at(0.0, 0.5 * dt))
    act.reset([x0[0], x0[2]], [x0[1], x0[3]])
    controller.reset()
    holder = ReferenceHolder()
    holder.set(trajectory, 0.0)
    preview_steps = int(getattr(controller, "preview_steps", 0) or 0)
    in_flight: deque[np.ndarray] = deque()
    held = np.zeros(2)
    n = int(round(duration / dt))
    # As the graph has it: t = stamp_ns * 1e-9 with integer stamps (k * dt rounds differently, e.g. at k = 11).
    t = np.arange(n + 1) * int(round(dt * 1e9)) * 1e-9
    q, u = np.empty((n + 1, 4)), np.empty((n + 1, 2))
    ref, ref_v, bits = np.empty((n + 1, 2)), np.empty((n + 1, 2)), np.empty(n + 1, dtype=int)
    for k in range(n + 1):
        b = plan.bits_at(t[k], tolerance=0.5 * dt)
        if b != act.bits:
            act.set_bits(b)
        q[k], bits[k] = act.q, act.bits
        r = holder.sample(t[k], act.q, preview_steps, dt)
        ref[k], ref_v[k] = r.position, r.velocity
        answer = controller.update(t[k], act.q.copy(), r, Clutch(act.bits, act.phi.copy()))
        if delay_steps:
            in_flight.append(answer)
            if len(in_flight) > delay_steps:
                held = in_flight.popleft()
            answer = held
        u[k] = act.step(answer)
    return SimResult(t, q, u, ref, ref_v, bits)


@dataclass(frozen=True)
class Metrics:
    """Tracking and energy of one run, per axis [motor, load] (Table 4's columns)."""

    rms_error: np.ndarray    # [rad]
    max_error: np.ndarray    # [rad]
    mean_power: np.ndarray   # mean |T omega| [W]
    energy: np.ndarray       # integral of |T omega| dt [J]

    @property
    def total_power(self) -> float:
        return float(self.mean_power.sum())

    @property
    def total_energy(self) -> float:
        return float(self.energy.sum())


def metrics(result: SimResult) -> Metrics:
    """RMS and max tracking error and |T omega| power and energy per axis of ``result``.

    Power and energy follow :mod:`dvsa_sim.power` (the rule of the bag metrics): ``|u_k omega_k|``
    at each stamp (u_k is applied from stamp k on), trapezoid rule over the stamps.
    """
    e = result.error
    omega = result.q[:, [1, 3]]
    return Metrics(np.sqrt(np.mean(e**2, axis=0)), np.max(np.abs(e), axis=0), mean_power(result.t, result.u, omega),
                   energy(result.t, result.u, omega))
