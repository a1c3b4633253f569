"""Ringdown identification that copes with Coulomb friction and lossy gears; no ROS.

With one joint clamped the other obeys, about the spring's zero c (x measured from it),

    I x'' + B x' + F_c sign(x') + g k x = 0,    k = N*K_eq known,

where g = 1 without gear losses; with a stage of efficiency eta (dvsa_sim.model.PlantEffects)
g = eta while the spring drives the joint (returning, x x' < 0) and 1/eta while the joint winds
the spring. Coulomb friction makes the envelope decay linearly (the log decrement reads it as
extra damping that grows as the amplitude falls), and eta makes it lose a factor eta per half
cycle (read as extra damping too); the joint finally sticks where |eta k x| <= F_c.

The method: an output-error least-squares fit of that ODE's exact solution to the trace. The
solution is piecewise analytic: between a rest point and the next (and, with eta < 1, the
zero crossing in between) it is a damped oscillation about -s F_c / (g k), s the direction of
motion; at rest the joint sticks or turns. Unknowns: I, B, F_c, the initial angle and velocity,
and c. Starting values come from the extrema: peak-to-peak amplitudes obey the affine map
P' = r P - 2 (1 + r) F_c / k, which gives r (hence B) and F_c; their spacing gives I.
Confidence intervals: the Gauss-Newton covariance s^2 (J^T J)^-1 at the optimum, with the
residual variance s^2 and Student's t. Quantisation makes the residual non-white, so read the
intervals as the fit's precision, not as a guarantee.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares
from scipy.special import expit
from scipy.stats import t as student_t

from .errors import FitDivergedError, IdentificationError, TooFewCyclesError
from .estimator import _alternating_extrema, _period_in_samples, _validate

MIN_HALF_CYCLES = 3  # the affine amplitude map needs three peak-to-peak values
QUANTIZER_WIDTH = 0.05  # [counts]: sharp, so the smoothing itself does not bias (0.15 did)


@dataclass(frozen=True)
class CoulombRingdownEstimate:
    """I, B and F_c identified from one clamped ringdown, with confidence intervals.

    Attributes
    ----------
    inertia, damping, coulomb_friction : float
        I [kg m^2], B [N m s/rad], F_c [N m].
    inertia_ci, damping_ci, coulomb_friction_ci : float
        Half-widths of their ``confidence`` intervals (same units).
    confidence : float
        Level of the intervals, e.g. 0.95.
    natural_frequency, damping_ratio : float
        sqrt(k / I) [rad/s] and B / (2 sqrt(k I)) [-] of the fitted model.
    offset : float
        Angle of the spring's zero c [rad] (the joint sticks within F_c / (eta k) of it).
    initial_angle, initial_velocity : float
        Fitted state at the first sample [rad, rad/s].
    efficiency : float
        The eta assumed for the gear stage (1: none).
    half_cycles : int
        Half cycles of the fitted motion inside the record before it sticks.
    stuck_at : float
        Time the fitted motion sticks [s] (NaN if it is still moving at the end).
    residual_rms : float
        RMS of the fit residual [rad] (noise and quantisation when the model fits).
    method : str
        ``"coulomb_fit"``.
    """

    inertia: float
    damping: float
    coulomb_friction: float
    inertia_ci: float
    damping_ci: float
    coulomb_friction_ci: float
    confidence: float
    natural_frequency: float
    damping_ratio: float
    offset: float
    initial_angle: float
    initial_velocity: float
    efficiency: float
    half_cycles: int
    stuck_at: float
    residual_rms: float
    method: str = "coulomb_fit"


def ringdown_response(t: np.ndarray, inertia: float, damping: float, friction: float, stiffness: float,
                      x0: float, v0: float, offset: float = 0.0,
                      efficiency: float = 1.0) -> tuple[np.ndarray, int, float]:
    """Exact solution of the ringdown ODE at times ``t`` (from t[0] with x0 [rad], v0 [rad/s]).

    Returns
    -------
    (x, half_cycles, stuck_at) : angles [rad], rest points reached inside ``t``, time it sticks
    [s] (NaN if it does not).
    """
    x = np.empty_like(t)
    y, v, ts, end = x0 - offset, v0, float(t[0]), float(t[-1])
    sigma = damping / (2 * inertia)
    half, i0 = 0, 0
    s = _start_direction(y, v, stiffness, friction, efficiency)
    while s != 0 and ts <= end:
        g = efficiency if y * s < 0 else 1.0 / efficiency  # returning: spring drives the joint
        w2 = stiffness * g / inertia - sigma**2
        # the optimiser may probe over-damped values: a near-zero omega keeps x(t) finite there
        w = math.sqrt(w2) if w2 > 0 else 1e-9 * math.sqrt(stiffness * g / inertia)
        y_eq = -s * friction / (stiffness * g)
        a = y - y_eq
        b = (v + sigma * a) / w
        c_v, s_v = b * w - sigma * a, a * w + sigma * b  # v = e^(-sigma tau) (c_v cos - s_v sin)
        tau_v = math.atan2(c_v, s_v) % math.pi / w
        if tau_v * w < 1e-12:
            tau_v = math.pi / w

        def pos(tau: float) -> float:
            return y_eq + math.exp(-sigma * tau) * (a * math.cos(w * tau) + b * math.sin(w * tau))

        tau_end, crossing = tau_v, False
        if efficiency != 1.0 and y * s < 0 and pos(tau_v) * y < 0:
            tau_end, crossing = _zero_crossing(pos, sigma, w, c_v, s_v, tau_v, y), True
        i1 = int(np.searchsorted(t, ts + tau_end, side="left"))
        tau = t[i0:i1] - ts
        x[i0:i1] = offset + y_eq + np.exp(-sigma * tau) * (a * np.cos(w * tau) + b * np.sin(w * tau))
        e = math.exp(-sigma * tau_end)
        y = 0.0 if crossing else pos(tau_end)
        v = e * (c_v * math.cos(w * tau_end) - s_v * math.sin(w * tau_end)) if crossing else 0.0
        ts, i0 = ts + tau_end, i1
        if not crossing:
            half += ts <= end
            s = _start_direction(y, 0.0, stiffness, friction, efficiency)
    x[i0:] = offset + y
    return x, half, (ts if s == 0 and ts <= end else math.nan)


def _zero_crossing(pos, sigma: float, w: float, c_v: float, s_v: float, tau_v: float, y0: float) -> float:
    """The one root of pos in (0, tau_v) (pos(0) has the sign of y0): safeguarded Newton.

    pos is monotonic there (the velocity keeps its sign), so Newton from the middle converges in
    a few steps; a step leaving the bracket is replaced by bisection. ~10x cheaper than brentq
    called from Python, and this runs once per half cycle per model evaluation.
    """
    lo, hi, tau = 0.0, tau_v, 0.5 * tau_v
    for _ in range(50):
        f = pos(tau)
        if (f > 0) == (y0 > 0):
            lo = tau
        else:
            hi = tau
        slope = math.exp(-sigma * tau) * (c_v * math.cos(w * tau) - s_v * math.sin(w * tau))
        nxt = tau - f / slope if slope != 0 else 0.5 * (lo + hi)
        if abs(nxt - tau) <= 1e-15 + 1e-13 * tau:
            return nxt
        tau = nxt if lo < nxt < hi else 0.5 * (lo + hi)
    return tau


def _start_direction(y: float, v: float, k: float, friction: float, efficiency: float) -> int:
    """Direction of motion from (y, v); 0 if at rest and held by friction (|eta k y| <= F_c)."""
    if v != 0.0:
        return 1 if v > 0 else -1
    return (-1 if y > 0 else 1) if efficiency * k * abs(y) > friction else 0


def _starting_values(t: np.ndarray, x: np.ndarray, k: float,
                     efficiency: float) -> tuple[np.ndarray, np.ndarray]:
    """[I, B, F_c, x0, v0, c] from the extrema (see the module docstring), and the extrema's indices."""
    period = _period_in_samples(x) if np.ptp(x) > 0 else None
    if period is None:
        raise TooFewCyclesError(0, MIN_HALF_CYCLES // 2 + 1, "the trace does not oscillate")
    idx = _alternating_extrema(x, period)
    idx = idx[idx > 0]
    p2p = np.abs(np.diff(x[idx]))
    # stop where the peak-to-peak value no longer falls: stuck, or the encoder's floor
    keep = np.flatnonzero(np.diff(p2p) >= 0)
    n = int(keep[0]) + 1 if keep.size else p2p.size
    if n < MIN_HALF_CYCLES:
        raise TooFewCyclesError(max(n - 1, 0) // 2, MIN_HALF_CYCLES // 2 + 1,
                                "too few decaying half cycles (friction holds the joint, or no ringdown)")
    p2p, idx = p2p[:n], idx[: n + 1]
    # the first half cycles have the largest amplitude, so the least noisy extremum times
    half_period = float(np.median(np.diff(t[idx[: min(idx.size, 5)]])))
    r, intercept = np.polyfit(p2p[:-1], p2p[1:], 1)
    r = float(np.clip(r, 1e-3, 0.999))
    friction = max(-intercept * k / (2 * (1 + r)), 0.0)
    inertia = k * (half_period / math.pi) ** 2  # eta < 1 barely changes the half period
    decay = -math.log(r) / half_period  # the viscous part of it, after eta's share
    sigma = max(decay - math.log(1 / efficiency) / half_period, 0.1 * decay)
    c = float(np.mean(x[idx[-2:]]))
    return np.array([inertia, 2 * inertia * sigma, friction, x[0], 0.0, c]), idx


def soft_quantize(x: np.ndarray, resolution: float, width: float = QUANTIZER_WIDTH) -> np.ndarray:
    """Rounding to multiples of ``resolution`` [rad], each step smoothed over ``width`` counts.

    A differentiable stand-in for the encoder: the fit then matches the times the model
    crosses each level, which is what a quantised trace records (the exact staircase has no
    gradient, and a wide smoothing biases as much as ignoring the encoder).
    """
    y = x / resolution
    n = np.floor(y)
    return resolution * (n + expit((y - n - 0.5) / width))


def _fit(t: np.ndarray, x: np.ndarray, k: float, efficiency: float, p0: np.ndarray, lower: np.ndarray,
         scale: np.ndarray, resolution: float = 0.0):
    def residual(p: np.ndarray) -> np.ndarray:
        y = ringdown_response(t, p[0], p[1], p[2], k, p[3], p[4], p[5], efficiency)[0]
        return (soft_quantize(y, resolution) if resolution > 0 else y) - x

    try:
        sol = least_squares(residual, p0, bounds=(lower, np.inf), x_scale=scale, method="trf",
                            diff_step=1e-7, xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=400)
    except (ValueError, ZeroDivisionError, OverflowError) as exc:
        raise FitDivergedError(f"Coulomb ringdown fit failed: {exc}") from None
    if sol.status < 0 or not np.all(np.isfinite(sol.x)):
        raise FitDivergedError(f"Coulomb ringdown fit did not converge: {sol.message}")
    return sol


def _best_of_basins(t: np.ndarray, x: np.ndarray, k: float, efficiency: float, p: np.ndarray,
                    lower: np.ndarray, scale: np.ndarray, resolution: float):
    """Fit from p and from F_c +-15 %: where the last half cycle is about one count, "sticks one
    half cycle sooner" is another basin of the cost. The lowest optimum wins."""
    best = None
    for factor in (1.0, 0.85, 1.15):
        start = p.copy()
        start[2] = max(start[2] * factor, lower[2] + 1e-9 * scale[2])
        sol = _fit(t, x, k, efficiency, start, lower, scale, resolution)
        if best is None or sol.cost < best.cost:
            best = sol
    return best


def _central_jacobian(t: np.ndarray, k: float, efficiency: float, p: np.ndarray, h: np.ndarray) -> np.ndarray:
    """d x(t) / d p by central differences, steps h on the parameters' own scales."""
    cols = []
    for j in range(p.size):
        hi, lo = p.copy(), p.copy()
        hi[j] += h[j]
        lo[j] = max(lo[j] - h[j], 0.0) if j < 3 else lo[j] - h[j]  # I, B, F_c stay >= 0
        cols.append((ringdown_response(t, *hi[:3], k, *hi[3:], efficiency)[0]
                     - ringdown_response(t, *lo[:3], k, *lo[3:], efficiency)[0]) / (hi[j] - lo[j]))
    return np.column_stack(cols)


def estimate_coulomb_ringdown(t: ArrayLike, x: ArrayLike, stiffness: float, *, efficiency: float = 1.0,
                              resolution: float = 0.0, confidence: float = 0.95,
                              tail: float = 0.5) -> CoulombRingdownEstimate:
    """Identify I, B and F_c from a clamped ringdown by fitting its exact piecewise solution.

    Parameters
    ----------
    t, x : array_like
        Sample times [s], strictly increasing, and angle of the free joint [rad], from the
        release (or any later moment) on; it may end stuck.
    stiffness : float
        N*K_eq [N m/rad] seen by the free joint; must be > 0.
    efficiency : float, optional
        eta of the gear stage between the joint and the springs, in (0, 1] (catalogue value,
        known like the stiffness); 1 models no gear loss.
    resolution : float, optional
        Encoder count [rad] the trace was rounded to (2 pi / counts), 0 if none: the fit then
        models the rounding, which removes most of its bias on B and F_c.
    confidence : float, optional
        Level of the reported intervals, in (0, 1).
    tail : float, optional
        Half periods of the stuck tail kept for the intervals (and, without ``resolution``, for
        the fit): the rest is one level that says nothing more.

    Returns
    -------
    CoulombRingdownEstimate

    Raises
    ------
    ZeroStiffnessError, InvalidTraceError
        Bad stiffness or trace (as for estimate_log_decrement).
    TooFewCyclesError
        Fewer than three decaying half cycles: friction holds the joint, or no ringdown.
    FitDivergedError
        The least-squares fit did not converge to a physical optimum.
    """
    t, x = _validate(t, x, stiffness)
    if not (isinstance(efficiency, (int, float)) and 0.0 < efficiency <= 1.0):
        raise IdentificationError(f"efficiency must be in (0, 1], got {efficiency!r}")
    if not (math.isfinite(resolution) and resolution >= 0.0):
        raise IdentificationError(f"resolution must be a count in [0, inf) rad, got {resolution!r}")
    if not 0.0 < confidence < 1.0:
        raise IdentificationError(f"confidence must be in (0, 1), got {confidence!r}")
    k = float(stiffness)
    p, ext = _starting_values(t, x, k, efficiency)
    amp = max(float(np.ptp(x)), 1e-12)
    scale = np.array([p[0], max(p[1], 1e-3 * math.sqrt(k * p[0])), max(p[2], 1e-3 * k * amp), amp,
                      amp * math.sqrt(k / p[0]), amp])
    lower = np.array([p[0] * 1e-2, 0.0, 0.0, -np.inf, -np.inf, -np.inf])
    p = np.maximum(p, lower + 1e-9 * scale)
    # Output-error costs of oscillations are multimodal in the frequency: fit the first two half
    # cycles (where a 20 % frequency error shifts the phase < 1 rad), then twice as many, ...
    ends = [int(ext[m]) + 1 for m in (2, 4, 8, 16) if m < ext.size - 1] + [t.size]
    for end in ends:
        sol = _fit(t[:end], x[:end], k, efficiency, p, lower, scale)
        p = sol.x
    if resolution > 0:
        # Model the encoder: the stuck tail then sits on its own level, and the level crossings
        # (not the rounded peaks) carry the amplitudes.
        sol = _best_of_basins(t, x, k, efficiency, p, lower, scale, resolution)
        p = sol.x
    # Once stuck, the trace is one encoder level for the rest of the record: a thousand samples
    # pulling the last rest point (in a fit without the encoder) to the rounded level, up to half
    # a count off, as much as the friction band F_c / k itself. Keep a few: that it stuck.
    stuck = ringdown_response(t, *p[:3], k, *p[3:], efficiency)[2]
    if math.isfinite(stuck):
        end = int(np.searchsorted(t, stuck + tail * math.pi * math.sqrt(p[0] / k)))
        t, x = t[:end], x[:end]
    if resolution == 0:
        sol = _best_of_basins(t, x, k, efficiency, p, lower, scale, 0.0)
        p = sol.x
    if sol.status == 0:
        raise FitDivergedError(f"Coulomb ringdown fit did not converge in {sol.nfev} evaluations")
    # Precision from the continuous model on that window (quantisation counted as noise).
    fun = ringdown_response(t, *p[:3], k, *p[3:], efficiency)[0] - x
    dof = max(t.size - p.size, 1)
    s2 = float(fun @ fun) / dof
    jac = _central_jacobian(t, k, efficiency, p, 1e-6 * scale)
    try:
        cov = np.linalg.inv(jac.T @ jac) * s2
    except np.linalg.LinAlgError:
        raise FitDivergedError("Coulomb ringdown fit is singular: I, B and F_c are not separable "
                               "in this trace") from None
    half_width = float(student_t.ppf(0.5 + confidence / 2, dof)) * np.sqrt(np.maximum(np.diag(cov), 0.0))
    _, half, stuck = ringdown_response(t, p[0], p[1], p[2], k, p[3], p[4], p[5], efficiency)
    wn = math.sqrt(k / p[0])
    return CoulombRingdownEstimate(
        float(p[0]), float(p[1]), float(p[2]), float(half_width[0]), float(half_width[1]),
        float(half_width[2]), float(confidence), wn, float(p[1] / (2 * math.sqrt(k * p[0]))),
        float(p[5]), float(p[3]), float(p[4]), float(efficiency), int(half), float(stuck),
        float(math.sqrt(s2)))
