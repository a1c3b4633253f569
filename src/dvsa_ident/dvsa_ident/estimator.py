"""Ringdown identification of a clamped DVSA side (paper Section 3, eqs. 9-15); no ROS.

With one joint clamped the other obeys ``I x'' + B x' + k x = 0`` (eq. 9), ``k = N*K_eq`` known.
Its ringdown ``x = c + A exp(-sigma t) cos(omega_d t + phi)`` gives tau_d and the logarithmic
decrement, hence zeta, omega_n, ``I = k / omega_n**2`` and ``B = 2 zeta omega_n I`` (eqs. 10-15).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.fft import next_fast_len
from scipy.optimize import least_squares
from scipy.signal import find_peaks

from .errors import IdentificationError, InvalidTraceError, TooFewCyclesError, ZeroStiffnessError

MIN_SAMPLES = 16  # a local fit needs a few samples either side of each extremum
_MAX_ITER = 30  # local fit <-> regression; noise-free traces converge in ~10


@dataclass(frozen=True)
class RingdownEstimate:
    """Parameters identified from one ringdown.

    Attributes
    ----------
    damped_period, damped_frequency : float
        tau_d [s] and omega_d = 2 pi / tau_d [rad/s].
    natural_frequency : float
        omega_n = omega_d / sqrt(1 - zeta**2) [rad/s].
    log_decrement, damping_ratio : float
        delta per full cycle (eq. 10) and zeta = delta / sqrt(delta**2 + (2 pi)**2) (eq. 11) [-].
    inertia, damping : float
        I = N K_eq / omega_n**2 [kg m^2] and B = 2 zeta omega_n I [N m s/rad] (eqs. 12-15).
    cycles : int
        Number of complete cycles the estimate is based on.
    offset : float
        Equilibrium angle c the trace oscillates about [rad].
    method : str
        ``"log_decrement"`` or ``"sine_fit"``.
    """

    damped_period: float
    damped_frequency: float
    natural_frequency: float
    log_decrement: float
    damping_ratio: float
    inertia: float
    damping: float
    cycles: int
    offset: float
    method: str


def _validate(t: ArrayLike, x: ArrayLike, stiffness: float) -> tuple[np.ndarray, np.ndarray]:
    if not (math.isfinite(stiffness) and stiffness > 0):
        raise ZeroStiffnessError(stiffness)
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    if t.ndim != 1 or x.ndim != 1:
        raise InvalidTraceError(f"t and x must be 1-D, got shapes {t.shape} and {x.shape}")
    if t.size != x.size:
        raise InvalidTraceError(f"t and x differ in length: {t.size} != {x.size}")
    if t.size < MIN_SAMPLES:
        raise InvalidTraceError(f"trace has {t.size} samples, need at least {MIN_SAMPLES}")
    for name, v in (("t", t), ("x", x)):
        if not np.all(np.isfinite(v)):
            raise InvalidTraceError(f"{name} contains NaN or inf (first at index "
                                    f"{int(np.argmin(np.isfinite(v)))})")
    if np.any(np.diff(t) <= 0):
        raise InvalidTraceError("times are not strictly increasing at index "
                                f"{int(np.argmax(np.diff(t) <= 0)) + 1}")
    return t, x


def _estimate(sigma: float, omega_d: float, stiffness: float, cycles: int, offset: float,
              method: str) -> RingdownEstimate:
    tau_d = 2.0 * math.pi / omega_d
    delta = sigma * tau_d
    zeta = delta / math.sqrt(delta**2 + (2.0 * math.pi) ** 2)
    omega_n = omega_d / math.sqrt(1.0 - zeta**2)
    inertia = stiffness / omega_n**2
    return RingdownEstimate(tau_d, omega_d, omega_n, delta, zeta, inertia,
                            2.0 * zeta * omega_n * inertia, cycles, offset, method)


def _period_in_samples(x: np.ndarray) -> float | None:
    """Dominant period from the zero-padded spectrum: only a starting point for peak picking."""
    pad = next_fast_len(8 * x.size)  # 8x zero padding: bins fine enough to seed the windows
    spec = np.abs(np.fft.rfft(x - x.mean(), pad))
    lo = int(np.ceil(2 * pad / x.size))  # skip < 2 cycles per record: leakage of the mean
    if spec.size <= lo + 1 or not np.any(spec[lo:] > 0):
        return None
    return pad / (lo + int(np.argmax(spec[lo:])))


def _alternating_extrema(x: np.ndarray, period: float) -> np.ndarray:
    dist = max(1, int(0.6 * period))  # one maximum (minimum) per cycle, so noise wiggles lose
    ext = sorted([(int(i), 1) for i in find_peaks(x, distance=dist)[0]]
                 + [(int(i), -1) for i in find_peaks(-x, distance=dist)[0]])
    out: list[tuple[int, int]] = []
    for i, s in ext:
        if out and out[-1][1] == s:  # two maxima in a row: keep the higher one
            if s * x[i] > s * x[out[-1][0]]:
                out[-1] = (i, s)
        else:
            out.append((i, s))
    return np.array([i for i, _ in out], dtype=int)


def _regress(tk: np.ndarray, vk: np.ndarray) -> tuple[float, float, float]:
    """sigma, omega_d and offset c from alternating extrema (t_k, v_k).

    Exact extrema are spaced by pi/omega_d, and the peak-to-trough amplitude
    |v_k - v_{k+1}| decays as exp(-sigma t_k) whatever the offset, so both are straight
    lines; a regression over all extrema generalises eq. 10's first/last ratio.
    """
    k = np.arange(tk.size)
    rel = tk - tk[0]
    p2t = np.maximum(np.abs(np.diff(vk)), np.finfo(float).tiny)
    # weights amplitude**2: under additive noise the variance of both an extremum's time and
    # of log(p2t) goes as 1/amplitude**2, so extrema in the noise floor hardly count
    amp = np.r_[p2t[0], (p2t[:-1] + p2t[1:]) / 2, p2t[-1]]
    omega = math.pi / np.polyfit(k, rel, 1, w=amp)[0]
    sigma = -np.polyfit(rel[:-1], np.log(p2t), 1, w=p2t)[0]
    s = np.sign(vk[0] - vk[1]) * (-1.0) ** k
    m = np.column_stack([np.ones(tk.size), s * np.exp(-sigma * rel)])
    c = np.linalg.lstsq(m, vk, rcond=None)[0][0]
    return float(sigma), float(omega), float(c)


def _refine(t: np.ndarray, x: np.ndarray, idx: np.ndarray, h: int, sigma: float, omega: float,
            c: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-sample extremum (time, value) and fit rms from a local damped-cosine fit.

    Around each extremum x - c = exp(-sigma tau) (a cos omega tau + b sin omega tau), linear in
    (a, b) once sigma and omega are known; with the true sigma, omega, c the model is exact, so
    iterating this with `_regress` converges to the exact extrema (a parabola is biased).
    """
    j = idx[:, None] + np.arange(-h, h + 1)
    tau = t[j] - t[idx][:, None]
    y = x[j] - c
    e = np.exp(-sigma * tau)
    cw, sw = e * np.cos(omega * tau), e * np.sin(omega * tau)
    g = np.stack([cw, sw], axis=2)  # one 2-column least-squares problem per window
    gt = g.transpose(0, 2, 1)
    a, b = np.linalg.solve(gt @ g, gt @ y[:, :, None])[:, :, 0].T
    psi, beta = np.arctan2(b, a), math.atan2(sigma, omega)
    n = np.round((beta - psi) / math.pi)  # the stationary point nearest the window centre
    tau_star = (psi - beta + n * math.pi) / omega
    v = c + (-1.0) ** n * np.hypot(a, b) * np.exp(-sigma * tau_star) * math.cos(beta)
    rms = np.sqrt(((y - a[:, None] * cw - b[:, None] * sw) ** 2).sum(1) / (2 * h - 1))
    return t[idx] + tau_star, v, rms


def _converge(t: np.ndarray, x: np.ndarray, idx: np.ndarray, h: int,
              start: tuple[float, float, float]) -> tuple:
    """Alternate `_refine` and `_regress` to a fixed point: (sigma, omega, c, v_k, rms_k)."""
    sigma, omega, c = start
    for _ in range(_MAX_ITER):
        tk, vk, rms = _refine(t, x, idx, h, sigma, omega, c)
        new = _regress(tk, vk)
        step = max(abs(new[0] - sigma) / max(abs(new[0]), 1e-300), abs(new[1] / omega - 1))
        sigma, omega, c = new
        if step < 1e-13:
            break
    return sigma, omega, c, vk, rms


def estimate_log_decrement(t: ArrayLike, x: ArrayLike, stiffness: float, *, min_cycles: int = 3,
                           window: float = 0.5, floor_snr: float = 5.0) -> RingdownEstimate:
    """Identify I and B from a free ringdown by the logarithmic decrement (eqs. 10-15).

    Parameters
    ----------
    t, x : array_like
        Sample times [s], strictly increasing, and angle of the free joint [rad], oscillating
        about an unknown constant offset (window widths assume roughly uniform sampling).
    stiffness : float
        N*K_eq [N m/rad], the spring stiffness seen by the free joint; must be > 0.
    min_cycles : int, optional
        Fewest complete cycles (above the noise floor) accepted.
    window : float, optional
        Width of the local fit around each extremum, as a fraction of the period.
    floor_snr : float, optional
        Extrema closer to the offset than ``floor_snr`` times the local-fit noise rms are
        not used, nor any after them: their amplitude is noise or quantisation.

    Returns
    -------
    RingdownEstimate
        ``method="log_decrement"``; ``cycles`` counts the complete cycles used.

    Raises
    ------
    ZeroStiffnessError, InvalidTraceError, TooFewCyclesError
    """
    t, x = _validate(t, x, stiffness)
    period = _period_in_samples(x) if np.ptp(x) > 0 else None
    if period is None:
        raise TooFewCyclesError(0, min_cycles, "the trace does not oscillate")
    h = max(2, int(round(window * period / 2)))
    idx = _alternating_extrema(x, period)
    idx = idx[(idx >= h) & (idx < x.size - h)]
    if idx.size >= 2:  # the ringdown ends where spacing or amplitude stop making sense
        gap = np.diff(idx) / (period / 2)
        p2t = np.abs(np.diff(x[idx]))
        bad = np.flatnonzero((gap < 0.5) | (gap > 1.5) | (p2t <= 1e-9 * p2t[0]))
        idx = idx[: bad[0] + 1] if bad.size else idx

    def check(n: int, why: str) -> None:
        if (n - 1) // 2 < max(min_cycles, 1):
            raise TooFewCyclesError(max((n - 1) // 2, 0), min_cycles, why)

    check(idx.size, "too short, too strongly damped or not a ringdown")
    sigma, omega, c, vk, rms = _converge(t, x, idx, h, _regress(t[idx], x[idx]))
    # the fit rms near the largest extrema measures the noise (and quantisation) level
    amp = np.abs(vk - c)
    floor = max(floor_snr * float(np.median(rms[:4])), 1e-9 * amp[0])
    low = np.flatnonzero(amp < floor)
    if low.size:
        idx = idx[: low[0]]
        check(idx.size, f"the amplitude reaches the noise floor {floor:.3g} rad")
        sigma, omega, c, _, _ = _converge(t, x, idx, h, (sigma, omega, c))
    return _estimate(sigma, omega, float(stiffness), (idx.size - 1) // 2, c, "log_decrement")


def estimate_sine_fit(t: ArrayLike, x: ArrayLike, stiffness: float, *,
                      initial: RingdownEstimate | None = None) -> RingdownEstimate:
    """Identify I and B by a least-squares fit of a damped cosine to the whole ringdown.

    Fits ``x(t) = c + exp(-sigma t) (a cos omega_d t + b sin omega_d t)`` and maps sigma and
    omega_d to zeta, omega_n, I and B as eqs. 11-15 do.

    Parameters
    ----------
    t, x : array_like
        Sample times [s], strictly increasing, and angle of the free joint [rad].
    stiffness : float
        N*K_eq [N m/rad]; must be > 0.
    initial : RingdownEstimate, optional
        Starting point; by default `estimate_log_decrement` of the same trace.

    Returns
    -------
    RingdownEstimate
        ``method="sine_fit"``; ``cycles`` counts the complete cycles whose fitted envelope
        stays above ten times the residual rms.

    Raises
    ------
    ZeroStiffnessError, InvalidTraceError, TooFewCyclesError, IdentificationError
    """
    t, x = _validate(t, x, stiffness)
    if initial is None:
        initial = estimate_log_decrement(t, x, stiffness)
    tau = t - t[0]  # keeps exp(-sigma t) and omega t well scaled
    sigma0, omega0 = initial.damping_ratio * initial.natural_frequency, initial.damped_frequency
    e = np.exp(-sigma0 * tau)
    # amplitude and phase are linear given (sigma, omega): start the nonlinear fit on them
    m = np.column_stack([np.ones_like(tau), e * np.cos(omega0 * tau), e * np.sin(omega0 * tau)])
    c0, a0, b0 = np.linalg.lstsq(m, x, rcond=None)[0]

    def parts(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ex = np.exp(-p[3] * tau)
        return ex * np.cos(p[4] * tau), ex * np.sin(p[4] * tau)

    def residual(p: np.ndarray) -> np.ndarray:
        cw, sw = parts(p)
        return p[0] + p[1] * cw + p[2] * sw - x

    def jacobian(p: np.ndarray) -> np.ndarray:
        cw, sw = parts(p)
        osc = p[1] * cw + p[2] * sw
        return np.column_stack([np.ones_like(tau), cw, sw, -tau * osc,
                                tau * (p[2] * cw - p[1] * sw)])

    sol = least_squares(residual, [c0, a0, b0, sigma0, omega0], jac=jacobian, method="lm",
                        xtol=1e-14, ftol=1e-14, gtol=1e-14)
    if not sol.success or not np.all(np.isfinite(sol.x)) or sol.x[4] <= 0:
        raise IdentificationError(f"sine fit did not converge: {sol.message}")
    c, a, b, sigma, omega = (float(v) for v in sol.x)
    # count the cycles whose envelope stays above 10x the residual rms, within the record
    ratio = math.hypot(a, b) / (10 * float(np.sqrt(np.mean(sol.fun**2))) + 1e-300)
    span = min(tau[-1], math.log(max(ratio, 1.0)) / sigma) if sigma > 0 else tau[-1]
    return _estimate(sigma, omega, float(stiffness), int(span * omega / (2 * math.pi)), c,
                     "sine_fit")
