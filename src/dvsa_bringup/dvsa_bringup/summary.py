"""A recorded run's metrics as one JSON-ready dict (``metrics.json``): :func:`summarize`.

Each entry is a :mod:`.metrics` number of the :class:`~dvsa_bringup.bag.Run`'s arrays; None stands
for "not available" (NaN, inf, a topic not recorded). Units are in the key names.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from dvsa_sim import model
from dvsa_sim import power as _power
from dvsa_sim.config import load_actuator_params
from dvsa_sim.model import JOINTS as AXES
from dvsa_sim.model import ActuatorParams

from . import trust
from .bag import Run
from .errors import MetricsError
from .metrics import (answer_latency, energy, interarrival, missing_steps, peak_abs, percentiles,
                      saturation_time, settling, switches, tracking_error)

TORQUES = ("T_in", "T_ext")  # the inputs acting on AXES, in that order (paper eq. 1)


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


def move_window(t: np.ndarray, desired: np.ndarray) -> float:
    """Duration of the reference's move [s]: from its first sample to the last one that changes."""
    if len(t) < 2:
        return math.nan
    moving = np.flatnonzero(np.any(np.diff(desired, axis=0) != 0, axis=1))
    return float(t[moving[-1] + 1] - t[0]) if moving.size else math.nan


def released_energy(act: Any, params: ActuatorParams) -> list[dict[str, Any]]:
    """Energy stored in the springs that disengage at each switch [J], from the last state before it.

    Spring n of a disengaging clutch holds ``0.5 N k_n (d - phi_n)^2`` (d the deflection, phi_n its
    rest deflection, eq. 3); the model drops it at the switch.
    """
    out = []
    bits = np.asarray(act.bits, dtype=int)
    for i in np.flatnonzero(np.diff(bits) != 0):
        old, new = int(bits[i]), int(bits[i + 1])
        gone = [a and not b for a, b in zip(model.engaged(old), model.engaged(new))]
        k = model.spring_stiffnesses(old, params.k0)
        stretch = float(act.deflection[i]) - np.asarray(act.engage_deflection[i], dtype=float)
        e = 0.5 * params.gear_ratio * float(np.sum(np.where(gone, k * stretch ** 2, 0.0)))
        out.append({"t_s": float(act.t[i + 1]), "from": old, "to": new, "released_J": e})
    return out


def summarize(run: Run, torque_limit: float = 35.0, band_fraction: float = 0.02,
              saturation_eps: float = 1e-6, params: ActuatorParams | None = None) -> dict[str, Any]:
    """Every metric of a :class:`~dvsa_bringup.bag.Run` as a JSON-ready dict (None for "not available").

    Parameters
    ----------
    run : the recorded run.
    torque_limit : saturation of T_in and T_ext [N*m] (35 in the paper).
    band_fraction : settling band as a fraction of each joint's move (0.02: 2 %).
    saturation_eps : a torque counts as saturated when |T| >= limit - eps [N*m].
    params : the springs (N, K0) for the energy released at a disengagement; config/dvsa.yaml's if None.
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
        # Table 4 averages over the trajectory (3 s), not the recorded run (3.5 s): dvsa_sim.power's window.
        window = move_window(des.t, des.position) if len(des) else math.nan
        e = energy(js.t, T, w)
        p = _power.mean_power(js.t, T, w, window if math.isfinite(window) else None)
        wk = _power.signed_work(js.t, T, w)
        out["power"] = {axis: {"mean_power_W": p[k], "energy_J": e[k], "signed_work_J": wk[k]}
                        for k, axis in enumerate(AXES)}
        out["power"]["total"] = {"mean_power_W": float(np.sum(p)), "energy_J": float(np.sum(e)),
                                 "signed_work_J": float(np.sum(wk))}
        out["power"]["window_s"] = window if math.isfinite(window) else float(js.t[-1] - js.t[0])
    # Stiffness
    if len(act):
        out["stiffness"] = {
            "initial_bits": int(act.bits[0]), "final_bits": int(act.bits[-1]),
            "switches": [{"t_s": s.t, "from": s.old, "to": s.new} for s in switches(act.t, act.bits)],
            "watchdog_tripped_fraction": float(np.mean(act.watchdog_tripped)),
            "late_steps": int(act.late_steps[-1]), "skipped_steps": int(act.skipped_steps[-1]),
            "rejected_commands": int(act.rejected_commands[-1]),
            "released": released_energy(act, params or load_actuator_params()),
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
    if len(act):  # the verdict the supervisor gives live, on the counts of this span
        out["trust"] = trust.verdict(trust.counts_from_series(act.watchdog_tripped, act.late_steps, act.skipped_steps,
                                                              act.step)).as_dict()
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
