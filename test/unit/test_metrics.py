"""Metrics on signals whose answers are known in closed form (no ROS, no bag)."""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

if importlib.util.find_spec("dvsa_bringup") is None:  # not pip-installed yet: use the source tree
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "src" / "dvsa_bringup"))

from dvsa_bringup import metrics, report  # noqa: E402
from dvsa_bringup.errors import MetricsError  # noqa: E402

DT = 1e-3
T = np.arange(3001) * DT  # 0..3 s at 1 kHz


def test_rms_of_a_constant_offset_is_the_offset() -> None:
    desired = np.column_stack([np.sin(T), np.cos(T)])
    response = desired + np.array([0.01, -0.02])
    te = metrics.tracking_error(T, response, T, desired)
    # Offsets of 0.01 and 0.02 rad: RMS and max equal them to rounding (1e-15 relative).
    np.testing.assert_allclose(te.rms, [0.01, 0.02], rtol=1e-12)
    np.testing.assert_allclose(te.max_abs, [0.01, 0.02], rtol=1e-12)
    assert te.samples == T.size


def test_tracking_error_compares_equal_stamps_only() -> None:
    desired = T.copy()
    keep = np.ones(T.size, bool)
    keep[::7] = False  # the desired stream lost every 7th sample
    response = T + 0.5 * (np.arange(T.size) % 2)  # odd samples off by 0.5
    te = metrics.tracking_error(T, response, T[keep], desired[keep])
    assert te.samples == keep.sum()
    # Error 0 on even and 0.5 on odd samples among those kept: RMS = 0.5*sqrt(fraction odd).
    odd = (np.arange(T.size) % 2 == 1)[keep].mean()
    assert te.rms[0] == pytest.approx(0.5 * math.sqrt(odd), rel=1e-12)


def test_tracking_error_refuses_disjoint_stamps() -> None:
    with pytest.raises(MetricsError, match="share no stamp"):
        metrics.tracking_error(T, T, T + 0.5 * DT, T)


def test_energy_of_constant_torque_times_speed_is_their_product_times_duration() -> None:
    torque = np.column_stack([np.full(T.size, 12.0), np.full(T.size, -3.0)])
    speed = np.column_stack([np.full(T.size, 0.06), np.full(T.size, 0.2)])
    e = metrics.energy(T, torque, speed)
    # |T*w| * 3 s = 2.16 J and 1.8 J; the trapezoid is exact for constants (float sum error ~1e-13).
    np.testing.assert_allclose(e, [12.0 * 0.06 * 3.0, 3.0 * 0.2 * 3.0], atol=1e-9, rtol=0)
    np.testing.assert_allclose(metrics.mean_power(T, torque, speed), [0.72, 0.6], atol=1e-9, rtol=0)


def test_the_simulation_and_the_bag_metrics_share_one_power_rule() -> None:
    from dvsa_control.simulate import SimResult
    from dvsa_control.simulate import metrics as sim_metrics

    rng = np.random.default_rng(7)
    q, u = rng.normal(size=(T.size, 4)), rng.normal(size=(T.size, 2))
    result = SimResult(T, q, u, np.zeros((T.size, 2)), np.zeros((T.size, 2)), np.full(T.size, 7))
    m = sim_metrics(result)
    omega = q[:, [1, 3]]
    # The same function on the same arrays: equal to the last bit.
    np.testing.assert_array_equal(m.energy, metrics.energy(T, u, omega))
    np.testing.assert_array_equal(m.mean_power, metrics.mean_power(T, u, omega))
    # The rule itself: trapezoid of |u * omega| over the stamps (float sum order: 1e-12 relative).
    p = np.abs(u * omega)
    np.testing.assert_allclose(m.energy, np.sum(0.5 * (p[1:] + p[:-1]) * DT, axis=0), rtol=1e-12)


def test_energy_of_a_ramp_is_trapezoid_exact() -> None:
    # P = |T w| with T = t, w = 1: E = t^2/2 = 4.5 J over 3 s (trapezoid is exact for linear P).
    e = metrics.energy(T, T, np.ones_like(T))
    assert e[0] == pytest.approx(4.5, abs=1e-9)


def test_saturation_time_counts_samples_held_at_the_limit() -> None:
    torque = np.zeros(T.size)
    torque[1000:1500] = 35.0       # 500 samples held 1 ms each
    torque[2000:2100] = -35.0      # 100 more, negative side
    torque[2500] = 34.9            # below the limit: not counted
    assert metrics.saturation_time(T, torque, 35.0)[0] == pytest.approx(0.6, abs=1e-12)


def test_settling_of_a_first_order_step_is_tau_ln_50() -> None:
    tau = 0.2
    y = 1.0 - np.exp(-T / tau)
    # |1 - y| <= 2 % from t = tau * ln(50) = 0.782 s on; sampled: within one step.
    instant = metrics.settling_instant(T, y, 1.0, 0.02)
    assert instant == pytest.approx(tau * math.log(50), abs=DT)


def test_settling_is_nan_when_the_run_ends_outside_the_band() -> None:
    assert math.isnan(metrics.settling_instant(T, np.sin(T), 0.0, 0.01))


def test_settling_measures_from_the_move_and_its_end() -> None:
    desired = np.clip(T, 0.0, 1.0) * 0.2          # ramp 0 -> 0.2 rad over [0, 1] s, then hold
    response = np.interp(T - 0.1, T, desired)     # 100 ms late
    s = metrics.settling(T, response, T, desired, fraction=0.02)
    assert s is not None
    # Late by 0.1 s, the ramp reaches 0.2 - 0.004 rad at t = 0.98 + 0.1 s.
    assert s.band == pytest.approx(0.004)
    assert s.from_move_start == pytest.approx(1.08, abs=1.5 * DT)
    assert s.from_move_end == pytest.approx(0.08, abs=1.5 * DT)
    assert metrics.settling(T, response, T, np.zeros_like(T)) is None  # no move, no settling


def test_switches_report_time_and_bits() -> None:
    bits = np.where(T < 1.0, 2, np.where(T < 2.0, 5, 7))
    got = metrics.switches(T, bits)
    assert [(s.old, s.new) for s in got] == [(2, 5), (5, 7)]
    assert [s.t for s in got] == pytest.approx([1.0, 2.0], abs=1e-12)


def test_latency_percentiles_of_known_delays() -> None:
    stamps = np.arange(1000, dtype=np.int64) * 1_000_000
    delay = np.full(1000, 500_000)      # 0.5 ms ...
    delay[::100] = 5_000_000            # ... and 5 ms for 1 % of the commands
    logs = stamps + delay
    stats = metrics.percentiles((logs - stamps) * 1e-9)
    assert stats["p50"] == pytest.approx(0.5e-3)
    assert stats["max"] == pytest.approx(5e-3)
    # numpy's linear percentile: the 99th of 990 x 0.5 ms and 10 x 5 ms is at rank 989.01 -> 0.5 ms + 0.01 * 4.5 ms.
    assert stats["p99"] == pytest.approx(0.5e-3 + 0.01 * 4.5e-3)
    assert stats["n"] == 1000


def test_percentiles_of_one_to_hundred() -> None:
    stats = metrics.percentiles(np.arange(1, 101))
    assert (stats["p50"], stats["p99"], stats["max"]) == pytest.approx((50.5, 99.01, 100.0))


def test_a_command_answers_the_newest_copy_of_its_state_that_came_before_it() -> None:
    # State 0 arrives at 10 and again (republished) at 50; the command for 0 arrives at 60.
    state_stamp = np.array([0, 1, 0, 2])
    state_log = np.array([10, 20, 50, 30])
    cmd_stamp = np.array([0, 1, 2, 3])
    cmd_log = np.array([60, 25, 29, 40])
    got = metrics.answer_latency(cmd_stamp, cmd_log, state_stamp, state_log)
    # stamp 2's state arrived at 30, after its command (29): unanswered, as is stamp 3.
    np.testing.assert_array_equal(got, [10, 5, np.nan, np.nan])


def test_answer_latency_is_exact_on_epoch_nanoseconds() -> None:
    # float64 resolves only 256 ns at 1.75e18 ns: the difference must be taken in integers.
    stamp = np.array([1_750_000_000_000_000_000], dtype=np.int64)
    got = metrics.answer_latency(stamp, stamp + 300_123, stamp, stamp + 1)
    assert got[0] == 300_122


def test_interarrival_of_a_1khz_stream_with_one_stall() -> None:
    t = np.delete(T, np.arange(1500, 1520))  # a 21 ms gap
    stats = metrics.interarrival(t)
    assert stats["gap_p50_s"] == pytest.approx(DT)
    assert stats["gap_max_s"] == pytest.approx(21 * DT)
    assert stats["rate_hz"] == pytest.approx((t.size - 1) / 3.0)
    stamps = np.rint(t * 1e9).astype(np.int64)
    assert metrics.missing_steps(stamps, 1_000_000) == 20


def test_power_is_the_absolute_product() -> None:
    np.testing.assert_allclose(metrics.power([[2.0, -1.0]], [[-3.0, -4.0]]), [[6.0, 4.0]])
    with pytest.raises(MetricsError, match="same shape"):
        metrics.power(np.zeros((3, 2)), np.zeros((3, 1)))


def test_markdown_of_an_empty_summary_does_not_fail() -> None:
    text = report.to_markdown({"bag": {"path": "x", "storage": "mcap", "truncated": True,
                                        "truncation_reasons": ["metadata.yaml missing"]}})
    assert "truncated" in text.lower() and "| energy [J] | – | – | – |" in text
