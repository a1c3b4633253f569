"""The LQR servo (eqs. 16-23) and computed-torque control (eqs. 24-28) against the paper (pure, no ROS).

Measured with the defaults (Q, R, kp, kd in dvsa_control.lqr / .ctc) on the paper's reference,
both joints 0 -> 10 deg in 3 s, in simulate() (the lockstep graph's step order), in degrees:

    LQR   bits 7   RMS 0.0557 / 0.0639   max 0.0762 / 0.0875   (motor / load)
    LQR   2-5-7    RMS 0.0557 / 0.0639   max 0.0804 / 0.0877
    CTC   bits 7   RMS 9.7e-6 / 7.0e-6   max 5.3e-5 / 5.1e-5
    CTC   2-5-7    RMS 9.8e-6 / 7.0e-6   max 5.3e-5 / 5.1e-5
"""
import math

import control
import numpy as np
import pytest

from dvsa_control.controller import Clutch, Controller
from dvsa_control.registry import make_controller
from dvsa_control.ctc import ComputedTorque
from dvsa_control.errors import DesignError, GainError, WeightError
from dvsa_control.lqr import DEFAULT_Q, DEFAULT_R, LqrServo, design_lqr_servo
from dvsa_control.simulate import metrics, simulate
from dvsa_control.trajectory import CubicTrajectory, Reference, paper_reference
from dvsa_sim import model
from dvsa_sim.actuator import Actuator
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams

P = ActuatorParams()
DT = 1e-3
SWITCHING = ClutchPlan(2, 0.0, ((1.0, 5), (2.0, 7)))  # paper 5.2.2 / 5.3.2
SCENARIOS = {"bits7": ClutchPlan(7), "switching": SWITCHING}
C2 = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])


def deg(x):
    return np.degrees(x)


# -- LQR design ---------------------------------------------------------------------------------
@pytest.mark.parametrize("bits", range(8))
def test_lqr_discrete_closed_loop_is_stable_at_every_bits_level(bits):
    g = design_lqr_servo(P, bits, DEFAULT_Q, DEFAULT_R, DT)
    # Rebuilt here from the model: plant ZOH-sampled, integrator xi += dt (r - C2 q), u = -K q + K_I xi.
    ad, bd = model.zoh(*model.state_space(P, bits), DT)
    phi = np.block([[ad - bd @ g.K, bd @ g.K_I], [-DT * C2, np.eye(2)]])
    radius = np.max(np.abs(np.linalg.eigvals(phi)))
    # < 1 is stability; the integrator poles sit near exp(-92 dt) = 0.912 at every level.
    assert radius < 0.93


@pytest.mark.parametrize("bits", range(1, 8))
def test_underactuated_lqr_is_stable_with_t_in_only(bits):
    g = design_lqr_servo(P, bits, DEFAULT_Q, DEFAULT_R, DT, underactuated=True)
    assert g.K.shape == (1, 4) and g.K_I.shape == (1, 1)
    # The slowest pole is the softest spring's: |z| 0.976 (-24 rad/s) at bits 1, 0.951 at bits 7.
    assert np.max(np.abs(g.poles)) < 0.98


def test_underactuated_lqr_at_bits_0_is_an_error_that_names_the_bits():
    with pytest.raises(DesignError, match=r"bits 0: uncontrollable .*T_in cannot move the load"):
        design_lqr_servo(P, 0, DEFAULT_Q, DEFAULT_R, DT, underactuated=True)


def test_discrete_design_tends_to_the_papers_continuous_lqr_as_dt_shrinks():
    # eq. 23 is lqr(A_hat, B_hat, Q, R); dlqr of the sampled system approaches it like O(dt):
    # 37 % apart at 1 ms (why the design must be discrete at 1 kHz), 4.6 % at 0.1 ms, 0.5 % at 10 us.
    a, b = model.state_space(P, 7)
    a_hat = np.block([[a, np.zeros((4, 2))], [-C2, np.zeros((2, 2))]])
    k_cont, _, _ = control.lqr(a_hat, np.vstack([b, np.zeros((2, 2))]), np.diag(DEFAULT_Q), np.diag(DEFAULT_R))
    diffs = []
    for dt in (1e-3, 1e-4, 1e-5):
        g = design_lqr_servo(P, 7, DEFAULT_Q, DEFAULT_R, dt)
        diffs.append(np.abs(np.hstack([g.K, -g.K_I]) - k_cont).max() / np.abs(k_cont).max())
    assert diffs[2] < 0.01 and diffs[0] > diffs[1] > diffs[2]


@pytest.mark.parametrize("q_weight, r_weight, words", [
    ([1.0] * 5, DEFAULT_R, "Q must have 6 (diagonal) or 36"),
    (np.eye(6) + np.triu(np.ones((6, 6)), 1), DEFAULT_R, "Q must be symmetric"),
    ([1, 1, -1, 1, 1, 1], DEFAULT_R, "Q must be positive semi-definite"),
    ([1, 1, math.nan, 1, 1, 1], DEFAULT_R, "Q must be finite"),
    (DEFAULT_Q, [1.0, 0.0], "R must be positive definite"),
    (DEFAULT_Q, [[1.0, 0.5], [0.0, 1.0]], "R must be symmetric"),
    (DEFAULT_Q, [1.0, 2.0, 3.0], "R must have 2 (diagonal) or 4"),
])
def test_invalid_weights_raise_with_the_problem_and_the_bits(q_weight, r_weight, words):
    with pytest.raises(WeightError, match="LQR design for bits 3") as info:
        design_lqr_servo(P, 3, q_weight, r_weight, DT)
    assert words in str(info.value)


def test_weights_that_leave_the_integrators_unpenalised_give_an_unstable_design_error():
    # Q = 0: the optimum is u = 0, which leaves the rigid-body mode and both integrators at z = 1.
    with pytest.raises(DesignError, match="bits 4"):
        design_lqr_servo(P, 4, np.zeros(6), DEFAULT_R, DT)


def test_answering_the_same_stamp_twice_does_not_integrate_twice():
    servo = LqrServo(P, DT)
    ref, clutch = Reference.hold([0.1, 0.1]), Clutch(7)
    q0 = np.zeros(4)
    servo.update(0.0, q0, ref, clutch)
    first = servo.update(0.001, q0, ref, clutch)
    again = servo.update(0.001, q0, ref, clutch)  # a republished state of the same stamp
    assert np.array_equal(first, again)
    assert servo.xi == pytest.approx([2 * DT * 0.1] * 2)


# -- CTC ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("dt, tolerance", [(1e-3, 0.015), (1e-4, 0.0015)])
def test_ctc_with_exact_estimates_gives_the_second_order_error_response_of_eq_28(dt, tolerance):
    # e'' + kd e' + kp e = 0 with kp = 2500, kd = 100 (critically damped, w = 50 rad/s):
    # e(t) = e0 (1 + w t) exp(-w t). The plant holds each torque for dt, a delay of about dt/2, so the
    # response deviates by about (dt/2) max|e'| = (w dt / 2e) e0 = 0.92 % of e0 at 1 ms (0.09 % at 0.1 ms).
    # Tolerance: 1.5x that. Bits 7 with a loaded spring (the springs' fastest case).
    e0 = np.array([0.01, -0.005])
    hold = CubicTrajectory([0.0], [[0.0, 0.0]])
    r = simulate(ComputedTorque(P, dt=dt), hold, 7, 0.3, dt=dt, initial=[e0[0], 0.0, e0[1], 0.0])
    w = 50.0
    closed_form = np.outer((1 + w * r.t) * np.exp(-w * r.t), e0)
    assert np.max(np.abs(r.error - closed_form) / np.abs(e0)) < tolerance


@pytest.mark.parametrize("kp, kd, words", [
    ([2500.0, -1.0], 100.0, "kp must be finite and > 0"),
    (2500.0, [1.0, 2.0, 3.0], "kd must be a scalar or 2 values"),
    (math.nan, 100.0, "kp must be finite"),
])
def test_invalid_ctc_gains_are_refused(kp, kd, words):
    with pytest.raises(GainError, match=words):
        ComputedTorque(P, kp, kd)


# -- tracking the paper's reference --------------------------------------------------------------
# Bounds are the measured values (module docstring) with ~15 % margin for the LQR and ~2x for the
# CTC, whose error is only the sampled-data residue (~1e-6 rad) and so sensitive to rounding order.
BOUNDS_DEG = {"lqr": (0.07, 0.10), "ctc": (3e-5, 1e-4)}  # (RMS, max) per joint


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("kind", ["lqr", "ctc"])
def test_both_controllers_track_the_papers_cubic(kind, scenario):
    r = simulate(make_controller(kind, P, DT), paper_reference(), SCENARIOS[scenario], 3.0)
    m = metrics(r)
    rms_bound, max_bound = BOUNDS_DEG[kind]
    assert np.all(deg(m.rms_error) < rms_bound) and np.all(deg(m.max_error) < max_bound), (m.rms_error, m.max_error)
    assert np.all(np.abs(r.u) < P.torque_limit)  # never saturated: < 0.4 N*m needed
    assert r.bits[[0, 999, 1000, 1999, 2000, 3000]].tolist() == (
        [7] * 6 if scenario == "bits7" else [2, 2, 5, 5, 7, 7])


def test_lqr_stiffness_switch_steps_the_torque_by_less_than_half_a_newton_metre():
    # With xi carried over, the switch steps u by the gain change acting on the state,
    # -(K_new - K_old) q + (K_I,new - K_I,old) xi; at these weights each level's integrator balances the
    # same position feedback, so the two nearly cancel: measured 0.18 N*m at 1 s and 0.34 N*m at 2 s
    # (1 % of the 35 N*m limit). Dropping xi instead would step u by ~K q ~ 50 N*m (saturated).
    r = simulate(make_controller("lqr", P, DT), paper_reference(), SWITCHING, 3.0)
    jumps = np.abs(np.diff(r.u, axis=0))
    assert jumps[[999, 1999]].max() < 0.5
    # The plant's answer decays at the servo's poles (>= 90 rad/s): 0.07 N*m a step right after the
    # switch, and away from the switches the command changes by < 1.2e-4 N*m a step (smooth tracking).
    assert jumps[1000:1005].max() < 0.1
    assert np.delete(jumps, np.r_[990:1100, 1990:2100], axis=0).max() < 1e-3


def test_ctc_torque_changes_at_a_switch_only_by_the_spring_torque_the_switch_releases():
    # 2 -> 5 disengages spring 1 (2 K0), which carried N 2 K0 (delta - phi_1); the springs that engage
    # store phi = delta (eq. 3) and start unloaded. CTC's K_hat theta - c follows the plant exactly,
    # so its command drops by the released torque (to 0.5 % + the smooth change of one step, 1e-3 N*m).
    # Motor to 10 deg, load to 5 deg: the springs are loaded (the deflection-* scenarios).
    ref = paper_reference(load_angle=math.radians(5.0))
    r = simulate(make_controller("ctc", P, DT), ref, SWITCHING, 3.0)
    act = Actuator(P, DT, bits=2)
    act.q = r.q[999].copy()
    released = act.spring_torque  # spring 1 alone at bits 2, phi_1 = 0 since t = 0
    jump = r.u[1000] - r.u[999]
    assert abs(released) > 1.0  # the case is not trivial
    assert jump == pytest.approx([-released, released], rel=0.005, abs=1e-3)
    # On the paper's reference both joints move together, nothing is released: no jump at all.
    r = simulate(make_controller("ctc", P, DT), paper_reference(), SWITCHING, 3.0)
    assert np.abs(np.diff(r.u, axis=0))[[999, 1999]].max() < 1e-4


# -- underactuated --------------------------------------------------------------------------------
# Measured, load joint only (the motor is free to lead): LQR RMS 0.100 / 0.113 deg, max 0.140 / 0.161
# deg (bits 7 / switching); CTC on the flat output RMS 4.3e-4 / 1.4e-3 deg, max 2.8e-3 / 9.1e-3 deg.
UNDER_BOUNDS_DEG = {"lqr": (0.13, 0.19), "ctc": (2e-3, 0.012)}


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("kind", ["lqr", "ctc"])
def test_underactuated_controllers_track_the_load_with_t_in_alone(kind, scenario):
    r = simulate(make_controller(kind, P, DT, underactuated=True), paper_reference(), SCENARIOS[scenario], 3.0)
    m = metrics(r)
    assert np.all(r.u[:, 1] == 0.0)
    rms_bound, max_bound = UNDER_BOUNDS_DEG[kind]
    assert deg(m.rms_error[1]) < rms_bound and deg(m.max_error[1]) < max_bound, (m.rms_error, m.max_error)


@pytest.mark.parametrize("kind", ["lqr", "ctc"])
def test_underactuated_at_bits_0_warns_once_holds_zero_torque_and_recovers(kind):
    warnings: list[str] = []
    c = make_controller(kind, P, DT, underactuated=True)
    c.warn = warnings.append
    plan = ClutchPlan(0, 0.0, ((0.5, 7),))
    r = simulate(c, paper_reference(duration=2.0), plan, 3.0)
    assert len(warnings) == 1 and "bits 0" in warnings[0] and "cannot move the load" in warnings[0]
    assert np.all(r.u[:500] == 0.0)
    assert deg(abs(r.error[-1, 1])) < 0.01  # engaged at 0.5 s, settled on 10 deg by 3 s


# -- the shared interface ------------------------------------------------------------------------
def test_both_controllers_implement_the_controller_protocol():
    for kind in ("lqr", "ctc"):
        for underactuated in (False, True):
            assert isinstance(make_controller(kind, P, DT, underactuated=underactuated), Controller)


@pytest.mark.parametrize("old, new", [(0, 7), (7, 2), (2, 5), (5, 7), (3, 0)])
def test_clutch_switch_mirrors_the_plants_eq_3(old, new):
    act = Actuator(P, DT, bits=old)
    act.reset([0.03, -0.01])
    act.set_bits(3 if old == 0 else 0)
    act.q[0] += 0.02  # springs engaged before the switch now carry a deflection
    act.set_bits(old)
    mine = Clutch(act.bits, act.phi.copy()).switched(new, act.deflection)
    act.set_bits(new)
    assert mine.bits == act.bits and np.array_equal(mine.phi, act.phi)
