"""Identification that copes with Coulomb friction and lossy gears (issue 13), on ringdowns of
the non-ideal Actuator, clamped as the experiments clamp it, sampled through a 4096-count encoder
with angle noise."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dvsa_ident.errors import (FitDivergedError, IdentificationError, InvalidTraceError,
                               TooFewCyclesError, ZeroStiffnessError)
from dvsa_ident.estimator import estimate_log_decrement
from dvsa_ident.friction_fit import CoulombRingdownEstimate, estimate_coulomb_ringdown, ringdown_response
from dvsa_sim.actuator import Actuator
from dvsa_common.config import config_dir, node_parameters
from dvsa_sim.model import ActuatorParams, PlantEffects

P = ActuatorParams()
PROFILE = node_parameters(config_dir() / "profiles" / "realistic.yaml", "plant")
REALISTIC = PlantEffects.from_parameters(PROFILE)
COUNT = 2 * math.pi / PROFILE["encoder_counts"]
NOISE = PROFILE["angle_noise"]
CASES = [(side, bits) for side in ("motor", "load") for bits in range(1, 8)]


def truth(side: str) -> tuple[float, float, float]:
    j = 0 if side == "motor" else 1
    return ((P.motor_inertia, P.motor_damping) if j == 0 else (P.load_inertia, P.load_damping)) + (
        REALISTIC.coulomb_friction[j],)


def ringdown(side: str, bits: int, x0: float, effects: PlantEffects = REALISTIC, seconds: float = 2.0,
             seed: int | None = 0, quantize: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(t, measured angle) of the free joint released from x0 with the other one clamped, 1 kHz."""
    act = Actuator(P, 1e-3, bits=bits, effects=effects)
    act.clamp("load" if side == "motor" else "motor")
    act.reset([x0, 0.0] if side == "motor" else [0.0, x0])
    i = 0 if side == "motor" else 2
    n = int(round(seconds / act.dt))
    x = np.empty(n + 1)
    x[0] = act.q[i]
    for k in range(1, n + 1):
        act.step([0.0, 0.0])
        x[k] = act.q[i]
    if quantize:
        x = np.round(x / COUNT) * COUNT
    if seed is not None:
        x = x + np.random.default_rng(seed).normal(0.0, NOISE, x.size)
    return np.arange(n + 1) * act.dt, x


def rel(estimate: float, true: float) -> float:
    return abs(estimate / true - 1)


@pytest.mark.parametrize("side,bits", CASES)
def test_realistic_profile_targets_hold_for_every_stiffness_while_the_log_decrement_is_biased(side, bits):
    # Issue 13 targets: I 1 %, B 5 %, F_c 5 %. Release from 0.1, 0.2 or 0.3 rad (cycled with the
    # bits). Measured over 84 seeded runs (3 ICs x 2 seeds x 14): worst I 0.04 %, B 1.1 %,
    # F_c 2.5 %; the encoder's rounding, not the noise, sets these (noise alone: ~0.3 %).
    inertia, damping, friction = truth(side)
    k = P.gear_ratio * bits * P.k0
    x0 = (0.1, 0.2, 0.3)[bits % 3]
    t, x = ringdown(side, bits, x0, seed=10 * bits + (side == "load"))
    est = estimate_coulomb_ringdown(t, x, k, efficiency=REALISTIC.gear_efficiency, resolution=COUNT)
    assert isinstance(est, CoulombRingdownEstimate) and est.method == "coulomb_fit"
    assert rel(est.inertia, inertia) < 0.01
    assert rel(est.damping, damping) < 0.05
    assert rel(est.coulomb_friction, friction) < 0.05
    assert est.half_cycles >= 3 and math.isfinite(est.stuck_at)
    assert all(ci > 0 for ci in (est.inertia_ci, est.damping_ci, est.coulomb_friction_ci))
    # The plain log decrement reads friction and gear loss as damping: > 30 % high on B
    # (70-140 % measured) whenever it finds enough cycles at all.
    try:
        plain = estimate_log_decrement(t, x, k)
    except TooFewCyclesError:
        return
    assert plain.damping / damping - 1 > 0.3


@pytest.mark.parametrize("side,bits", [("motor", 2), ("load", 5)])
def test_noise_free_traces_are_fitted_exactly(side, bits):
    # The fitted model is the plant's exact solution: only the optimiser's tolerance remains
    # (~1e-8 relative measured); 1e-6 leaves margin.
    inertia, damping, friction = truth(side)
    t, x = ringdown(side, bits, 0.2, seed=None, quantize=False)
    est = estimate_coulomb_ringdown(t, x, P.gear_ratio * bits * P.k0, efficiency=REALISTIC.gear_efficiency)
    for got, true in ((est.inertia, inertia), (est.damping, damping), (est.coulomb_friction, friction)):
        assert rel(got, true) < 1e-6
    assert est.offset == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("side,bits,seed", [("motor", 3, 1), ("load", 6, 2), ("load", 1, 3)])
def test_confidence_intervals_cover_the_error_under_white_noise(side, bits, seed):
    # Without the encoder the residual is white and the Gauss-Newton intervals are honest: the
    # error stays within 2 half-widths of the 95 % interval (a ~4.5 sigma bound).
    inertia, damping, friction = truth(side)
    t, x = ringdown(side, bits, 0.2, seed=seed, quantize=False)
    est = estimate_coulomb_ringdown(t, x, P.gear_ratio * bits * P.k0, efficiency=REALISTIC.gear_efficiency)
    assert abs(est.inertia - inertia) < 2 * est.inertia_ci
    assert abs(est.damping - damping) < 2 * est.damping_ci
    assert abs(est.coulomb_friction - friction) < 2 * est.coulomb_friction_ci
    assert est.residual_rms == pytest.approx(NOISE, rel=0.1)


def test_an_ideal_plant_gives_zero_friction_and_the_log_decrement_values():
    # Without friction or gear loss the fit finds F_c ~ 0 and agrees with the log decrement.
    t, x = ringdown("motor", 4, 0.1, effects=PlantEffects(), seed=None, quantize=False)
    k = P.gear_ratio * 4 * P.k0
    est = estimate_coulomb_ringdown(t, x, k)
    plain = estimate_log_decrement(t, x, k)
    assert est.coulomb_friction < 1e-6
    assert est.inertia == pytest.approx(plain.inertia, rel=1e-6)
    assert est.damping == pytest.approx(plain.damping, rel=1e-5)
    assert math.isnan(est.stuck_at)


def test_the_model_response_sticks_inside_the_friction_band():
    # |eta k x| <= F_c at the final rest point, and nothing moves after it.
    t = np.arange(2001) * 1e-3
    k = P.gear_ratio * 2 * P.k0
    x, half, stuck = ringdown_response(t, 0.005, 0.05, 0.2, k, 0.15, 0.0, 0.01, 0.9)
    assert 3 <= half and stuck < 1.0
    after = t > stuck
    assert np.all(x[after] == x[-1]) and 0.9 * k * abs(x[-1] - 0.01) <= 0.2


@pytest.mark.parametrize("make, error", [
    (lambda t, x: estimate_coulomb_ringdown(t, x, 0.0), ZeroStiffnessError),
    (lambda t, x: estimate_coulomb_ringdown(t, np.r_[x[:-1], np.nan], 57.28), InvalidTraceError),
    (lambda t, x: estimate_coulomb_ringdown(t[:10], x[:10], 57.28), InvalidTraceError),
    (lambda t, x: estimate_coulomb_ringdown(t, x, 57.28, efficiency=1.5), IdentificationError),
    (lambda t, x: estimate_coulomb_ringdown(t, x, 57.28, resolution=-1.0), IdentificationError),
    (lambda t, x: estimate_coulomb_ringdown(t, np.full_like(x, 0.1), 57.28), TooFewCyclesError),
])
def test_bad_traces_are_refused_with_a_named_error(make, error):
    t, x = ringdown("motor", 2, 0.2)
    with pytest.raises(error):
        make(t, x)


def test_a_joint_held_by_friction_from_the_start_has_no_ringdown():
    # |k x0| < F_c: the joint never moves; there is nothing to identify.
    k = P.gear_ratio * 1 * P.k0
    x0 = 0.5 * REALISTIC.coulomb_friction[0] / k
    t, x = ringdown("motor", 1, x0)
    with pytest.raises(TooFewCyclesError, match="usable complete cycle"):
        estimate_coulomb_ringdown(t, x, k, efficiency=REALISTIC.gear_efficiency, resolution=COUNT)


def test_fit_errors_are_identification_errors():
    assert issubclass(FitDivergedError, IdentificationError)
