"""The batched simulation is the scalar ``simulate()``, many runs at once (dvsa_control.batch)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dvsa_control import batch, lqr
from dvsa_control.registry import make_controller
from dvsa_control.simulate import metrics, simulate
from dvsa_control.trajectory import paper_reference
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams

TRUTH = ActuatorParams()
SWITCHING = ClutchPlan(2, 0.0, ((1.0, 5), (2.0, 7)))
DEFLECTION = paper_reference(load_angle=math.radians(5.0))  # springs loaded: switches store phi != 0


def mismatched(n: int, spread: float = 0.3, seed: int = 3) -> list[ActuatorParams]:
    """Controller models with I_m, I_L, B_m, B_L, K0 off by up to +-spread (relative)."""
    f = np.random.default_rng(seed).uniform(1 - spread, 1 + spread, (n, 5))
    return [dataclasses.replace(TRUTH, motor_inertia=TRUTH.motor_inertia * a, load_inertia=TRUTH.load_inertia * b,
                                motor_damping=TRUTH.motor_damping * c, load_damping=TRUTH.load_damping * d,
                                k0=TRUTH.k0 * e) for a, b, c, d, e in f]


@pytest.mark.parametrize("kind", ["lqr", "ctc"])
@pytest.mark.parametrize("plan", [ClutchPlan(7), SWITCHING], ids=["bits7", "2-5-7"])
def test_batched_runs_equal_scalar_simulate_with_per_sample_model_mismatch(kind, plan):
    est = mismatched(2, spread=0.1)  # CTC stays stable here; K0 over-estimated by 10 % already destabilizes it (|z| 1.02)
    sched = batch.schedule(DEFLECTION, plan, 3.5)
    got = batch.simulate_batch(kind, [TRUTH] * 2, est, sched, record=True)
    for i, p in enumerate(est):
        ref = simulate(make_controller(kind, p, 1e-3), DEFLECTION, plan, 3.5, TRUTH)
        # 1e-9 rad: the brief's bound; the two differ only by summation order (seen: < 1e-12).
        assert np.abs(ref.q - got.q[:, :, i]).max() < 1e-9
        m = metrics(ref)
        np.testing.assert_allclose(got.rms_error[:, i], m.rms_error, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(got.max_error[:, i], m.max_error, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(got.energy[:, i], m.energy, rtol=1e-8, atol=1e-12)
        assert got.peak_torque[i] == pytest.approx(np.abs(ref.u[:-1]).max(), rel=1e-9)
    assert not got.diverged.any() and np.all(got.spectral_radius < 1)


@pytest.mark.parametrize("bits", [0, 2, 7])
def test_batched_riccati_gains_equal_dlqr(bits):
    est = mismatched(5, spread=0.5)
    k, ki, poles = batch.lqr_gains(est, bits, 1e-3)
    for i, p in enumerate(est):
        g = lqr.design_lqr_servo(p, bits)
        # 1e-8 relative: the brief's bound; doubling converges to rounding (seen: 3e-14).
        assert np.abs(k[i] - g.K).max() <= 1e-8 * np.abs(g.K).max()
        assert np.abs(ki[i] - g.K_I).max() <= 1e-8 * np.abs(g.K_I).max()
        np.testing.assert_allclose(np.sort(np.abs(poles[i])), np.sort(np.abs(g.poles)), rtol=1e-8)


@pytest.mark.parametrize("kind", ["lqr", "ctc"])
def test_sensor_noise_and_quantization_match_the_scalar_path(kind):
    est = mismatched(2)
    sched = batch.schedule(DEFLECTION, SWITCHING, 1.5)
    noise = 1e-4 * np.random.default_rng(5).standard_normal((sched.steps + 1, 2, 2))
    counts = np.array([4096.0, 0.0])
    got = batch.simulate_batch(kind, [TRUTH] * 2, est, sched, measurement=batch.Measurement(counts, noise),
                               record=True)
    for i, p in enumerate(est):
        ctrl = batch.MeasuredController(make_controller(kind, p, 1e-3), 1e-3, int(counts[i]), noise[:, :, i])
        ref = simulate(ctrl, DEFLECTION, SWITCHING, 1.5, TRUTH)
        assert np.abs(ref.q - got.q[:, :, i]).max() < 1e-9  # same measurements, same rounding bound


def test_unstable_designs_are_flagged_even_when_saturation_bounds_them():
    # CTC with K0 3x too high over-cancels the springs: linearly unstable (|z| 1.31), yet the
    # 35 N*m limit holds the error near 0.24 rad, so only the spectral radius tells.
    stiff = dataclasses.replace(TRUTH, k0=3 * TRUTH.k0)
    got = batch.simulate_batch("ctc", [TRUTH] * 2, [TRUTH, stiff], batch.schedule(DEFLECTION, 7, 1.0))
    assert got.spectral_radius[0] < 1 and got.spectral_radius[1] > 1.2
    assert not got.diverged.any() and got.time_at_limit[1] > 0.1
    # LQR designed on I_m 100x too small: linearly unstable; the limit and the servo's conditional
    # integration keep it near 0.3 rad (simulate() the same), so again only the radius tells.
    light = dataclasses.replace(TRUTH, motor_inertia=0.01 * TRUTH.motor_inertia)
    got = batch.simulate_batch("lqr", [TRUTH], [light], batch.schedule(DEFLECTION, 7, 1.0))
    assert got.spectral_radius[0] > 1 and 0.1 < got.max_error.max() < batch.DIVERGED_ERROR


@pytest.mark.parametrize("kind", ["lqr", "ctc"])
def test_saturated_runs_equal_scalar_simulate_including_the_lqr_anti_windup(kind):
    big = paper_reference(load_angle=math.radians(50.0))  # 10x the paper's move: at the limit for > 1 s
    est = [dataclasses.replace(TRUTH, motor_inertia=1.3 * TRUTH.motor_inertia, k0=0.9 * TRUTH.k0)]
    got = batch.simulate_batch(kind, [TRUTH], est, batch.schedule(big, SWITCHING, 3.5), record=True)
    ref = simulate(make_controller(kind, est[0], 1e-3), big, SWITCHING, 3.5, TRUTH)
    assert got.time_at_limit[0] > 1.0
    assert np.abs(ref.q - got.q[:, :, 0]).max() < 1e-9  # without the conditional integration: 0.5 rad


def test_controllers_that_are_not_array_maths_fall_back():
    assert batch.batchable("lqr", {}, TRUTH) and batch.batchable("ctc", {"kp": 100}, TRUTH)
    assert not batch.batchable("lqr", {"underactuated": True}, TRUTH)
    assert not batch.batchable("mpc", {}, TRUTH)
    assert not batch.batchable("ctc", {}, dataclasses.replace(TRUTH, backlash=1e-3))


def test_stacked_matrix_exponential_equals_scipy():
    from scipy.linalg import expm

    from dvsa_sim import model

    blocks = np.zeros((24, 6, 6))
    for i, (p, bits) in enumerate((p, b) for p in mismatched(3, spread=0.5) for b in range(8)):
        blocks[i, :4, :4], blocks[i, :4, 4:] = model.state_space(p, bits)
    blocks *= 1e-3
    got, want = batch.expm_stack(blocks), expm(blocks)
    # Each matrix its own scaling, as scipy: equal to rounding (seen: 4e-16).
    assert (np.abs(got - want).max(axis=(1, 2)) / np.abs(want).max(axis=(1, 2))).max() < 1e-14
