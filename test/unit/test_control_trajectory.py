"""Cubic trajectory planning (paper 5.2) and the reference a controller holds (pure, no ROS)."""
import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

from dvsa_control.controller import ReferenceHolder
from dvsa_control.errors import (MismatchedLengthError, NonFiniteError, NonIncreasingTimeError, TrajectoryError,
                                 UnknownJointError)
from dvsa_control.trajectory import PAPER_ANGLE, CubicTrajectory, cubic, paper_reference


def poly(a: np.ndarray, s: float) -> tuple[float, float]:
    return a[0] + a[1] * s + a[2] * s**2 + a[3] * s**3, a[1] + 2 * a[2] * s + 3 * a[3] * s**2


@pytest.mark.parametrize("t0, q0, v0, t1, q1, v1", [(0, 0, 0, 3, PAPER_ANGLE, 0), (1.5, -0.2, 0.4, 2.0, 0.3, -1.0)])
def test_cubic_hits_its_endpoints_and_velocities_to_1e_12(t0, q0, v0, t1, q1, v1):
    a = cubic(t0, q0, v0, t1, q1, v1)
    assert np.allclose(poly(a, 0.0), (q0, v0), atol=1e-12)
    assert np.allclose(poly(a, t1 - t0), (q1, v1), atol=1e-12)


def test_paper_cubic_is_3_delta_s2_minus_2_delta_s3_with_peak_speed_at_mid_time():
    ref = paper_reference()
    pos, vel, acc = ref.sample(1.5)
    assert pos == pytest.approx([PAPER_ANGLE / 2] * 2, abs=1e-15)
    assert vel == pytest.approx([1.5 * PAPER_ANGLE / 3.0] * 2, rel=1e-12)  # 1.5 delta / T
    assert acc == pytest.approx([0.0, 0.0], abs=1e-12)
    assert ref.reference(1.0).jerk == pytest.approx([-12 * PAPER_ANGLE / 27] * 2, rel=1e-12)


def test_trajectory_holds_first_point_before_and_last_point_after_at_rest():
    traj = CubicTrajectory([0.5, 1.0, 2.0], [[0, 0], [0.1, -0.1], [0.2, 0.3]], [[0, 0], [0.2, 0.1], [0, 0]])
    for t, expect in ((-1.0, [0, 0]), (0.4999, [0, 0]), (2.0, [0.2, 0.3]), (9.0, [0.2, 0.3])):
        pos, vel, acc = traj.sample(t)
        assert pos.tolist() == pytest.approx(expect) and vel.tolist() == [0, 0] and acc.tolist() == [0, 0]
    # The first waypoint itself is the first segment's start: its position, velocity and 2 a2.
    pos, vel, acc = traj.sample(0.5)
    assert pos.tolist() == [0, 0] and vel.tolist() == [0, 0] and acc == pytest.approx(2 * traj.coeffs[0][2], abs=1e-12)
    # Interior waypoints are hit with their velocities, from either side (C1 continuity).
    for eps in (-1e-9, 1e-9):
        pos, vel, _ = traj.sample(1.0 + eps)
        assert pos == pytest.approx([0.1, -0.1], abs=1e-8) and vel == pytest.approx([0.2, 0.1], abs=1e-7)


def test_columns_follow_joint_names_in_any_order():
    traj = CubicTrajectory([0, 1], [[1.0, 2.0], [3.0, 4.0]], joint_names=["load", "motor"])
    assert traj.sample(5.0)[0].tolist() == [4.0, 3.0]  # [motor, load]


@pytest.mark.parametrize("kwargs, error, words", [
    (dict(times=[0, 1], positions=[[0, 0]]), MismatchedLengthError, "1 rows of positions for 2"),
    (dict(times=[0, 1], positions=[[0, 0], [1]]), MismatchedLengthError, "positions[1] has 1 entries"),
    (dict(times=[0, 1], positions=[[0, 0], [1, 1]], velocities=[[0, 0]]), MismatchedLengthError, "velocities"),
    (dict(times=[0, 1, 1], positions=[[0, 0]] * 3), NonIncreasingTimeError, "times[2] = 1.0 s <= times[1]"),
    (dict(times=[2, 1], positions=[[0, 0]] * 2), NonIncreasingTimeError, "strictly increasing"),
    (dict(times=[-1, 1], positions=[[0, 0]] * 2), NonIncreasingTimeError, "negative"),
    (dict(times=[0, 1], positions=[[0, 0]] * 2, joint_names=["motor", "elbow"]), UnknownJointError, "'elbow'"),
    (dict(times=[0, 1], positions=[[0, 0]] * 2, joint_names=["motor", "motor"]), UnknownJointError, "exactly once"),
    (dict(times=[0, 1], positions=[[0, 0], [math.nan, 0]]), NonFiniteError, "positions must be finite"),
    (dict(times=[0, math.inf], positions=[[0, 0]] * 2), NonFiniteError, "times must be finite"),
    (dict(times=[], positions=[]), MismatchedLengthError, "at least one waypoint"),
])
def test_invalid_trajectories_raise_named_errors_that_say_what_is_wrong(kwargs, error, words):
    with pytest.raises(error) as info:
        CubicTrajectory(**kwargs)
    assert words in str(info.value)
    assert isinstance(info.value, TrajectoryError)


def message(names, points):
    return SimpleNamespace(joint_names=names, points=[
        SimpleNamespace(time_from_start=SimpleNamespace(sec=int(t), nanosec=int(round((t % 1) * 1e9))),
                        positions=p, velocities=v) for t, p, v in points])


def test_from_a_joint_trajectory_message_with_empty_velocities_meaning_zero():
    traj = CubicTrajectory.from_message(message(["motor", "load"], [(0, [0, 0], []), (2.5, [0.1, 0.2], [])]))
    assert traj.times.tolist() == [0.0, 2.5]
    assert traj.sample(1.25)[0] == pytest.approx([0.05, 0.1])


def test_a_message_with_mismatched_point_lengths_is_refused():
    with pytest.raises(MismatchedLengthError, match=r"points\[1\].positions has 1 entries for 2 joint_names"):
        CubicTrajectory.from_message(message(["motor", "load"], [(0, [0, 0], []), (1, [0.1], [])]))


def test_reference_holder_holds_the_first_measured_position_then_starts_on_the_next_sample():
    holder = ReferenceHolder()
    assert holder.sample(0.0, [0.3, 0.0, -0.1, 0.0]).position.tolist() == [0.3, -0.1]
    assert holder.sample(0.1, [0.5, 0.0, 0.5, 0.0]).position.tolist() == [0.3, -0.1]  # still the first
    holder.set(paper_reference(), None)  # stamp zero: start at the next sample
    assert holder.sample(2.0, [0.0] * 4).position.tolist() == [0.0, 0.0]
    assert holder.sample(3.5, [0.0] * 4).position == pytest.approx([PAPER_ANGLE / 2] * 2)


def test_starting_from_prepends_the_measured_state_so_one_point_is_a_cubic_move():
    one = CubicTrajectory([1.0], [[0.2, -0.1]])
    moved = one.starting_from([0.05, 0.0], [0.1, -0.2])
    assert moved.times.tolist() == [0.0, 1.0]
    pos, vel, _ = moved.sample(1e-12)  # just inside the first segment: the measured state, no step
    assert pos == pytest.approx([0.05, 0.0], abs=1e-12) and vel == pytest.approx([0.1, -0.2], abs=1e-9)
    pos, vel, _ = moved.sample(1.0)
    assert pos.tolist() == pytest.approx([0.2, -0.1]) and vel.tolist() == [0.0, 0.0]
    # The cubic from (0.05, 0.1 rad/s) to (0.2, 0) over 1 s, at mid time: 0.05 + 0.1 s + a2 s^2 + a3 s^3.
    a = cubic(0.0, 0.05, 0.1, 1.0, 0.2, 0.0)
    assert moved.sample(0.5)[0][0] == pytest.approx(poly(a, 0.5)[0], abs=1e-12)
    # Started late (at 0.4 s) it starts there; a first point at 0, or a start past it, leaves it as it is.
    assert one.starting_from([0, 0], [0, 0], at=0.4).times.tolist() == [0.4, 1.0]
    assert one.starting_from([0, 0], [0, 0], at=1.5) is one
    assert paper_reference().starting_from([0.3, 0.3], [0, 0]) is not None
    assert paper_reference().starting_from([0.3, 0.3], [0, 0]).times.tolist() == [0.0, 3.0]


def test_reference_holder_starts_a_one_point_reference_from_the_measured_state_at_its_start_time():
    holder = ReferenceHolder()
    q = [0.05, 0.2, -0.02, -0.1]  # theta_m, theta_m', theta_L, theta_L' [rad, rad/s]
    holder.sample(0.0, q)
    holder.set(CubicTrajectory([1.0], [[0.3, 0.3]]), 2.0)  # starts at t = 2 s on the graph clock
    before = holder.sample(1.5, [0.1, 0.0, 0.1, 0.0])
    assert before.position.tolist() == [0.05, -0.02]  # the hold in force until the start time
    at_start = holder.sample(2.0, q)
    assert at_start.position == pytest.approx([0.05, -0.02], abs=1e-12)  # no step: where the joints are
    assert at_start.velocity == pytest.approx([0.2, -0.1], abs=1e-12)    # and how they move
    assert holder.sample(3.0, q).position == pytest.approx([0.3, 0.3], abs=1e-12)
    assert holder.active is not None and holder.active.times.tolist() == [0.0, 1.0]


def test_simulate_a_one_point_reference_is_a_smooth_move_and_a_step_is_not():
    from dvsa_control.registry import make_controller
    from dvsa_control.simulate import simulate
    from dvsa_sim.model import ActuatorParams

    params, target = ActuatorParams(), math.radians(10.0)
    one = simulate(make_controller("ctc", params, 1e-3), CubicTrajectory([1.0], [[target, target]]), 7, 2.0,
                   params, initial=(0.05, 0.0, 0.05, 0.0))
    assert one.reference[0] == pytest.approx([0.05, 0.05], abs=1e-12)  # starts where the joints are
    assert one.q[-1, [0, 2]] == pytest.approx([target, target], abs=1e-4)
    # The move needs I_L a + B_L v <= 0.02 * 0.75 + 0.1 * 0.19 = 0.034 N*m (a = 6 dq / T^2, v = 1.5 dq / T,
    # dq = 0.1245 rad, T = 1 s); 0.05 N*m leaves room for the spring and motor terms.
    assert np.abs(one.u).max() < 0.05
    assert np.abs(one.error).max() < 1e-4  # exact model: CTC tracks to rounding of the ZOH
    # The old behaviour (the target held from t = 0) is a step: over 100 times the torque.
    step = simulate(make_controller("ctc", params, 1e-3), CubicTrajectory([0.0], [[target, target]]), 7, 2.0,
                    params, initial=(0.05, 0.0, 0.05, 0.0))
    assert np.abs(step.u).max() > 100 * np.abs(one.u).max()


def test_scenario_files_follow_the_topic_rule_one_waypoint_minimum_degrees_named_so(tmp_path):
    from dvsa_bringup import scenarios

    def scenario(points: str) -> str:
        return ("scenarios:\n  a:\n    controller: lqr\n    duration: 2\n    stiffness: {bits: 7}\n"
                f"    trajectory: {points}\n")

    f = tmp_path / "s.yaml"
    f.write_text(scenario("[{time: 1.0, motor_deg: 5.0, load_deg: -5.0, load_velocity_deg_s: 0.0}]"))
    (wp,) = scenarios.load_file(f)[0]["a"].trajectory
    assert wp.time == 1.0 and wp.position == pytest.approx((math.radians(5.0), math.radians(-5.0)), rel=1e-15)
    for points, words in (("[{time: 1.0, motor: 5.0, load: 5.0}]", "'motor', 'load' renamed to 'motor_deg', 'load_deg'"),
                          ("[{time: 0, motor_deg: 0, load_deg: 0, motor_velocity: 1}]", "renamed to 'motor_velocity_deg_s'"),
                          ("[]", "at least 1 waypoint"), ("[{time: 1.0, motor_deg: 5.0}]", "needs load_deg"),
                          ("[{time: -1, motor_deg: 0, load_deg: 0}]", "negative")):
        f.write_text(scenario(points))
        with pytest.raises(scenarios.ScenarioError, match=re.escape(words)):
            scenarios.load_file(f)
    # The shipped files read under the rule (their waypoints in degrees, converted to radians).
    shipped, _ = scenarios.load_file()
    assert shipped["paper-lqr-bits7"].trajectory[-1].position == pytest.approx((PAPER_ANGLE, PAPER_ANGLE), rel=1e-15)
