"""One chunk of a study's runs: samples start..stop-1 of one controller, as table columns.

This is what a Dask worker executes; it depends only on the Study and the sample indices, so
the same chunk gives the same rows anywhere. Batchable laws (``dvsa_control.batch``) step all
samples as arrays; any other controller ``make_controller`` knows runs through the scalar
``simulate()``, sample by sample, with the same sensors and the same figures.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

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


@dataclass(frozen=True)
class Inputs:
    """What samples ``start..stop-1`` run with: the sampled values, the (truth, estimate) models,
    encoder counts (0: exact) and angle noise (steps+1, 2, S) [rad] or None, and which path."""

    vals: dict[str, np.ndarray]
    truth: list[ActuatorParams]
    est: list[ActuatorParams]
    counts: np.ndarray
    noise: np.ndarray | None
    batched: bool

    def measurement(self) -> batch.Measurement:
        return batch.Measurement(self.counts if np.any(self.counts > 0) else None, self.noise)


def inputs(study: Study, controller: int, start: int, stop: int) -> Inputs:
    spec = study.controllers[controller]
    vals = sampling.values(study, start, stop)
    truth, est = models(study, vals)
    n = stop - start
    sigma = vals.get("angle_noise", np.zeros(n))
    counts = vals.get("encoder_counts", np.zeros(n))
    noise = sampling.noise(study, start, stop, sigma, _schedule(study).steps)
    nonideal = any(k in vals for k in NONIDEAL_PARAMETERS)
    batched = not nonideal and batch.batchable(spec.kind, spec.options, study.plant)
    return Inputs(vals, truth, est, counts, noise, batched)


def _run_chunk(study: Study, controller: int, start: int, stop: int) -> dict[str, np.ndarray]:
    spec = study.controllers[controller]
    inp = inputs(study, controller, start, stop)
    sched = _schedule(study)
    n = stop - start
    if inp.batched:
        r = batch.simulate_batch(spec.kind, inp.truth, inp.est, sched, spec.options, inp.measurement(),
                                 study.settle_band)
    else:
        r = _scalar(study, spec, inp)
    rows: dict[str, np.ndarray] = {
        "controller": np.array([spec.name] * n), "kind": np.array([spec.kind] * n),
        "sample": np.arange(start, stop), "path": np.array(["batch" if inp.batched else "scalar"] * n)}
    rows.update({k: v.astype(float) for k, v in inp.vals.items()})
    rows.update(figures(r, sched, study))
    return rows


@dataclass(frozen=True)
class Trace:
    """One sample's run at every stamp k = 0..n: the true state q (n+1, 4) [theta_m, theta_m',
    theta_L, theta_L'] and the angles its sensors report (n+1, 2) [motor, load] [rad]."""

    q: np.ndarray
    measured: np.ndarray
    path: str


def trace(study: Study, controller: int, index: int) -> Trace:
    """Sample ``index`` of ``study.controllers[controller]`` alone, recorded (what its row summarizes)."""
    from threadpoolctl import threadpool_limits

    spec = study.controllers[controller]
    inp = inputs(study, controller, index, index + 1)
    sched = _schedule(study)
    meas = inp.measurement()
    with threadpool_limits(1), np.errstate(all="ignore"):
        if inp.batched:
            q = batch.simulate_batch(spec.kind, inp.truth, inp.est, sched, spec.options, meas, study.settle_band,
                                     record=True).q
        else:
            ctrl = _measured(study, spec, inp, 0)
            q = simulate(ctrl, trajectory(study), plan(study), study.scenario.duration, inp.truth[0], study.dt).q[:, :, None]
    measured = np.stack([meas.measure(q[k], k)[0::2, 0] for k in range(q.shape[0])])
    return Trace(q[:, :, 0], measured, "batch" if inp.batched else "scalar")


def _measured(study: Study, spec, inp: Inputs, j: int) -> batch.MeasuredController:
    """Sample j's controller (designed on its estimate) behind its sensors, for the scalar path."""
    ctrl = make_controller(spec.kind, inp.est[j], study.dt, **spec.options)
    return batch.MeasuredController(ctrl, study.dt, int(inp.counts[j]), None if inp.noise is None else inp.noise[:, :, j])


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


def _scalar(study: Study, spec, inp: Inputs) -> batch.BatchResult:
    """The scalar path, sample by sample, reduced to the figures the batched path gives."""
    traj, pl, dt = trajectory(study), plan(study), study.dt
    cols: dict[str, list] = {k: [] for k in ("rms", "max", "energy", "peak", "limit", "last", "div")}
    truth, est = inp.truth, inp.est
    for j, (t, e) in enumerate(zip(truth, est)):
        ctrl = _measured(study, spec, inp, j)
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
