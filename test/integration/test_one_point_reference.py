"""A one-point reference is a smooth move from where the joints are (as JointTrajectoryController).

Plant, clutch_manager and ctc_controller run as separate processes in realtime, as a user starts
them; a user's default-QoS publisher (reliable, volatile, depth 10) sends one point at
``time_from_start`` = 1 s with stamp 0. Before issue 12 this held the point from the first sample
on: a step, which under host load drove CTC to +-35 N*m. Now the controller starts a cubic from the
measured state at the next joint state, so the joints reach the point in 1 s with the torque
the move needs.
"""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Duration
from conftest import spin_until
from dvsa_interfaces.srv import SetStiffness
from rclpy.node import Node
from sensor_msgs.msg import JointState
from test_processes import WAIT, start, stop
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from dvsa_common import names, qos
from dvsa_common.rosutil import make_executor

TARGET = math.radians(5.0)   # [rad], both joints
MOVE_TIME = 1.0              # [s], the point's time_from_start
# The cubic from rest over dq = 5 deg in T = 1 s peaks at a = 6 dq / T^2 = 0.52 rad/s^2 and
# v = 1.5 dq / T = 0.13 rad/s; with I_L = 0.02, B_L = 0.1 (config/dvsa.yaml) the load needs
# 0.02 * 0.52 + 0.1 * 0.13 = 0.024 N*m, the motor less (I_m = 0.005, B_m = 0.05, no deflection).
# 2 N*m is 80 times that: room for CTC's PD answering late states on this 2-core host (a 20 ms
# stall at 0.13 rad/s is 2.6 mrad of error), and under a twentieth of the +-35 N*m of the step.
TORQUE_BOUND = 2.0           # [N*m]
# A step shows in the reference itself: 5 deg between two 1 ms samples. The cubic moves at most
# v * dt = 0.13 mrad per step; 1 mrad per step bounds that with margin.
MAX_REFERENCE_STEP = 1e-3    # [rad per 1 ms sample]


def one_point(angle: float, seconds: float) -> JointTrajectory:
    msg = JointTrajectory(joint_names=["motor", "load"])  # stamp 0: start at the next joint state
    sec = int(seconds)
    msg.points.append(JointTrajectoryPoint(positions=[angle, angle],
                                           time_from_start=Duration(sec=sec, nanosec=int((seconds - sec) * 1e9))))
    return msg


def test_one_point_at_one_second_moves_smoothly_from_the_measured_state(ros_context):
    procs = [start("plant"), start("clutch_manager"), start("ctc_controller")]
    node = Node("user_client", namespace=names.NAMESPACE, context=ros_context)
    executor = make_executor(ros_context)
    executor.add_node(node)
    joints: list[JointState] = []
    desired: list[JointState] = []
    node.create_subscription(JointState, names.JOINT_STATES, joints.append, qos.STREAM)
    node.create_subscription(JointState, names.DESIRED, desired.append, qos.STREAM)
    pub = node.create_publisher(JointTrajectory, names.REFERENCE, 10)  # what a user types
    try:
        client = node.create_client(SetStiffness, names.SET_STIFFNESS)
        assert spin_until(executor, client.service_is_ready, WAIT)
        future = client.call_async(SetStiffness.Request(bits=7))
        assert spin_until(executor, future.done, WAIT) and future.result().success
        assert spin_until(executor, lambda: pub.get_subscription_count() >= 1, WAIT), "controller never matched"
        assert spin_until(executor, lambda: len(joints) > 500 and len(desired) > 500, WAIT)
        before = np.array(joints[-1].position)
        n_joints, n_desired = len(joints), len(desired)
        pub.publish(one_point(TARGET, MOVE_TIME))
        assert spin_until(executor, lambda: len(joints) > n_joints + 2000, WAIT)  # 2 s at 1 kHz
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        outputs = [stop(p) for p in reversed(procs)]
    ctc_log = outputs[0][1]
    assert "reference: 1 waypoints over 1 s, from the next joint state" in ctc_log, ctc_log[-2000:]

    def stamp(m: JointState) -> int:
        return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec

    ref = np.array([m.position for m in desired[n_desired - 1:]])
    ref_t = np.array([stamp(m) for m in desired[n_desired - 1:]])
    moving = np.flatnonzero(np.abs(ref - ref[0]).max(axis=1) > 1e-9)
    assert moving.size, "the reference never moved"
    first = moving[0]
    # The move starts where the joints were (they held still before it: within 0.05 deg) ...
    assert np.abs(ref[first] - before).max() < math.radians(0.05), (ref[first], before)
    # ... without a step between samples, per ms of stamp (a lost sample doubles the allowed change).
    steps = np.abs(np.diff(ref[first - 1:], axis=0)).max(axis=1) / np.maximum(np.diff(ref_t[first - 1:]) * 1e-6, 1.0)
    assert steps.max() < MAX_REFERENCE_STEP, f"reference step {steps.max():.3g} rad/ms"
    # ... and it ends at the point 1 s later (to 0.1 deg: far above CTC's lag here).
    final = np.array(joints[-1].position)
    assert np.abs(final - TARGET).max() < math.radians(0.1), np.degrees(final)
    effort = np.array([m.effort for m in joints[n_joints:]])
    print(f"\npeak applied torque during the move: {np.abs(effort).max(axis=0)} N*m (bound {TORQUE_BOUND})")
    assert np.abs(effort).max() < TORQUE_BOUND
