"""A user's own client against separately started nodes in realtime: default-QoS references work."""
from __future__ import annotations

import math

import pytest
from builtin_interfaces.msg import Duration
from conftest import spin_until
from dvsa_interfaces.srv import SetStiffness
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState
from test_processes import WAIT, start, stop
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from dvsa_common import names, qos
from dvsa_common.rosutil import make_executor

TARGET = math.radians(2.0)


def trajectory(points: list[tuple[float, float]]) -> JointTrajectory:
    msg = JointTrajectory(joint_names=["motor", "load"])  # stamp 0: start on receipt
    for t, angle in points:
        sec = int(t)
        msg.points.append(JointTrajectoryPoint(positions=[angle, angle], velocities=[0.0, 0.0],
                                               time_from_start=Duration(sec=sec, nanosec=int((t - sec) * 1e9))))
    return msg


@pytest.mark.parametrize("controller, durability", [
    ("lqr_controller", DurabilityPolicy.VOLATILE), ("ctc_controller", DurabilityPolicy.VOLATILE),
    ("ctc_controller", DurabilityPolicy.TRANSIENT_LOCAL), ("mpc_controller", DurabilityPolicy.VOLATILE)])
def test_a_reference_from_a_plain_publisher_is_tracked_in_realtime(ros_context, controller, durability):
    procs = [start("plant"), start("clutch_manager"), start(controller)]
    node = Node("user_client", namespace=names.NAMESPACE, context=ros_context)
    executor = make_executor(ros_context)
    executor.add_node(node)
    joints: list[JointState] = []
    node.create_subscription(JointState, names.JOINT_STATES, joints.append, qos.STREAM)
    # What a user types: default QoS (reliable, volatile, depth 10), or a latched publisher.
    pub = node.create_publisher(JointTrajectory, names.REFERENCE, QoSProfile(depth=10, durability=durability))
    try:
        client = node.create_client(SetStiffness, names.SET_STIFFNESS)
        assert spin_until(executor, client.service_is_ready, WAIT)
        future = client.call_async(SetStiffness.Request(bits=7))
        assert spin_until(executor, future.done, WAIT) and future.result().success
        assert spin_until(executor, lambda: pub.get_subscription_count() >= 1, WAIT), "controller never matched"
        assert spin_until(executor, lambda: len(joints) > 500, WAIT)
        pub.publish(trajectory([(0.0, 0.0), (0.5, TARGET)]))
        n = len(joints)
        assert spin_until(executor, lambda: len(joints) > n + 1500, WAIT)  # 1.5 s at 1 kHz
        final = joints[-1].position
        # Tracked to the target: the move ended 1 s ago; 0.1 deg is far above both controllers' lag.
        assert abs(final[0] - TARGET) < math.radians(0.1) and abs(final[1] - TARGET) < math.radians(0.1), final
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        for p in reversed(procs):
            stop(p)
