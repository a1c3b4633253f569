"""The MPC (issue 15) and the reference preview it reads (pure, no ROS).

Measured in simulate() (the lockstep graph's step order), worst axis, default settings:

    paper-bits7 / paper-switching (0 -> 10 deg in 3 s, 3.5 s)   RMS 1.3e-8 / 1.2e-8 deg   (CTC 9.8e-6)
    deflection-bits7 / -switching                                RMS 4.7e-6 / 3.6e-6 deg
    saturation-bits7 (0 -> 90 deg in 65 ms, 1 s)                 RMS 0.086 deg, CTC 0.489 deg
    underactuated, load joint, bits7 / switching                 RMS 6.5e-5 / 1.4e-4 deg (deflection 3.2e-5 / 7.1e-5)
    commands 1 / 2 steps late, delay-aware                       RMS 2.6e-8 / 5.7e-8 rad
    commands 3 steps late, delay-unaware                         RMS 3.9e-2 rad (35 N*m: unstable)
"""
import math

import numpy as np
import pytest

from dvsa_control.controller import Clutch, Controller, ReferenceHolder
from dvsa_control.registry import make_controller
from dvsa_control.errors import DesignError, WeightError
from dvsa_control.mpc import MpcController
from dvsa_control.simulate import metrics, simulate
from dvsa_control.trajectory import CubicTrajectory, Reference, paper_reference
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams

P = ActuatorParams()
DT = 1e-3
PLANS = {"bits7": ClutchPlan(7), "switching": ClutchPlan(2, 0.0, ((1.0, 5), (2.0, 7)))}
SATURATION = CubicTrajectory([0.0, 0.065], [[0.0, 0.0], [math.radians(90.0)] * 2])  # config/scenarios.yaml


# -- preview ---------------------------------------------------------------------------------------
def test_window_matches_sample_at_every_step_including_the_holds():
    traj = CubicTrajectory([0.5, 1.0, 2.0], [[0, 0], [0.1, -0.1], [0.2, 0.3]], [[0, 0], [0.2, 0.1], [0, 0]])
    pos, vel = traj.window(0.3, 2000, 1e-3)  # from before the first waypoint to after the last
    for i in range(0, 2000, 7):
        p, v, _ = traj.sample(0.3 + i * 1e-3)
        assert pos[i] == pytest.approx(p, abs=1e-15) and vel[i] == pytest.approx(v, abs=1e-14)


def test_holder_fills_the_preview_of_the_next_steps_only_when_asked():
    holder = ReferenceHolder()
    q = np.array([0.02, 0.0, 0.01, 0.0])
    held = holder.sample(0.0, q, preview_steps=3)
    assert held.preview.positions.tolist() == [[0.02, 0.01]] * 3 and not held.preview.velocities.any()
    holder.set(paper_reference(), 1.0)
    assert holder.sample(1.5, q).preview is None
    ref = holder.sample(1.5, q, preview_steps=4, dt=0.01)
    expect, _ = paper_reference().window(0.51, 4, 0.01)  # rows at t + dt .. t + 4 dt
    assert np.array_equal(ref.preview.positions, expect) and ref.preview.dt == 0.01


# -- tracking --------------------------------------------------------------------------------------
@pytest.mark.parametrize("plan", PLANS)
def test_mpc_tracks_the_papers_cubic_within_the_target(plan):
    # Target 1e-5 deg worst-axis RMS (issue 15); measured 1.3e-8 deg: the plan is the exact ZOH model's,
    # the preview makes it feedforward, and OSQP's 1e-5 tolerance is what is left.
    mpc = MpcController(P, DT)
    r = simulate(mpc, paper_reference(), PLANS[plan], 3.5)
    assert np.degrees(metrics(r).rms_error).max() <= 1e-5
    assert np.abs(r.u).max() < 0.05 and mpc.fallbacks == 0 and mpc.solves == r.t.size


@pytest.mark.parametrize("plan", PLANS)
def test_mpc_tracks_the_loaded_springs_through_the_switches(plan):
    # deflection-*: 17.5 N*m of spring preload at bits 7; the rest deflections after a switch are a
    # shift of the motor angle in the model, so the switch costs nothing. Measured <= 4.7e-6 deg.
    r = simulate(MpcController(P, DT), paper_reference(load_angle=math.radians(5.0)), PLANS[plan], 3.5)
    assert np.degrees(metrics(r).rms_error).max() < 1e-5


def test_at_the_limit_mpc_stays_within_it_and_tracks_closer_than_ctc():
    mpc = MpcController(P, DT)
    r_mpc = simulate(mpc, SATURATION, 7, 1.0)
    r_ctc = simulate(make_controller("ctc", P, DT), SATURATION, 7, 1.0)
    assert np.abs(r_mpc.u).max() == pytest.approx(P.torque_limit)  # the limit binds ...
    assert np.abs(r_mpc.u).max() <= P.torque_limit                  # ... and is never passed
    rms_mpc, rms_ctc = metrics(r_mpc).rms_error.max(), metrics(r_ctc).rms_error.max()
    assert rms_mpc < 0.3 * rms_ctc, (np.degrees(rms_mpc), np.degrees(rms_ctc))  # measured 0.18x
    assert mpc.fallbacks == 0


@pytest.mark.parametrize("load_deg", [10.0, 5.0], ids=["paper", "deflection"])
@pytest.mark.parametrize("plan", PLANS)
def test_underactuated_mpc_tracks_the_load_with_t_in_alone(plan, load_deg):
    # Measured paper 6.5e-5 / 1.4e-4 deg, deflection 3.2e-5 / 7.1e-5 deg (CTC on the flat output
    # 4.3e-4 / 1.4e-3, LQR 0.10 / 0.11 on the paper's). Bound 3e-4 deg: 2x the worst. A terminal cost
    # that chased the motor's own reference (10 deg, the load's 5) left 0.39 deg at rest instead.
    r = simulate(MpcController(P, DT, underactuated=True), paper_reference(load_angle=math.radians(load_deg)),
                 PLANS[plan], 3.5)
    assert np.all(r.u[:, 1] == 0.0)
    assert np.degrees(metrics(r).rms_error[1]) < 3e-4
    assert np.degrees(abs(r.error[-1, 1])) < 1e-5  # at rest on the target


def test_underactuated_at_bits_0_warns_once_holds_zero_and_recovers():
    warnings: list[str] = []
    mpc = MpcController(P, DT, underactuated=True, warn=warnings.append)
    r = simulate(mpc, paper_reference(duration=2.0), ClutchPlan(0, 0.0, ((0.5, 7),)), 3.0)
    assert len(warnings) == 1 and "bits 0" in warnings[0]
    assert np.all(r.u[:500] == 0.0) and np.degrees(abs(r.error[-1, 1])) < 0.01


@pytest.mark.parametrize("d", [1, 2, 3])
def test_delay_aware_mpc_tracks_commands_that_land_late(d):
    # Measured 2.6e-8 / 5.7e-8 / 9.4e-8 rad. The delay-unaware plan tolerates 2 steps (8.9e-8 rad)
    # and goes unstable at 3 (3.9e-2 rad, 35 N*m).
    r = simulate(MpcController(P, DT, delay_steps=d), paper_reference(), PLANS["switching"], 3.5, delay_steps=d)
    assert metrics(r).rms_error.max() < 1e-6
    if d == 3:
        with np.errstate(all="ignore"):
            late = simulate(MpcController(P, DT), paper_reference(), PLANS["switching"], 3.5, delay_steps=d)
        assert metrics(late).rms_error.max() > 1e-3 and np.abs(late.u).max() == P.torque_limit


def test_a_solve_that_fails_falls_back_to_the_shifted_plan_within_the_limit():
    # One ADMM iteration is never 'solved': every step falls back, the torque stays finite and limited.
    mpc = MpcController(P, DT, max_iter=1)
    r = simulate(mpc, SATURATION, 7, 0.2)
    assert mpc.fallbacks == mpc.solves == r.t.size
    assert np.all(np.isfinite(r.u)) and np.abs(r.u).max() <= P.torque_limit


def test_without_a_preview_the_last_sample_is_held():
    mpc = MpcController(P, DT)
    ref = Reference(np.array([0.1, 0.1]), np.zeros(2), np.zeros(2))  # no preview: hold 0.1 rad
    u = mpc.update(0.0, np.zeros(4), ref, Clutch(7))
    assert np.all(u > 0) and np.abs(u).max() <= P.torque_limit


def test_the_same_stamp_twice_answers_from_the_same_commands_in_flight():
    mpc = MpcController(P, DT, delay_steps=2)
    holder = ReferenceHolder()
    holder.set(paper_reference(), 0.0)
    q = np.array([0.001, 0.0, 0.0, 0.0])
    for k in range(5):
        first = mpc.update(k * DT, q, holder.sample(k * DT, q, mpc.preview_steps), Clutch(7))
    again = mpc.update(4 * DT, q, holder.sample(4 * DT, q, mpc.preview_steps), Clutch(7))
    # The same QP again; only OSQP's warm start differs (it starts from the first answer), so the
    # two agree to the solver's tolerance (1e-5, on torques of 0.1 N*m: measured 1.3e-7 N*m apart).
    # Advancing the commands in flight twice would shift the prediction by a whole step (measured 8e-2 N*m).
    assert again == pytest.approx(first, abs=1e-5)


def test_mpc_implements_the_controller_protocol_through_make_controller():
    for under in (False, True):
        c = make_controller("mpc", P, DT, underactuated=under)
        assert isinstance(c, Controller) and c.preview_steps == 20


@pytest.mark.parametrize("kwargs, error, words", [
    (dict(q_weight=[1.0, 2.0, 3.0]), WeightError, "Q must have 4"),
    (dict(q_weight=[1.0, -1.0, 1.0, 1.0]), WeightError, "Q must be positive semi-definite"),
    (dict(r_weight=[1.0, 0.0]), WeightError, "R must be positive definite"),
    (dict(horizon=0), DesignError, "horizon must be an integer >= 1"),
    (dict(delay_steps=-1), DesignError, "delay_steps must be an integer >= 0"),
    (dict(eps=0.0), DesignError, "eps must be > 0"),
    (dict(max_iter=0), DesignError, "max_iter must be an integer >= 1"),
])
def test_invalid_settings_are_refused(kwargs, error, words):
    with pytest.raises(error, match=words):
        MpcController(P, DT, **kwargs)


def test_a_state_announced_again_gets_the_same_answer_and_the_run_repeats_bit_for_bit():
    """Lockstep re-announces a waiting state; solving it twice moved MPC's warm start (runs then
    differed by 1e-12 rad). The loop answers a repeated (stamp, state) from its last answer."""
    from dvsa_control.loop import ControlLoop

    traj = paper_reference()

    def run(repeat_at: set[int]) -> list[np.ndarray]:
        loop = ControlLoop(make_controller("mpc", ActuatorParams(), 1e-3), 1e-3)
        loop.set_reference(traj, 0.0)
        loop.set_plan(ClutchPlan(7))
        q = np.zeros(4)
        out = []
        for k in range(40):
            a = loop.answer(k * 1_000_000, q)
            if k in repeat_at:
                assert np.array_equal(loop.answer(k * 1_000_000, q).torque, a.torque)
            out.append(a.torque)
            q = q + 1e-3 * np.array([q[1], a.torque[0], q[3], a.torque[1]])  # any deterministic drift
        return out

    plain, repeated = run(set()), run({0, 1, 17})
    assert all(np.array_equal(a, b) for a, b in zip(plain, repeated))
