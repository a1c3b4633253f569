"""Plant + clutch manager + controller in one process (EventsExecutor, lockstep) against simulate().

The reference and the stiffness schedule are in place before the plant starts, with the
reference starting at T0 = 0.5 s of sim time: until then the plant rests at zero with zero torque
(both controllers hold the first measured position exactly), so from T0 on the graph must repeat
the no-ROS baseline step for step. The contract allows the graph 5 % more RMS error.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from conftest import spin_until
from dvsa_interfaces.srv import ScheduleStiffness
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from dvsa_control.registry import make_controller
from dvsa_control.controller_node import ControllerNode
from dvsa_control.simulate import simulate
from dvsa_control.trajectory import PAPER_ANGLE, paper_reference
from dvsa_common import names, qos
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.clutch_manager_node import ClutchManagerNode
from dvsa_sim.model import ActuatorParams
from dvsa_sim.plant_node import PlantNode
from dvsa_common.rosutil import from_ns, make_executor, to_ns

WAIT = 60.0          # wall seconds for a whole run: lockstep does ~3.5 k steps in well under 5 s here
T0_NS = 500_000_000  # reference start on the graph clock [ns]
DT_NS = 1_000_000
SWITCHES = ((1.0, 5), (2.0, 7))  # the paper's 2 -> 5 -> 7 at 1 s and 2 s of the reference


def paper_message(start_ns: int) -> JointTrajectory:
    msg = JointTrajectory(joint_names=["motor", "load"])
    from_ns(start_ns, msg.header.stamp)
    for t, angle in ((0, 0.0), (3, PAPER_ANGLE)):
        msg.points.append(JointTrajectoryPoint(positions=[angle, angle], velocities=[0.0, 0.0],
                                               time_from_start=Duration(sec=t)))
    return msg


class Graph:
    """Controller, clutch manager and a probe first; the plant last, once inputs are in place."""

    def __init__(self, context: Any) -> None:
        self.context = context
        self.executor = make_executor(context)
        self.nodes: list[Any] = []
        self.joints: dict[int, np.ndarray] = {}
        self.latest = -1  # newest joint state stamp [ns]
        self.commands: dict[int, np.ndarray] = {}
        self.probe = self.add(Node("control_probe", namespace=names.NAMESPACE, context=context))
        self.probe.create_subscription(JointState, names.JOINT_STATES, self._on_joint, qos.STREAM)
        self.probe.create_subscription(JointState, names.TORQUE_COMMAND, self._on_command, qos.STREAM)
        self.ref_pub = self.probe.create_publisher(JointTrajectory, names.REFERENCE, qos.LATCHED)

    def add(self, node: Any) -> Any:
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def remove(self, node: Any) -> None:
        self.executor.remove_node(node)
        self.nodes.remove(node)
        # EventsExecutor may still hold events of the removed node: let them run before destroying it.
        for _ in range(5):
            self.executor.spin_once(timeout_sec=0.01)
        node.destroy_node()

    def _on_joint(self, msg: JointState) -> None:
        self.latest = max(self.latest, to_ns(msg.header.stamp))
        self.joints[to_ns(msg.header.stamp)] = np.array([msg.position[0], msg.velocity[0], msg.position[1], msg.velocity[1]])

    def _on_command(self, msg: JointState) -> None:
        self.commands[to_ns(msg.header.stamp)] = np.array(msg.effort)

    def controller(self, kind: str, **params: Any) -> ControllerNode:
        overrides = [Parameter("use_sim_time", value=True)] + [Parameter(k, value=v) for k, v in params.items()]
        return self.add(ControllerNode(kind, context=self.context, parameter_overrides=overrides))

    def start(self, bits: int, schedule: tuple[tuple[float, int], ...] = ()) -> PlantNode:
        manager = self.add(ClutchManagerNode(context=self.context, parameter_overrides=[
            Parameter("use_sim_time", value=True), Parameter("initial_bits", value=bits),
            Parameter("learn_timeout", value=0.05)]))  # no plant yet: adopt initial_bits at once
        self.ref_pub.publish(paper_message(T0_NS))
        if schedule:
            client = self.probe.create_client(ScheduleStiffness, names.SCHEDULE_STIFFNESS)
            assert spin_until(self.executor, client.service_is_ready, WAIT)
            future = client.call_async(ScheduleStiffness.Request(
                times=[T0_NS * 1e-9 + t for t, _ in schedule], bits=[b for _, b in schedule]))
            assert spin_until(self.executor, future.done, WAIT) and future.result().success, future.result()
        controllers = [n for n in self.nodes if isinstance(n, ControllerNode)]
        assert spin_until(self.executor, lambda: manager.plan is not None and all(
            c.loop.holder.trajectory is not None and c.loop.plan is not None and len(c.loop.plan.schedule) == len(schedule)
            for c in controllers), WAIT)
        return self.add(PlantNode(context=self.context, parameter_overrides=[
            Parameter("mode", value="lockstep"), Parameter("initial_bits", value=bits),
            Parameter("lockstep_timeout", value=0.2)]))

    def run_until(self, stamp_ns: int) -> None:
        assert spin_until(self.executor, lambda: self.latest >= stamp_ns, WAIT), \
            f"graph reached only {self.latest * 1e-9:.3f} s of {stamp_ns * 1e-9:.3f} s in {WAIT} s"

    def trace(self, steps: int) -> np.ndarray:
        """States at T0 + k dt, k = 0..steps (every stamp must be there)."""
        return np.array([self.joints[T0_NS + k * DT_NS] for k in range(steps + 1)])

    def close(self) -> None:
        # Newest first: the plant (added last) stops publishing before its listeners go away.
        for node in reversed(list(self.nodes)):
            if hasattr(node, "close"):
                node.close()
            self.remove(node)
        self.executor.shutdown(timeout_sec=1.0)


@pytest.fixture
def graph(ros_context):
    g = Graph(ros_context)
    yield g
    g.close()


def rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(x**2, axis=0))


@pytest.mark.parametrize("kind, scenario, underactuated", [
    ("lqr", "bits7", False), ("lqr", "switching", False), ("ctc", "bits7", False), ("ctc", "switching", False),
    ("lqr", "switching", True), ("ctc", "switching", True)])
def test_graph_tracks_the_paper_cubic_like_the_no_ros_simulation(graph, kind, scenario, underactuated):
    bits, schedule = (7, ()) if scenario == "bits7" else (2, SWITCHES)
    graph.controller(kind, underactuated=underactuated)
    plant = graph.start(bits, schedule)
    steps = 3000
    graph.run_until(T0_NS + steps * DT_NS)
    q = graph.trace(steps)
    ref = paper_reference()
    baseline = simulate(make_controller(kind, ActuatorParams(), 1e-3, underactuated=underactuated), ref,
                        ClutchPlan(bits, 0.0, schedule), 3.0)
    err_graph = q[:, [0, 2]] - baseline.reference
    # Everything before T0 was an exact rest: the graph starts where the baseline starts.
    assert np.all(graph.trace(0) == 0.0)
    assert np.all(rms(err_graph) <= 1.05 * rms(baseline.error)), (rms(err_graph), rms(baseline.error))
    # Lockstep is deterministic and uses the same arithmetic: in practice the traces agree to rounding.
    assert np.max(np.abs(q - baseline.q)) < 1e-9
    assert plant.plant.stale == 0 and plant.rejected == 0


@pytest.mark.parametrize("first, second", [("lqr", "ctc"), ("ctc", "lqr")])
def test_one_controller_drops_in_for_the_other_mid_run(graph, first, second):
    # Same topics, same behaviour: replacing the node mid-trajectory keeps the plant stepping and tracking.
    node = graph.controller(first)
    graph.start(7)
    graph.run_until(T0_NS + 1500 * DT_NS)
    graph.remove(node)
    swap = (graph.latest - T0_NS) // DT_NS
    graph.controller(second)  # gets the latched reference and clutch plan like the first one did
    graph.run_until(T0_NS + 3500 * DT_NS)
    stamps = sorted(k for k in graph.joints if k <= T0_NS + 3500 * DT_NS)
    assert np.all(np.diff(stamps) == DT_NS), "the plant's time has a gap"
    assert all(s in graph.commands for s in stamps[:-1]), "a state went unanswered"
    q = graph.trace(3500)
    ref = np.array([paper_reference().sample(k * 1e-3)[0] for k in range(3501)])
    err = np.degrees(np.abs(q[:, [0, 2]] - ref))
    lag = {"lqr": 0.1, "ctc": 1e-3}  # deg: simulate() gives 0.088 (LQR lag) and 5e-5 (CTC)
    assert err[:swap].max() < lag[first]
    # The newcomer starts from a zero command (LQR: bumpless integrator start) and converges within
    # 0.5 s (poles >= 50 rad/s) to its own tracking: the last 0.5 s are within its own bound.
    assert err[swap:].max() < 0.2, err[swap:].max()
    assert err[-500:].max() < lag[second], err[-500:].max()


def test_a_bad_reference_is_refused_and_the_last_valid_one_kept(graph):
    node = graph.controller("ctc")
    graph.ref_pub.publish(paper_message(T0_NS))
    assert spin_until(graph.executor, lambda: node.loop.holder.trajectory is not None, WAIT)
    kept = node.loop.holder.trajectory
    bad = [paper_message(0) for _ in range(4)]
    bad[0].points[1].positions = [float("nan"), 0.0]
    bad[1].joint_names = ["motor", "elbow"]
    bad[2].points[1].time_from_start = Duration(sec=0)
    bad[3].points[1].velocities = [0.0]
    for i, msg in enumerate(bad, 1):  # one at a time: the latched topic keeps only the newest
        graph.ref_pub.publish(msg)
        assert spin_until(graph.executor, lambda: node.refused_references == i, WAIT)
    assert node.loop.holder.trajectory is kept and node.loop.holder.start == T0_NS * 1e-9
