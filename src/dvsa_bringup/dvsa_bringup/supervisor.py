"""The orchestrator's own ROS node: sees who is up, calls the graph's services, sends references."""
from __future__ import annotations

import time
from typing import Any

import rclpy
from dvsa_interfaces.msg import ActuatorState, IdentificationResult
from dvsa_interfaces.srv import ScheduleStiffness, SetStiffness
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from dvsa_sim import names, qos
from dvsa_sim.model import JOINTS
from dvsa_sim.rosutil import from_ns, make_executor, to_ns

from .graph import Graph, NodeStartError, wait_for
from .scenarios import Scenario


class Supervisor:
    """A node in the orchestrator's process, spun in bounded slices by whoever waits."""

    def __init__(self, graph: Graph) -> None:
        self.graph = graph
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=[])
        self.node = Node("dvsa_orchestrator", namespace=names.NAMESPACE, context=self.context)
        self.executor = make_executor(self.context)
        self.executor.add_node(self.node)
        self.sim_time = -1.0
        self.results: list[IdentificationResult] = []
        self.node.create_subscription(ActuatorState, names.ACTUATOR_STATE, self._on_state, qos.STREAM)
        self.node.create_subscription(IdentificationResult, names.IDENTIFICATION, self.results.append, qos.RESULTS)
        self._reference_pub = self.node.create_publisher(JointTrajectory, names.REFERENCE, qos.LATCHED)

    def _on_state(self, msg: ActuatorState) -> None:
        self.sim_time = to_ns(msg.header.stamp) * 1e-9

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def wait(self, condition: Any, timeout: float, what: str) -> None:
        wait_for(condition, timeout, what, self.graph, self.spin)

    # -- who is up ------------------------------------------------------------------------------
    def node_up(self, name: str) -> bool:
        return (name, names.NAMESPACE) in self.node.get_node_names_and_namespaces()

    def subscribed(self, topic: str, count: int = 1) -> bool:
        return self.node.count_subscribers(f"{names.NAMESPACE}/{topic}") >= count

    def node_subscribes(self, node: str, topics: tuple[str, ...]) -> bool:
        try:
            subs = {t for t, _ in self.node.get_subscriber_names_and_types_by_node(node, names.NAMESPACE)}
        except Exception:  # noqa: BLE001 - the node is not known to the graph yet
            return False
        return all(f"{names.NAMESPACE}/{t}" in subs for t in topics)

    def wait_nodes(self, node_names: list[str], timeout: float = 30.0) -> None:
        for name in node_names:
            self.wait(lambda n=name: self.node_up(n), timeout, f"node /dvsa/{name} to appear")

    # -- services -------------------------------------------------------------------------------
    def call(self, srv_type: Any, name: str, timeout: float = 15.0, **fields: Any) -> Any:
        client = self.node.create_client(srv_type, name)
        try:
            self.wait(client.service_is_ready, timeout, f"service /dvsa/{name}")
            future = client.call_async(srv_type.Request(**fields))
            self.wait(future.done, timeout, f"an answer from /dvsa/{name}")
            reply = future.result()
        finally:
            self.node.destroy_client(client)
        if hasattr(reply, "success") and not reply.success:
            raise NodeStartError(f"/dvsa/{name} refused: {reply.message}")
        return reply

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def prepare(self, scenario: Scenario, start: float) -> None:
        """Set the scenario's bits, its schedule (times relative to ``start``) and its reference."""
        self.call(SetStiffness, names.SET_STIFFNESS, bits=scenario.bits)
        if scenario.schedule:
            self.call(ScheduleStiffness, names.SCHEDULE_STIFFNESS,
                      times=[start + t for t, _ in scenario.schedule], bits=[b for _, b in scenario.schedule])
        self._reference_pub.publish(reference_message(scenario, start))

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        if self.context.ok():
            rclpy.shutdown(context=self.context)

    def __enter__(self) -> "Supervisor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def reference_message(scenario: Scenario, start: float) -> JointTrajectory:
    msg = JointTrajectory(joint_names=list(JOINTS))
    from_ns(int(round(start * 1e9)), msg.header.stamp)
    for wp in scenario.trajectory:
        point = JointTrajectoryPoint(positions=list(wp.position), velocities=list(wp.velocity))
        point.time_from_start.sec, point.time_from_start.nanosec = divmod(int(round(wp.time * 1e9)), 1_000_000_000)
        msg.points.append(point)
    return msg


def wall_bound(sim_seconds: float) -> float:
    """A generous wall-clock bound for ``sim_seconds`` of lockstep or realtime graph time."""
    return 60.0 + 30.0 * sim_seconds


def monotonic() -> float:
    return time.monotonic()
