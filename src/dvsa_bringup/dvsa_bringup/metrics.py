"""Performance numbers of a run: arrays in, numbers out (pure NumPy; no ROS).

Conventions: times in seconds (any common origin), angles in rad, torques in N*m, velocities in
rad/s; two-column arrays are [motor, load]. Errors are response minus desired. Integrals over
sampled signals are trapezoidal unless said otherwise; "time in a state" counts each sample as held
until the next one (zero-order hold, as the plant applies torques).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from .errors import MetricsError

if TYPE_CHECKING:
    from .bag import Run

AXES = ("motor", "load")
TORQUES = ("T_in", "T_ext")


def _as_2d(x: Any, what: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise MetricsError(f"{what} must be 1-D or (n, k), got shape {arr.shape}")
    return arr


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
    T, w = _as_2d(torque, "torque"), _as_2d(velocity, "velocity")
    if T.shape != w.shape:
        raise MetricsError(f"torque {T.shape} and velocity {w.shape} must have the same shape")
    return np.abs(T * w)


def energy(t: Any, torque: Any, velocity: Any) -> np.ndarray:
    """Energy per axis E_i = integral of |T_i * omega_i| dt [J] (trapezoid over the samples)."""
    p = power(torque, velocity)
    tt = _check_time(t, len(p), "energy")
    if tt.size < 2:
        return np.zeros(p.shape[1])
    return np.trapezoid(p, tt, axis=0)


def mean_power(t: Any, torque: Any, velocity: Any) -> np.ndarray:
    """Time-averaged power per axis [W]: energy / duration (Table 4's "mean of the consumed power")."""
    tt = np.asarray(t, dtype=float).reshape(-1)
    span = float(tt[-1] - tt[0]) if tt.size > 1 else 0.0
    e = energy(t, torque, velocity)
    return e / span if span > 0 else np.full(e.shape, np.nan)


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


# -- the run as a dictionary -------------------------------------------------------------------------
def _clean(obj: Any) -> Any:
    """JSON-ready: numpy scalars/arrays to Python, NaN and inf to None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _per_axis(values: np.ndarray, names: Sequence[str] = AXES) -> dict[str, float]:
    return {n: float(v) for n, v in zip(names, np.asarray(values, dtype=float).reshape(-1))}


def summarize(run: "Run", torque_limit: float = 35.0, band_fraction: float = 0.02,
              saturation_eps: float = 1e-6) -> dict[str, Any]:
    """Every metric of a :class:`~dvsa_bringup.bag.Run` as a JSON-ready dict (None for "not available").

    Parameters
    ----------
    run : the recorded run.
    torque_limit : saturation of T_in and T_ext [N*m] (35 in the paper).
    band_fraction : settling band as a fraction of each joint's move (0.02: 2 %).
    saturation_eps : a torque counts as saturated when |T| >= limit - eps [N*m].
    """
    js, cmd, des, act = run.joint_states, run.torque_command, run.desired, run.actuator_state
    out: dict[str, Any] = {
        "bag": {"path": str(run.path), "storage": run.storage, "truncated": run.truncated,
                "truncation_reasons": list(run.truncation_reasons), "counts": run.counts,
                "duplicates_dropped": run.duplicates, "duration_s": run.duration, "t0_ns": run.t0_ns,
                "log_range_ns": {k: list(v) for k, v in run.log_range.items()},
                "recorder": run.custom_data},
        "torque_limit_Nm": torque_limit, "band_fraction": band_fraction,
    }
    # Tracking and settling
    tracking: dict[str, Any] = {}
    if len(js) and len(des):
        try:
            te = tracking_error(js.t, js.position, des.t, des.position)
            for k, axis in enumerate(AXES):
                tracking[axis] = {"rms_error_rad": te.rms[k], "max_error_rad": te.max_abs[k],
                                  "rms_error_deg": math.degrees(te.rms[k]), "max_error_deg": math.degrees(te.max_abs[k])}
            tracking["samples"] = te.samples
        except MetricsError as exc:
            tracking["error"] = str(exc)
        for k, axis in enumerate(AXES):
            s = settling(js.t, js.position[:, k], des.t, des.position[:, k], band_fraction)
            tracking.setdefault(axis, {})["settling"] = None if s is None else {
                "target_rad": s.target, "move_rad": s.move, "band_rad": s.band,
                "settling_time_s": s.from_move_start, "after_reference_end_s": s.from_move_end}
    out["tracking"] = tracking
    # Torques, power, energy (applied torques from joint_states.effort)
    if len(js):
        out["torque"] = {
            "applied_peak_Nm": _per_axis(peak_abs(js.effort), TORQUES),
            "applied_saturated_s": _per_axis(saturation_time(js.t, np.nan_to_num(js.effort), torque_limit,
                                                             saturation_eps), TORQUES),
            "commanded_peak_Nm": _per_axis(peak_abs(cmd.effort), TORQUES) if len(cmd) else None,
        }
        T, w = np.nan_to_num(js.effort), np.nan_to_num(js.velocity)
        e, p = energy(js.t, T, w), mean_power(js.t, T, w)
        out["power"] = {axis: {"mean_power_W": p[k], "energy_J": e[k]} for k, axis in enumerate(AXES)}
        out["power"]["total"] = {"mean_power_W": float(np.sum(p)), "energy_J": float(np.sum(e))}
    # Stiffness
    if len(act):
        out["stiffness"] = {
            "initial_bits": int(act.bits[0]), "final_bits": int(act.bits[-1]),
            "switches": [{"t_s": s.t, "from": s.old, "to": s.new} for s in switches(act.t, act.bits)],
            "watchdog_tripped_fraction": float(np.mean(act.watchdog_tripped)),
            "late_steps": int(act.late_steps[-1]), "skipped_steps": int(act.skipped_steps[-1]),
            "rejected_commands": int(act.rejected_commands[-1]),
        }
    # Timing: rate and gaps from arrivals (log) and from stamps; command latency
    timing: dict[str, Any] = {}
    if run.raw_joint_states[1].size:
        log_s = (run.raw_joint_states[1] - run.raw_joint_states[1].min()) * 1e-9
        stamp_s = js.t
        step_ns = int(np.median(np.diff(js.stamp_ns))) if len(js) > 1 else 0
        timing["joint_states"] = {"log": _ms(interarrival(log_s)), "stamp": _ms(interarrival(stamp_s)),
                                  "step_ms": step_ns * 1e-6, "missing_steps": missing_steps(js.stamp_ns, step_ns)}
        if len(act):
            timing["joint_states"]["plant_skipped_steps"] = int(act.skipped_steps[-1] - act.skipped_steps[0])
    if len(cmd):
        from_stamp = (cmd.log_ns - cmd.stamp_ns) * 1e-9
        # Stamps on the wall clock (realtime mode) make log - stamp a latency; sim time (lockstep) does not.
        wall = bool(np.all(np.abs(from_stamp) < 60.0))
        from_arrival = answer_latency(cmd.stamp_ns, cmd.log_ns, *run.raw_joint_states) * 1e-9
        timing["command_latency"] = {
            "from_state_stamp": _ms(percentiles(from_stamp)) if wall else None,
            "from_state_arrival": _ms(percentiles(from_arrival)),
            "unanswered": int(np.sum(np.isnan(from_arrival))),
        }
    out["timing"] = timing
    out["identification"] = list(run.identification)
    return _clean(out)


def _ms(stats: dict[str, float]) -> dict[str, float]:
    """Seconds to milliseconds for the keys that hold times (renamed ``*_ms``; p50/p99/max too)."""
    out: dict[str, float] = {}
    for k, v in stats.items():
        if k.endswith("_s"):
            out[k[:-2] + "_ms"] = v * 1e3
        elif k in ("max",) or k.startswith("p"):
            out[k + "_ms"] = v * 1e3
        else:
            out[k] = v
    return out


# -- Markdown -----------------------------------------------------------------------------------------
def _f(x: Any, digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}g}" if abs(x) < 1e4 else f"{x:.0f}"
    return str(x)


def to_markdown(summary: dict[str, Any], title: str = "Run metrics") -> str:
    """The summary as Markdown: a per-axis table like the paper's Table 4, then timing and events."""
    lines = [f"## {title}", ""]
    b = summary.get("bag", {})
    if b.get("truncated"):
        lines += [f"**Bag truncated** (recorder did not close it): {'; '.join(b.get('truncation_reasons', []))}", ""]
    lines += [f"Bag `{b.get('path')}` ({b.get('storage')}), {_f(b.get('duration_s'))} s of joint states.", ""]
    tr, po, tq = summary.get("tracking", {}), summary.get("power", {}), summary.get("torque", {})

    def err(name: str, key: str) -> str:
        return _f((tr.get(name) or {}).get(key))

    def settle(name: str, key: str) -> str:
        s = (tr.get(name) or {}).get("settling")
        return _f(s.get(key)) if s else "–"

    rows = [
        ("RMS tracking error [deg]", err("motor", "rms_error_deg"), err("load", "rms_error_deg"), ""),
        ("max tracking error [deg]", err("motor", "max_error_deg"), err("load", "max_error_deg"), ""),
        (f"settling time, {100 * summary.get('band_fraction', 0.02):g} % band [s]", settle("motor", "settling_time_s"),
         settle("load", "settling_time_s"), ""),
        ("peak applied torque [N·m]", _f((tq.get("applied_peak_Nm") or {}).get("T_in")),
         _f((tq.get("applied_peak_Nm") or {}).get("T_ext")), ""),
        (f"time at the {_f(summary.get('torque_limit_Nm'))} N·m limit [s]", _f((tq.get("applied_saturated_s") or {}).get("T_in")),
         _f((tq.get("applied_saturated_s") or {}).get("T_ext")), ""),
        ("mean power [W]", _f((po.get("motor") or {}).get("mean_power_W")), _f((po.get("load") or {}).get("mean_power_W")),
         _f((po.get("total") or {}).get("mean_power_W"))),
        ("energy [J]", _f((po.get("motor") or {}).get("energy_J")), _f((po.get("load") or {}).get("energy_J")),
         _f((po.get("total") or {}).get("energy_J"))),
    ]
    lines += ["| quantity | θm (motor) | θL (load) | 2 DOF |", "|---|---|---|---|"]
    lines += [f"| {a} | {m} | {l_} | {t} |" for a, m, l_, t in rows]
    tm = summary.get("timing", {})
    if tm:
        lines += ["", "| timing | p50 [ms] | p99 [ms] | max [ms] | other |", "|---|---|---|---|---|"]
        j = tm.get("joint_states")
        if j:
            for src in ("log", "stamp"):
                s = j[src]
                lines.append(f"| joint_states gaps ({'arrival' if src == 'log' else 'stamp'}) | {_f(s['gap_p50_ms'])} | "
                             f"{_f(s['gap_p99_ms'])} | {_f(s['gap_max_ms'])} | {_f(s['rate_hz'], 5)} Hz, {s['count']} msgs |")
            lines.append(f"| joint_states missing steps | | | | {j['missing_steps']} |")
        lat = tm.get("command_latency")
        if lat:
            for key, label in (("from_state_stamp", "command latency (from state stamp)"),
                               ("from_state_arrival", "command latency (from state arrival)")):
                s = lat.get(key)
                if s:
                    lines.append(f"| {label} | {_f(s['p50_ms'])} | {_f(s['p99_ms'])} | {_f(s['max_ms'])} | n = {s['n']} |")
    st = summary.get("stiffness")
    if st:
        sw = ", ".join(f"{s['from']}→{s['to']} at {s['t_s']:.3f} s" for s in st["switches"]) or "none"
        lines += ["", f"Stiffness bits {st['initial_bits']} → {st['final_bits']}; switches: {sw}. "
                      f"Watchdog tripped {100 * st['watchdog_tripped_fraction']:.1f} % of steps; "
                      f"late {st['late_steps']}, skipped {st['skipped_steps']} steps."]
    return "\n".join(lines) + "\n"
