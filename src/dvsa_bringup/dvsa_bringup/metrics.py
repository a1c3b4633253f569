"""Performance numbers of a run: arrays in, numbers out (pure NumPy; no ROS, no bag, no text).

The run as a dict is :mod:`.summary`'s, its Markdown :mod:`.report`'s; power and energy are
:mod:`dvsa_sim.power`'s (the rule the no-ROS simulation shares), with this module's errors.

Conventions: times in seconds (any common origin), angles in rad, torques in N*m, velocities in
rad/s; two-column arrays are [motor, load]. Errors are response minus desired. Integrals over
sampled signals are trapezoidal unless said otherwise; "time in a state" counts each sample as held
until the next one (zero-order hold, as the plant applies torques).
"""
from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Iterator, Sequence

import numpy as np

from dvsa_sim import power as _power
from dvsa_sim.errors import InvalidSignalError

from .errors import MetricsError


@contextmanager
def _metrics_error() -> Iterator[None]:
    """dvsa_sim.power's InvalidSignalError as this module's MetricsError (same message)."""
    try:
        yield
    except InvalidSignalError as exc:
        raise MetricsError(str(exc)) from None


def _as_2d(x: Any, what: str) -> np.ndarray:
    with _metrics_error():
        return _power.as_2d(x, what)


def _check_time(t: Any, n: int, what: str) -> np.ndarray:
    tt = np.asarray(t, dtype=float).reshape(-1)
    if tt.size != n:
        raise MetricsError(f"{what}: {tt.size} times for {n} samples")
    if tt.size > 1 and np.any(np.diff(tt) < 0):
        raise MetricsError(f"{what}: times must be non-decreasing")
    return tt


# -- tracking -----------------------------------------------------------------------------------------
def align(t_a: Any, t_b: Any, tolerance: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) with |t_a[i] - t_b[j]| <= ``tolerance`` [s]; both sorted ascending.

    Each sample of ``t_a`` is paired with its nearest sample of ``t_b``; pairs further apart than
    ``tolerance`` are dropped (samples of one stream missing in the other).
    """
    a = np.asarray(t_a, dtype=float).reshape(-1)
    b = np.asarray(t_b, dtype=float).reshape(-1)
    if a.size == 0 or b.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    j = np.clip(np.searchsorted(b, a), 1, b.size - 1) if b.size > 1 else np.zeros(a.size, dtype=np.int64)
    if b.size > 1:
        j = np.where(np.abs(b[j - 1] - a) <= np.abs(b[j] - a), j - 1, j)
    keep = np.abs(b[j] - a) <= tolerance
    return np.nonzero(keep)[0].astype(np.int64), j[keep].astype(np.int64)


@dataclass(frozen=True)
class TrackingError:
    """RMS and largest absolute error per column [units of the inputs], over ``samples`` aligned samples."""

    rms: np.ndarray
    max_abs: np.ndarray
    samples: int


def tracking_error(t_response: Any, response: Any, t_desired: Any, desired: Any,
                   tolerance: float = 1e-6) -> TrackingError:
    """Response minus desired at equal stamps (within ``tolerance`` [s]): RMS and max |error| per column.

    Parameters
    ----------
    t_response, response : stamps [s] and (n, k) values of the response (e.g. joint angles [rad]).
    t_desired, desired : stamps [s] and (m, k) values of the desired signal.

    Raises
    ------
    MetricsError : shapes disagree, or no stamp is common to both.
    """
    y = _as_2d(response, "response")
    d = _as_2d(desired, "desired")
    if y.shape[1] != d.shape[1]:
        raise MetricsError(f"response has {y.shape[1]} columns, desired {d.shape[1]}")
    i, j = align(_check_time(t_response, len(y), "response"), _check_time(t_desired, len(d), "desired"), tolerance)
    if i.size == 0:
        raise MetricsError("response and desired share no stamp: nothing to compare")
    e = y[i] - d[j]
    return TrackingError(np.sqrt(np.mean(e**2, axis=0)), np.max(np.abs(e), axis=0), int(i.size))


def settling_instant(t: Any, response: Any, target: float, band: float) -> float:
    """The time [s] from which ``response`` stays within ``target`` +- ``band`` to the end.

    That is the sample after the last one outside the band (the last time the error leaves the band
    and comes back for good); ``t[0]`` if it never leaves; NaN if the last sample is outside.
    """
    y = np.asarray(response, dtype=float).reshape(-1)
    tt = _check_time(t, y.size, "settling_instant")
    if not band > 0:
        raise MetricsError(f"band must be > 0, got {band!r}")
    if y.size == 0:
        return math.nan
    outside = np.nonzero(np.abs(y - target) > band)[0]
    if outside.size == 0:
        return float(tt[0])
    last = int(outside[-1])
    return math.nan if last == y.size - 1 else float(tt[last + 1])


@dataclass(frozen=True)
class Settling:
    """Settling of one joint on its final desired value: band = fraction * |move| [rad]."""

    target: float
    move: float
    band: float
    instant: float
    from_move_start: float
    from_move_end: float


def settling(t_response: Any, response: Any, t_desired: Any, desired: Any, fraction: float = 0.02) -> Settling | None:
    """Settling of ``response`` on the last value of ``desired`` (one joint, 1-D arrays).

    The move runs from the first to the last change of ``desired``; the band is ``fraction`` of the
    move's size. ``from_move_start`` is the usual settling time; ``from_move_end`` is measured from
    the end of the reference (negative: inside the band before the reference stopped). None if
    the desired signal does not move.
    """
    d = np.asarray(desired, dtype=float).reshape(-1)
    td = _check_time(t_desired, d.size, "desired")
    if not 0 < fraction < 1:
        raise MetricsError(f"fraction must be in (0, 1), got {fraction!r}")
    if d.size < 2:
        return None
    target, move = float(d[-1]), float(d[-1] - d[0])
    tiny = 1e-12 * max(1.0, abs(target))
    changing = np.nonzero(np.abs(np.diff(d)) > tiny)[0]
    if changing.size == 0 or abs(move) <= tiny:
        return None
    start, end = float(td[changing[0]]), float(td[changing[-1] + 1])
    band = fraction * abs(move)
    instant = settling_instant(t_response, response, target, band)
    return Settling(target, move, band, instant, instant - start, instant - end)


# -- torques and power ----------------------------------------------------------------------------------
def peak_abs(values: Any) -> np.ndarray:
    """Largest |value| per column (NaN-aware; NaN for an empty or all-NaN column)."""
    v = _as_2d(values, "values")
    if v.shape[0] == 0:
        return np.full(v.shape[1], np.nan)
    with np.errstate(all="ignore"):
        out = np.nanmax(np.abs(v), axis=0) if np.any(np.isfinite(v)) else np.full(v.shape[1], np.nan)
    return np.asarray(out, dtype=float)


def held_durations(t: Any) -> np.ndarray:
    """How long each sample is held [s]: t[i+1] - t[i], and 0 for the last one (zero-order hold)."""
    tt = np.asarray(t, dtype=float).reshape(-1)
    return np.append(np.diff(tt), 0.0) if tt.size else tt


def saturation_time(t: Any, torque: Any, limit: float, eps: float = 1e-9) -> np.ndarray:
    """Time [s] per column with |torque| >= ``limit`` - ``eps`` [N*m], each sample held until the next."""
    T = _as_2d(torque, "torque")
    tt = _check_time(t, len(T), "torque")
    if not limit > 0:
        raise MetricsError(f"limit must be > 0 N*m, got {limit!r}")
    saturated = np.abs(T) >= limit - eps
    return held_durations(tt) @ saturated.astype(float)


def power(torque: Any, velocity: Any) -> np.ndarray:
    """Mechanical power per axis |T_i * omega_i| [W] (paper, Table 4), same shape as the inputs."""
    with _metrics_error():
        return _power.power(torque, velocity)


def energy(t: Any, torque: Any, velocity: Any) -> np.ndarray:
    """Energy per axis E_i = integral of |T_i * omega_i| dt [J] (trapezoid over the samples; dvsa_sim.power)."""
    with _metrics_error():
        return _power.energy(t, torque, velocity)


def mean_power(t: Any, torque: Any, velocity: Any) -> np.ndarray:
    """Time-averaged power per axis [W]: energy / duration (Table 4's "mean of the consumed power")."""
    with _metrics_error():
        return _power.mean_power(t, torque, velocity)


# -- events and timing ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Switch:
    """A change of the stiffness bits at time ``t`` [s] (the first sample with the new bits)."""

    t: float
    old: int
    new: int


def switches(t: Any, bits: Any) -> list[Switch]:
    """Every change of ``bits`` along ``t`` (e.g. ``actuator_state``): when, from what, to what."""
    b = np.asarray(bits).reshape(-1).astype(np.int64)
    tt = _check_time(t, b.size, "bits")
    idx = np.nonzero(np.diff(b))[0] + 1
    return [Switch(float(tt[i]), int(b[i - 1]), int(b[i])) for i in idx]


def percentiles(x: Any, q: Sequence[float] = (50.0, 99.0)) -> dict[str, float]:
    """``{"p50": ..., "p99": ..., "max": ..., "n": ...}`` of ``x`` (NaN when empty)."""
    v = np.asarray(x, dtype=float).reshape(-1)
    v = v[np.isfinite(v)]
    out: dict[str, float] = {f"p{qq:g}": (float(np.percentile(v, qq)) if v.size else math.nan) for qq in q}
    out["max"] = float(v.max()) if v.size else math.nan
    out["n"] = int(v.size)
    return out


def interarrival(t: Any) -> dict[str, float]:
    """Rate [Hz] and gaps between consecutive times [s]: p50, p99, max (times sorted first)."""
    tt = np.sort(np.asarray(t, dtype=float).reshape(-1))
    gaps = np.diff(tt)
    span = float(tt[-1] - tt[0]) if tt.size > 1 else 0.0
    stats = percentiles(gaps)
    return {"rate_hz": (tt.size - 1) / span if span > 0 else math.nan, "count": int(tt.size),
            "gap_p50_s": stats["p50"], "gap_p99_s": stats["p99"], "gap_max_s": stats["max"]}


def missing_steps(stamp_ns: Any, step_ns: int) -> int:
    """Steps missing from a stream stamped every ``step_ns`` [ns]: sum of (gap / step - 1) over the gaps."""
    s = np.asarray(stamp_ns, dtype=np.int64).reshape(-1)
    if s.size < 2 or step_ns <= 0:
        return 0
    return int(np.sum(np.maximum(np.rint(np.diff(np.sort(s)) / step_ns).astype(np.int64) - 1, 0)))


def answer_latency(cmd_stamp: Any, cmd_log: Any, state_stamp: Any, state_log: Any) -> np.ndarray:
    """For each command, its arrival minus that of the state it answers (NaN if none came before it).

    The state answered is the latest one with the command's stamp that arrived at or before the
    command (a state republished with the same stamp counts from its newest copy). Give all four
    in one unit and origin; integer ns stay exact (the difference is taken before the float).
    """
    cs, cl = np.asarray(cmd_stamp).reshape(-1), np.asarray(cmd_log).reshape(-1)
    ss, sl = np.asarray(state_stamp).reshape(-1), np.asarray(state_log).reshape(-1)
    if cs.size != cl.size or ss.size != sl.size:
        raise MetricsError("stamps and log times must pair up")
    out = np.full(cs.size, np.nan)
    if ss.size == 0 or cs.size == 0:
        return out
    order = np.lexsort((sl, ss))
    ss, sl = ss[order], sl[order]
    lo = np.searchsorted(ss, cs, side="left")
    hi = np.searchsorted(ss, cs, side="right")
    # Usually the newest copy arrived before the command; fall back to a search only when not.
    found = hi > lo
    last = np.where(found, hi - 1, 0)
    direct = found & (sl[last] <= cl)
    out[direct] = (cl[direct] - sl[last[direct]]).astype(float)
    for k in np.nonzero(found & ~direct)[0]:
        cand = sl[lo[k]:hi[k]]
        before = cand[cand <= cl[k]]
        if before.size:
            out[k] = float(cl[k] - before[-1])
    return out
