"""Ringdown identification (paper Section 3, eqs. 9-15) on synthetic traces, without ROS."""
from __future__ import annotations

import math

import numpy as np
import pytest

from dvsa_ident.errors import (IdentificationError, InvalidTraceError, TooFewCyclesError,
                               ZeroStiffnessError)
from dvsa_ident.estimator import RingdownEstimate, estimate_log_decrement, estimate_sine_fit

# the project's defaults (DESIGN.md): N = 4, K0 = 7.16 N*m/rad, K_eq = bits*K0
N, K0 = 4, 7.16
SIDES = {"motor": (0.005, 0.05), "load": (0.02, 0.1)}  # (I [kg*m^2], B [N*m*s/rad])
DEFAULTS = [(side, bits) for side in SIDES for bits in range(1, 8)]
COUNT = 2 * math.pi / 4096  # one count of a 4096 counts/rev encoder [rad]


def released_from_rest(inertia, damping, k, x0=0.1, fs=1000.0, duration=3.0, offset=0.0):
    """Exact solution of I x'' + B x' + k x = 0, x(0) = x0, x'(0) = 0, about `offset`."""
    t = np.arange(int(round(duration * fs)) + 1) / fs
    sigma = damping / (2 * inertia)
    omega_d = math.sqrt(k / inertia - sigma**2)
    x = x0 * np.exp(-sigma * t) * (np.cos(omega_d * t) + sigma / omega_d * np.sin(omega_d * t))
    return t, offset + x


def damped_cosine(zeta, omega_n, fs, duration=3.0, amplitude=0.1, phase=0.0, offset=0.0):
    t = np.arange(int(round(duration * fs)) + 1) / fs
    omega_d = omega_n * math.sqrt(1 - zeta**2)
    return t, offset + amplitude * np.exp(-zeta * omega_n * t) * np.cos(omega_d * t + phase)


def encoder(x, seed):
    """4096-count quantisation plus 1e-4 rad white noise (seeded)."""
    rng = np.random.default_rng(seed)
    return np.round(x / COUNT) * COUNT + rng.normal(0.0, 1e-4, x.size)


def rel(est, true):
    return abs(est / true - 1)


@pytest.mark.parametrize("side,bits", DEFAULTS)
def test_noise_free_defaults_recover_inertia_and_damping_exactly(side, bits):
    # spec: 0.05 %. The local fit is the exact damped cosine, so the only error left is
    # floating point (~1e-13 measured); 1e-8 leaves a wide margin and still proves the claim.
    inertia, damping = SIDES[side]
    k = N * bits * K0
    t, x = released_from_rest(inertia, damping, k, x0=0.1, offset=0.37)
    for est in (estimate_log_decrement(t, x, k), estimate_sine_fit(t, x, k)):
        assert rel(est.inertia, inertia) < 1e-8
        assert rel(est.damping, damping) < 1e-8
        assert est.offset == pytest.approx(0.37, abs=1e-10)
        assert est.cycles >= 3


@pytest.mark.parametrize("side,bits", DEFAULTS)
def test_encoder_quantisation_and_noise_stay_within_one_percent(side, bits):
    # spec: 1 %. Over 280 seeded runs the worst measured error was 0.36 % (B), 0.04 % (I):
    # a count (1.5e-3 rad) acts as ~4.4e-4 rad rms noise on a 0.1 rad ringdown.
    inertia, damping = SIDES[side]
    k = N * bits * K0
    t, x = released_from_rest(inertia, damping, k, x0=0.1, offset=0.37)
    x = encoder(x, seed=10 * bits + (side == "load"))
    log_dec = estimate_log_decrement(t, x, k)
    fit = estimate_sine_fit(t, x, k, initial=log_dec)
    for est in (log_dec, fit):
        assert rel(est.inertia, inertia) < 0.01
        assert rel(est.damping, damping) < 0.01
    assert log_dec.method == "log_decrement" and fit.method == "sine_fit"


@pytest.mark.parametrize("fs", [500.0, 1000.0, 5000.0])
@pytest.mark.parametrize("zeta,omega_n", [(0.005, 30.0), (0.066, 200.0), (0.3, 100.0)])
@pytest.mark.parametrize("phase,offset", [(0.0, 0.0), (1.0, -0.2), (-2.5, 0.5)])
def test_any_sampling_rate_phase_and_offset_is_exact_without_noise(fs, zeta, omega_n, phase,
                                                                   offset):
    # 500 Hz at 200 rad/s is 16 samples a cycle: sub-sample refinement must not care.
    # Tolerance as in the noise-free defaults test (floating point only).
    inertia = 0.01
    k = inertia * omega_n**2
    t, x = damped_cosine(zeta, omega_n, fs, phase=phase, offset=offset)
    est = estimate_log_decrement(t, x, k)
    assert rel(est.natural_frequency, omega_n) < 1e-9
    assert rel(est.damping_ratio, zeta) < 1e-8
    assert rel(est.inertia, inertia) < 1e-8
    assert est.offset == pytest.approx(offset, abs=1e-10)


@pytest.mark.parametrize("fs", [500.0, 1000.0, 5000.0])
def test_white_noise_of_1e_4_rad_costs_well_under_one_percent(fs):
    # 1e-4 rad rms on a 0.1 rad ringdown: measured worst 0.12 % (B at 500 Hz); assert 0.5 %.
    rng = np.random.default_rng(int(fs))
    inertia, zeta, omega_n = 0.01, 0.05, 120.0
    t, x = damped_cosine(zeta, omega_n, fs, phase=0.7, offset=0.3)
    x = x + rng.normal(0.0, 1e-4, x.size)
    k = inertia * omega_n**2
    for est in (estimate_log_decrement(t, x, k), estimate_sine_fit(t, x, k)):
        assert rel(est.inertia, inertia) < 0.005
        assert rel(est.damping, 2 * zeta * omega_n * inertia) < 0.005


def test_jittered_timestamps_are_used_as_given():
    # ROS stamps jitter; the local fits use the actual times, so noise-free stays exact.
    rng = np.random.default_rng(3)
    t = np.arange(3001) / 1000.0 + rng.uniform(-1e-4, 1e-4, 3001)
    sigma, omega_d = 5.0, 100.0
    x = 0.1 * np.exp(-sigma * t) * np.cos(omega_d * t + 0.3)
    est = estimate_log_decrement(t, x, 0.01 * (sigma**2 + omega_d**2))
    assert rel(est.inertia, 0.01) < 1e-8
    assert rel(est.damping, 2 * sigma * 0.01) < 1e-8


def test_estimate_follows_eqs_10_to_13():
    t, x = released_from_rest(0.005, 0.05, N * 3 * K0)
    e = estimate_log_decrement(t, x, N * 3 * K0)
    assert isinstance(e, RingdownEstimate)
    assert e.damped_frequency == pytest.approx(2 * math.pi / e.damped_period, rel=1e-14)
    assert e.damping_ratio == pytest.approx(e.log_decrement / math.hypot(e.log_decrement,
                                                                        2 * math.pi), rel=1e-14)
    assert e.natural_frequency == pytest.approx(e.damped_frequency
                                                / math.sqrt(1 - e.damping_ratio**2), rel=1e-14)
    assert e.inertia == pytest.approx(N * 3 * K0 / e.natural_frequency**2, rel=1e-14)
    assert e.damping == pytest.approx(2 * e.damping_ratio * e.natural_frequency * e.inertia,
                                      rel=1e-14)
    with pytest.raises(AttributeError):
        e.inertia = 1.0  # frozen


def test_fewer_than_three_cycles_is_refused_with_the_count():
    t, x = damped_cosine(0.01, 2 * math.pi * 10, 1000.0, duration=0.25)  # 2.5 cycles
    with pytest.raises(TooFewCyclesError, match="need at least 3") as info:
        estimate_log_decrement(t, x, 1.0)
    assert info.value.found < 3 and info.value.minimum == 3
    with pytest.raises(TooFewCyclesError):
        estimate_sine_fit(t, x, 1.0)


def test_min_cycles_is_counted_above_the_noise_floor():
    # the encoder trace of motor bits 1 keeps ~8 cycles above the floor, not the 35 of the
    # noise-free trace: asking for 20 must fail and report what was found
    t, x = released_from_rest(0.005, 0.05, N * K0, offset=0.37)
    assert estimate_log_decrement(t, x, N * K0, min_cycles=20).cycles >= 20
    with pytest.raises(TooFewCyclesError, match="need at least 20") as info:
        estimate_log_decrement(t, encoder(x, seed=4), N * K0, min_cycles=20)
    assert 3 <= info.value.found < 20


def test_a_ringdown_that_sinks_into_the_encoder_floor_after_two_cycles_is_refused():
    # 0.01 rad is ~6 counts; with 40 % damping it is below the floor within two cycles
    t, x = damped_cosine(0.4, 100.0, 1000.0, amplitude=0.01)
    with pytest.raises(TooFewCyclesError):
        estimate_log_decrement(t, encoder(x, seed=1), 100.0)


@pytest.mark.parametrize("noise", [0.0, 1e-4])
def test_a_flat_trace_has_no_cycles(noise):
    t = np.arange(2000) / 1000.0
    x = np.full(t.size, 0.25) + np.random.default_rng(5).normal(0.0, noise, t.size)
    # exactly flat: nothing oscillates at all; noisy flat: wiggles fail spacing or the floor
    with pytest.raises(TooFewCyclesError, match="found 0" if noise == 0 else "need at least 3"):
        estimate_log_decrement(t, encoder(x, seed=2) if noise else x, 100.0)


@pytest.mark.parametrize("stiffness", [0.0, -1.0, math.nan, math.inf])
def test_zero_stiffness_has_no_oscillation(stiffness):
    t, x = released_from_rest(0.005, 0.05, N * K0)
    with pytest.raises(ZeroStiffnessError, match="K_eq = 0"):
        estimate_log_decrement(t, x, stiffness)
    with pytest.raises(ZeroStiffnessError, match="no oscillation"):
        estimate_sine_fit(t, x, stiffness)


@pytest.mark.parametrize("mutate,says", [
    (lambda t, x: (t, np.where(np.arange(x.size) == 7, np.nan, x)), "NaN"),
    (lambda t, x: (np.where(np.arange(t.size) == 3, np.inf, t), x), "t contains NaN or inf"),
    (lambda t, x: (t, x[:-1]), "differ in length"),
    (lambda t, x: (t[:10], x[:10]), "at least"),
    (lambda t, x: (np.r_[t[:5], t[4], t[6:]], x), "strictly increasing"),
])
def test_invalid_traces_are_refused_saying_why(mutate, says):
    t, x = mutate(*released_from_rest(0.005, 0.05, N * K0))
    with pytest.raises(InvalidTraceError, match=says):
        estimate_log_decrement(t, x, N * K0)


def test_all_errors_are_value_errors():
    for cls in (InvalidTraceError, TooFewCyclesError, ZeroStiffnessError):
        assert issubclass(cls, IdentificationError) and issubclass(cls, ValueError)
