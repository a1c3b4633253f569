"""One chunk of a study's runs: samples start..stop-1 of one controller, as table columns.

This is what a Dask worker executes; it depends only on the Study and the sample indices, so
the same chunk gives the same rows anywhere. Batchable laws (``dvsa_control.batch``) step all
samples as arrays; any other controller ``make_controller`` knows runs through the scalar
``simulate()``, sample by sample, with the same sensors and the same figures.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from dvsa_control import batch
from dvsa_control.registry import make_controller
from dvsa_control.simulate import metrics, simulate
from dvsa_control.trajectory import CubicTrajectory
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams

from . import sampling
from .spec import MODEL_PARAMETERS, NONIDEAL_PARAMETERS, Study

METRICS = ("rms_error", "max_error", "rms_motor", "rms_load", "max_motor", "max_load", "energy", "peak_torque",
           "time_at_limit", "settling_time", "spectral_radius")
"""Columns of each run: errors [rad] (worst axis, then per axis), energy [J], peak torque [N*m],
time at the torque limit [s], settling time after the motion ends [s] (NaN: not settled),
spectral radius of the linear closed loop (NaN when the law has no linear form)."""


def trajectory(study: Study) -> CubicTrajectory:
    s = study.scenario
    # Every run starts at rest at 0: the batched path then starts a late first waypoint as simulate() does.
    return CubicTrajectory(s.times, s.positions, s.velocities).starting_from([0.0, 0.0], [0.0, 0.0])


def plan(study: Study) -> ClutchPlan:
    return ClutchPlan(study.scenario.bits, 0.0, study.scenario.schedule)


_SCHEDULES: dict[str, batch.Schedule] = {}


def _schedule(study: Study) -> batch.Schedule:
    key = study.digest()
    if key not in _SCHEDULES:  # per process: 3500 reference samples, shared by all chunks
        _SCHEDULES[key] = batch.schedule(trajectory(study), plan(study), study.scenario.duration, study.dt)
    return _SCHEDULES[key]


def models(study: Study, vals: dict[str, np.ndarray]) -> tuple[list[ActuatorParams], list[ActuatorParams]]:
    """(truth, estimate) per sample: the plant with its non-ideal values; the controller's model ratios."""
    n = len(next(iter(vals.values())))
    truth, est = [], []
    nonideal = [k for k in NONIDEAL_PARAMETERS if k in vals]
    for j in range(n):  # without non-ideal inputs every sample shares the one truth object
        t = dataclasses.replace(study.plant, **{k: float(vals[k][j]) for k in nonideal}) if nonideal else study.plant
        ratios = {f: getattr(t, f) * float(vals[k][j]) for k, f in MODEL_PARAMETERS.items() if k in vals}
        truth.append(t)
        est.append(dataclasses.replace(t, **ratios))
    return truth, est


def run_chunk(study: Study, controller: int, start: int, stop: int) -> dict[str, np.ndarray]:
    """Rows of samples ``start..stop-1`` for ``study.controllers[controller]`` (column -> array)."""
    from threadpoolctl import threadpool_limits

    # One BLAS thread: the batch is many 6x6 products; threads only contend (10 ms instead of
    # 15 us per expm seen on this 2-core host). Dask's nanny sets the same for its workers.
    with threadpool_limits(1):
        return _run_chunk(study, controller, start, stop)


def _run_chunk(study: Study, controller: int, start: int, stop: int) -> dict[str, np.ndarray]:
    spec = study.controllers[controller]
    vals = sampling.values(study, start, stop)
    truth, est = models(study, vals)
    sched = _schedule(study)
    n = stop - start
    sigma = vals.get("angle_noise", np.zeros(n))
    counts = vals.get("encoder_counts", np.zeros(n))
    noise = sampling.noise(study, start, stop, sigma, sched.steps)
    nonideal = any(k in vals for k in NONIDEAL_PARAMETERS)
    if not nonideal and batch.batchable(spec.kind, spec.options, study.plant):
        meas = batch.Measurement(counts if np.any(counts > 0) else None, noise)
        r = batch.simulate_batch(spec.kind, truth, est, sched, spec.options, meas, study.settle_band)
        path = "batch"
    else:
        r = _scalar(study, spec, truth, est, counts, noise)
        path = "scalar"
    rows: dict[str, np.ndarray] = {
        "controller": np.array([spec.name] * n), "kind": np.array([spec.kind] * n),
        "sample": np.arange(start, stop), "path": np.array([path] * n)}
    rows.update({k: v.astype(float) for k, v in vals.items()})
    rows.update(figures(r, sched, study))
    return rows


def figures(r: batch.BatchResult, sched: batch.Schedule, study: Study) -> dict[str, np.ndarray]:
    """The metric columns of a batch result, plus the stable and success flags."""
    last = r.last_outside
    settle = np.maximum(0.0, (last + 1) * sched.dt - sched.motion_end)
    settle = np.where(last >= sched.steps, np.nan, settle)
    stable = ~r.diverged & ~(r.spectral_radius >= 1.0)  # NaN radius: judged by the run alone
    worst = r.max_error.max(axis=0)
    out = {"rms_error": r.rms_error.max(axis=0), "max_error": worst, "rms_motor": r.rms_error[0],
           "rms_load": r.rms_error[1], "max_motor": r.max_error[0], "max_load": r.max_error[1],
           "energy": r.energy.sum(axis=0), "peak_torque": r.peak_torque, "time_at_limit": r.time_at_limit,
           "settling_time": settle, "spectral_radius": r.spectral_radius}
    out = {k: np.where(np.isfinite(v) | np.isnan(v), v, np.nan) for k, v in out.items()}
    out["stable"] = stable
    out["success"] = stable & (worst <= study.max_error)
    return out


def _scalar(study: Study, spec, truth, est, counts, noise) -> batch.BatchResult:
    """The scalar path, sample by sample, reduced to the figures the batched path gives."""
    sched = _schedule(study)
    traj, pl, dt = trajectory(study), plan(study), study.dt
    cols: dict[str, list] = {k: [] for k in ("rms", "max", "energy", "peak", "limit", "last", "div")}
    for j, (t, e) in enumerate(zip(truth, est)):
        ctrl = make_controller(spec.kind, e, dt, **spec.options)
        ctrl = batch.MeasuredController(ctrl, dt, int(counts[j]), None if noise is None else noise[:, :, j])
        with np.errstate(all="ignore"):
            res = simulate(ctrl, traj, pl, study.scenario.duration, t, dt)
        err = np.abs(res.error)
        u = res.u[:-1]
        limit = min(t.torque_limit, e.torque_limit)
        outside = np.flatnonzero(err.max(axis=1) > study.settle_band)
        cols["rms"].append(np.sqrt(np.mean(res.error**2, axis=0)))
        cols["max"].append(err.max(axis=0))
        cols["energy"].append(metrics(res).energy)  # dvsa_sim.power's rule, as the batched path
        cols["peak"].append(np.abs(u).max())
        cols["limit"].append(np.count_nonzero(np.abs(u).max(axis=1) >= limit) * dt)
        cols["last"].append(outside[-1] if outside.size else -1)
        cols["div"].append(not np.all(np.isfinite(res.q)) or err.max() > batch.DIVERGED_ERROR)
    n = len(truth)
    return batch.BatchResult(np.array(cols["rms"]).T, np.array(cols["max"]).T, np.array(cols["energy"]).T,
                             np.array(cols["peak"]), np.array(cols["limit"]), np.array(cols["last"]),
                             np.array(cols["div"]), np.full(n, np.nan))
