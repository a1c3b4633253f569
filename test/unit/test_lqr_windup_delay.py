"""The LQR servo's anti-windup and delay-aware design (issue 14), and simulate()'s delay (pure, no ROS).

Measured (paper reference, both joints 0 -> 10 deg in 3 s, 3.5 s runs):

    watchdog gap 1.0-1.5 s (zero torque, states still seen)   today: peak 35 N*m (saturated)
                                                               new:   peak 0.122 N*m, final error 1e-16 rad
    commands 2 steps late, delay-unaware servo                 worst RMS 3.7e-2 rad, 35 N*m (unstable)
    commands 1 / 2 / 3 steps late, delay-aware servo           worst RMS 1.09e-3 / 1.15e-3 / 1.21e-3 rad
    REALTIME_Q designed for 1 step, commands 0-3 steps late    worst RMS 1.40e-3 rad, peak 0.41 N*m
"""
import math

import numpy as np
import pytest

from dvsa_control.controller import Clutch
from dvsa_control.registry import make_controller
from dvsa_control.errors import DesignError
from dvsa_control.lqr import DEFAULT_MAX_GAP_STEPS, DEFAULT_Q, DEFAULT_R, REALTIME_Q, LqrServo, augmented, design_lqr_servo
from dvsa_control.plant_status import NOMINAL, PlantStatus
from dvsa_control.simulate import metrics, simulate
from dvsa_control.trajectory import CubicTrajectory, Reference, paper_reference
from dvsa_sim.actuator import Actuator
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams

P = ActuatorParams()
DT = 1e-3
PLANS = {"bits7": ClutchPlan(7), "switching": ClutchPlan(2, 0.0, ((1.0, 5), (2.0, 7)))}
REFERENCES = {"paper": paper_reference(), "deflection": paper_reference(load_angle=math.radians(5.0))}

# simulate() of the servo before anti-windup and delay_steps existed (commit ebfcee4): RMS of
# [motor, load] [rad] and T_in at 1.75 s [N*m], 3.5 s runs. The new code must reproduce them exactly.
BEFORE = {
    (False, "paper", "bits7"): (0.0008996144276903218, 0.0010326280517504488, 0.04265081962321915),
    (False, "paper", "switching"): (0.0008999256724159018, 0.0010324643950688375, 0.005992668289727627),
    (False, "deflection", "bits7"): (0.0009009907235397942, 0.0005149374088699894, 10.81109596103019),
    (False, "deflection", "switching"): (0.0009017020619595799, 0.0005151457610133338, 4.5551480210735935),
    (True, "paper", "bits7"): (0.0016225333548992252, 0.0016520117058190953, 0.012368325125976298),
    (True, "paper", "switching"): (0.0016789113061953984, 0.0018260244054674208, 0.012376010440306118),
    (True, "deflection", "bits7"): (0.05978301218678378, 0.0008260058529095477, 0.006184162562988149),
    (True, "deflection", "switching"): (0.059744069276410974, 0.0009130122027337104, 0.006188005220153059),
}


@pytest.mark.parametrize("under, reference, plan", BEFORE)
def test_lockstep_runs_without_gaps_are_unchanged_by_the_anti_windup(under, reference, plan):
    # With no gap, no freeze and no saturation the update runs the same arithmetic as before, so the
    # paper's tables do not move. 1e-12 relative, not bit equality: simulate() now takes its times
    # from integer ns stamps as the graph does (k * dt rounds differently in the last bit).
    r = simulate(make_controller("lqr", P, DT, underactuated=under), REFERENCES[reference], PLANS[plan], 3.5)
    m = metrics(r)
    assert (m.rms_error[0], m.rms_error[1], r.u[1750, 0]) == pytest.approx(BEFORE[(under, reference, plan)], rel=1e-12)


def run_with_watchdog_gap(servo: LqrServo, report: bool, sees_states: bool = True, gap=(1.0, 1.5),
                          duration: float = 3.5) -> tuple[np.ndarray, np.ndarray]:
    """The plant applies zero torque during ``gap`` (its watchdog); the servo may or may not be told."""
    act = Actuator(P, DT, bits=7)
    act.reset([0.0, 0.0])
    servo.reset()
    trajectory = paper_reference()
    applied, error = [], []
    u = np.zeros(2)
    for k in range(int(round(duration / DT)) + 1):
        t = k * DT
        tripped = gap[0] <= t < gap[1]
        ref = trajectory.reference(t)
        if sees_states or not tripped:
            status = PlantStatus(watchdog_tripped=tripped) if report else NOMINAL
            u = servo.update(t, act.q.copy(), ref, Clutch(act.bits, act.phi.copy()), status)
        applied.append(act.step(np.zeros(2) if tripped else u))
        error.append(act.q[[0, 2]] - trajectory.reference(t + DT).position)
    return np.array(applied), np.array(error)


def test_todays_law_winds_up_during_a_watchdog_gap_and_saturates():
    with np.errstate(all="ignore"):
        applied, _ = run_with_watchdog_gap(LqrServo(P, DT), report=False)
    assert np.abs(applied).max() == P.torque_limit  # the reference needs 0.04 N*m


@pytest.mark.parametrize("sees_states", [True, False], ids=["states-in-gap", "no-states-in-gap"])
def test_frozen_integrator_and_smooth_reentry_keep_the_torque_near_what_the_move_needs(sees_states):
    # The move needs 0.04 N*m; catching up the ~1.9 deg the 0.5 s stop left, along the 0.3 s
    # re-entry cubic, plus the spring load between the joints' transients, measured 0.122 N*m.
    # Bound 0.25 N*m: 2x that, 0.7 % of the limit (today's law: 35 N*m).
    servo = LqrServo(P, DT)
    applied, error = run_with_watchdog_gap(servo, report=sees_states, sees_states=sees_states)
    assert np.abs(applied).max() < 0.25
    assert servo.reentries == 1
    assert servo.frozen_steps == (500 if sees_states else 0)
    # Recovered: back on the trajectory's 0.06 deg lag within 0.5 s of the resume, on target at the end.
    assert np.degrees(np.abs(error[2000:3000]).max()) < 0.1
    assert np.abs(error[-1]).max() < 1e-6


def test_reentry_continues_from_the_torque_the_plant_applies():
    servo = LqrServo(P, DT)
    ref, clutch = Reference.hold([0.05, 0.05]), Clutch(7)
    q = np.array([0.01, 0.0, 0.01, 0.0])
    for k in range(10):
        servo.update(k * DT, q, ref, clutch)
    xi = servo.xi.copy()
    servo.update(10 * DT, q, ref, clutch, PlantStatus(watchdog_tripped=True))
    assert np.array_equal(servo.xi, xi)  # frozen
    # First state after the watchdog: the plant was applying zero, so the command starts at zero.
    u = servo.update(11 * DT, q, ref, clutch)
    assert u == pytest.approx([0.0, 0.0], abs=1e-9)
    # After a time gap without a watchdog the plant held our last command (or reports what it applies).
    u = servo.update(1.0, q, ref, clutch, PlantStatus(applied=np.array([0.3, -0.2])))
    assert u == pytest.approx([0.3, -0.2], abs=1e-9)


def test_a_republished_state_after_a_gap_gets_the_same_answer():
    servo = LqrServo(P, DT, delay_steps=1)
    ref, clutch = Reference.hold([0.05, 0.05]), Clutch(7)
    q = np.array([0.01, 0.0, 0.01, 0.0])
    for k in range(10):
        servo.update(k * DT, q, ref, clutch)
    first = servo.update(0.5, q, ref, clutch)  # a 0.49 s gap: re-entry
    again = servo.update(0.5, q, ref, clutch)  # the plant announces the same state again
    assert np.array_equal(first, again) and servo.reentries == 2  # counted per answer, as states_received
    nxt = servo.update(0.5 + DT, q, ref, clutch)
    # Continuous: the re-entry cubic starts with zero slope, so one step on the command has not moved
    # (measured 7e-14 N*m, the ~14 N*m it holds against the 0.04 rad error); a second re-seed or a
    # lost one would let the integrator take K_I dt e at once (K_I ~ 7e4 N*m/(rad*s): ~3 N*m).
    assert np.abs(nxt - first).max() < 1e-6


def test_a_short_stall_integrates_the_skipped_steps_and_is_not_a_gap():
    servo = LqrServo(P, DT)
    ref, clutch = Reference.hold([0.1, 0.1]), Clutch(7)
    servo.update(0.0, np.zeros(4), ref, clutch)
    servo.update(3 * DT, np.zeros(4), ref, clutch)  # states 1 and 2 were skipped (answer the newest)
    assert servo.xi == pytest.approx([4 * DT * 0.1] * 2, rel=1e-12) and servo.reentries == 0
    servo.update(3 * DT + (DEFAULT_MAX_GAP_STEPS + 1) * DT, np.zeros(4), ref, clutch)
    assert servo.reentries == 1


def test_a_clamped_joint_freezes_the_integrator():
    servo = LqrServo(P, DT)
    ref, clutch = Reference.hold([0.05, 0.05]), Clutch(7)
    servo.update(0.0, np.zeros(4), ref, clutch)
    xi = servo.xi.copy()
    for k in range(1, 50):
        servo.update(k * DT, np.zeros(4), ref, clutch, PlantStatus(load_clamped=True))
    assert np.array_equal(servo.xi, xi) and servo.frozen_steps == 49


def test_conditional_integration_stops_the_integrator_at_the_limit():
    # A 1 rad step of both joints' reference: -K q + K_I xi asks far beyond 35 N*m for ~30 ms.
    # Integrating on while saturated stores that interval's error in xi: a servo that believes
    # there is no limit (the same design with a 1e9 N*m limit) on the real plant diverges
    # (measured 139 rad past the target); with the condition the step settles without overshoot.
    step = CubicTrajectory([0.0], [[1.0, 1.0]])
    servo = LqrServo(P, DT)
    r = simulate(servo, step, 7, 2.0)
    assert np.abs(r.u).max() == P.torque_limit and servo.saturated_steps > 0
    assert (r.q[:, [0, 2]].max(axis=0) - 1.0).max() < 1e-3
    assert np.abs(r.error[-1]).max() < 1e-9
    with np.errstate(all="ignore"):
        wound = simulate(LqrServo(ActuatorParams(torque_limit=1e9), DT), step, 7, 2.0, params=P)
    assert np.abs(wound.error[-1]).max() > 1.0


# -- delay -----------------------------------------------------------------------------------------
def test_simulate_applies_the_answer_to_state_k_from_step_k_plus_d():
    class Counter:
        underactuated = False

        def reset(self):
            self.k = 0

        def update(self, t, q, ref, clutch):
            self.k += 1
            return np.array([self.k * 1e-3, 0.0])

    r = simulate(Counter(), paper_reference(), 7, 0.01, delay_steps=2)
    assert r.u[:2, 0].tolist() == [0.0, 0.0]  # nothing has landed yet: the plant holds zero
    assert r.u[2:, 0] == pytest.approx(np.arange(1, r.u.shape[0] - 1) * 1e-3, abs=1e-15)


def test_zero_delay_gives_exactly_the_undelayed_design():
    for bits in (1, 7):
        a = design_lqr_servo(P, bits, DEFAULT_Q, DEFAULT_R, DT)
        b = design_lqr_servo(P, bits, DEFAULT_Q, DEFAULT_R, DT, delay_steps=0)
        assert np.array_equal(a.K, b.K) and np.array_equal(a.K_I, b.K_I) and b.delay_steps == 0


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("under", [False, True])
def test_delay_aware_design_is_stable_on_the_delayed_plant_at_every_level(d, under):
    for bits in range(1, 8):
        g = design_lqr_servo(P, bits, DEFAULT_Q, DEFAULT_R, DT, under, delay_steps=d)
        phi, gamma = augmented(P, bits, DT, under, d)
        closed = phi - gamma @ np.hstack([g.K, -g.K_I, g.K_u])
        assert np.max(np.abs(np.linalg.eigvals(closed))) < 0.99
        assert g.delay_steps == d


def test_delay_unaware_servo_on_the_same_delayed_plant_is_unstable_at_two_steps():
    g = design_lqr_servo(P, 7, DEFAULT_Q, DEFAULT_R, DT)
    phi, gamma = augmented(P, 7, DT, False, 2)
    closed = phi - gamma @ np.hstack([g.K, -g.K_I, np.zeros((2, 4))])
    assert np.max(np.abs(np.linalg.eigvals(closed))) > 1.0


@pytest.mark.parametrize("plan", PLANS)
def test_with_two_steps_of_delay_only_the_delay_aware_servo_tracks(plan):
    # Target (issue 14): worst-axis RMS <= 2e-3 rad on the paper's reference; measured 1.15e-3 rad,
    # the integrator's lag (1.03e-3 rad undelayed) plus the 2 ms.
    with np.errstate(all="ignore"):
        unaware = simulate(LqrServo(P, DT), paper_reference(), PLANS[plan], 3.5, delay_steps=2)
    aware = simulate(LqrServo(P, DT, delay_steps=2), paper_reference(), PLANS[plan], 3.5, delay_steps=2)
    assert np.abs(unaware.u).max() == P.torque_limit and metrics(unaware).rms_error.max() > 1e-2
    assert metrics(aware).rms_error.max() <= 2e-3
    assert np.abs(aware.u).max() < 0.5  # the move needs 0.04 N*m (0.35 N*m at the switches)


@pytest.mark.parametrize("actual", [0, 1, 2, 3])
def test_the_realtime_weights_designed_for_one_step_track_any_latency_up_to_three(actual):
    # In realtime the delay jitters between steps. DEFAULT_Q designed for 1 step saturates when the
    # commands land on the same step or 2 late; REALTIME_Q with delay_steps = 1 measured 1.40e-3 rad
    # worst-axis RMS and 0.41 N*m peak at every actual delay 0..3 (target 2e-3 rad).
    servo = LqrServo(P, DT, REALTIME_Q, delay_steps=1)
    r = simulate(servo, paper_reference(), PLANS["switching"], 3.5, delay_steps=actual)
    assert metrics(r).rms_error.max() <= 2e-3 and np.abs(r.u).max() < 0.5
    if actual in (0, 2):
        with np.errstate(all="ignore"):
            stiff = simulate(LqrServo(P, DT, delay_steps=1), paper_reference(), PLANS["switching"], 3.5,
                             delay_steps=actual)
        assert np.abs(stiff.u).max() == P.torque_limit


def test_one_step_of_delay_is_tracked_by_the_delay_aware_servo():
    r = simulate(LqrServo(P, DT, delay_steps=1), paper_reference(), PLANS["switching"], 3.5, delay_steps=1)
    assert metrics(r).rms_error.max() <= 2e-3  # measured 1.09e-3 rad


def test_invalid_delay_and_gap_settings_are_refused():
    with pytest.raises(DesignError, match="delay_steps must be an integer >= 0"):
        LqrServo(P, DT, delay_steps=-1)
    with pytest.raises(DesignError, match="max_gap_steps must be an integer >= 1"):
        LqrServo(P, DT, max_gap_steps=0)
    with pytest.raises(DesignError, match="reentry_time must be >= 0"):
        LqrServo(P, DT, reentry_time=-0.1)
    with pytest.raises(ValueError, match="delay_steps must be an integer >= 0"):
        simulate(LqrServo(P, DT), paper_reference(), 7, 0.1, delay_steps=1.5)
