"""The graph's nodes in the test's own process, on one EventsExecutor (the kit's in-process graph).

Plant (lockstep by default), clutch manager, controllers, a recorder when asked and any node the test
adds share one executor that the test spins in bounded slices: nothing runs between two waits, so
a lockstep run is deterministic and a test can look into the nodes (``node.loop``, ``plant.plant``).
A probe node keeps every joint state and torque command by stamp and publishes the reference.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from dvsa_common import names, qos
from dvsa_common.rosutil import make_executor, to_ns
from dvsa_interfaces.srv import ScheduleStiffness
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from ..container import component
from ..scenarios import Scenario
from ..supervisor import reference_message

if TYPE_CHECKING:  # never imported at run time: the nodes are built through the component registry
    from dvsa_control.controller_node import ControllerNode
    from dvsa_sim.clutch_manager_node import ClutchManagerNode
    from dvsa_sim.plant_node import PlantNode

    from ..recorder_node import RecorderNode


class GraphTimeout(AssertionError):
    """A bounded wait of the kit ran out (an AssertionError: pytest shows it as the test's failure)."""


def overrides(params: dict[str, Any]) -> list[Parameter]:
    return [Parameter(k, value=list(v) if isinstance(v, tuple) else v) for k, v in params.items()]


class InProcessGraph:
    """Nodes on one executor, torn down newest first; every wait bounded by ``wait`` wall seconds.

    Attributes
    ----------
    joints : {stamp [ns]: [theta_m, theta_m', theta_L, theta_L']} of every joint state seen.
    commands : {stamp [ns]: [T_in, T_ext]} of every torque command seen.
    latest : newest joint state stamp [ns] (-1 before the first).
    """

    def __init__(self, context: Any, wait: float = 60.0) -> None:
        self.context, self.wait = context, float(wait)
        self.executor = make_executor(context)
        self.nodes: list[Any] = []
        self.joints: dict[int, np.ndarray] = {}
        self.commands: dict[int, np.ndarray] = {}
        self.latest = -1
        self.probe = self.add(Node("kit_probe", namespace=names.NAMESPACE, context=context))
        self.probe.create_subscription(JointState, names.JOINT_STATES, self._on_joint, qos.STREAM)
        self.probe.create_subscription(JointState, names.TORQUE_COMMAND, self._on_command, qos.STREAM)
        self.reference_publisher = self.probe.create_publisher(JointTrajectory, names.REFERENCE, qos.LATCHED)

    # -- nodes ------------------------------------------------------------------------------------
    def add(self, node: Any) -> Any:
        """Spin ``node`` with the others (any rclpy Node of ``context``); returns it."""
        self.executor.add_node(node)
        self.nodes.append(node)
        return node

    def remove(self, node: Any) -> None:
        """Take ``node`` off the graph and destroy it (a controller that stops, mid-run)."""
        self.executor.remove_node(node)
        self.nodes.remove(node)
        # EventsExecutor may still hold events of the removed node: let them run before destroying it.
        for _ in range(5):
            self.executor.spin_once(timeout_sec=0.01)
        node.destroy_node()

    def controller(self, kind: str, **params: Any) -> ControllerNode:
        """The generic controller node running the registered ``kind``, on the graph's clock."""
        return self.add(component("controller")(kind, context=self.context,
                                                parameter_overrides=overrides({"use_sim_time": True, **params})))

    def clutch_manager(self, **params: Any) -> ClutchManagerNode:
        return self.add(component("clutch_manager")(context=self.context,
                                                    parameter_overrides=overrides({"use_sim_time": True, **params})))

    def plant(self, **params: Any) -> PlantNode:
        """The plant, lockstep unless ``mode`` says otherwise."""
        return self.add(component("plant")(context=self.context,
                                           parameter_overrides=overrides({"mode": "lockstep", **params})))

    def recorder(self, output: Path, **params: Any) -> RecorderNode:
        """A recorder writing the bag folder ``output`` (must not exist); closed with the graph."""
        return self.add(component("recorder")(context=self.context, parameter_overrides=overrides(
            {"output": str(output), "use_sim_time": True, **params})))

    # -- inputs -----------------------------------------------------------------------------------
    def publish_reference(self, reference: JointTrajectory | Scenario, start: float = 0.0) -> None:
        """Publish a trajectory, or a scenario's starting at ``start`` [s of graph time] (latched)."""
        msg = reference if isinstance(reference, JointTrajectory) else reference_message(reference, start)
        self.reference_publisher.publish(msg)

    def schedule(self, times: Sequence[float], bits: Sequence[int]) -> None:
        """Ask the clutch manager to switch to ``bits`` at ``times`` [s of graph time]; refused: GraphTimeout."""
        client = self.probe.create_client(ScheduleStiffness, names.SCHEDULE_STIFFNESS)
        self.spin_until(client.service_is_ready, what="the clutch manager's schedule service")
        future = client.call_async(ScheduleStiffness.Request(times=list(times), bits=list(bits)))
        self.spin_until(future.done, what="the schedule's answer")
        if not future.result().success:
            raise GraphTimeout(f"schedule refused: {future.result().message}")

    def start(self, bits: int = 0, schedule: Sequence[tuple[float, int]] = (),
              reference: JointTrajectory | Scenario | None = None, start: float = 0.5,
              recorder: Path | None = None, **plant_params: Any) -> PlantNode:
        """Clutch manager, reference, schedule and (optionally) recorder in place; then the plant.

        The controllers added before must hold the reference and the clutch plan before the plant's
        first state, so a lockstep run repeats the no-ROS simulation step for step. ``schedule`` times
        and a scenario's reference are relative to ``start`` [s of graph time]; until then the plant
        rests (every controller holds the first measured position). Returns the plant node.
        """
        manager = self.clutch_manager(initial_bits=bits, learn_timeout=0.05)  # no plant yet: adopt bits now
        if reference is not None:
            self.publish_reference(reference, start)
        if schedule:
            self.schedule([start + t for t, _ in schedule], [b for _, b in schedule])
        listeners = [n for n in self.nodes if isinstance(n, component("controller"))]
        self.spin_until(lambda: manager.plan is not None and all(
            c.loop.plan is not None and len(c.loop.plan.schedule) == len(schedule)
            and (reference is None or c.loop.holder.trajectory is not None) for c in listeners),
            what="every controller to hold the reference and the clutch plan")
        if recorder is not None:
            rec = self.recorder(recorder)
            self.spin_until(lambda: all(rec.count_publishers(f"{names.NAMESPACE}/{t}") > 0 for t in
                                        (names.REFERENCE, names.CLUTCH_STATE)), what="the recorder to match")
        # Lockstep: step only once the probe, the controllers and the recorder hear the states.
        count = 1 + len(listeners) + (recorder is not None)
        return self.plant(initial_bits=bits, lockstep_timeout=0.2, min_subscribers=count, **plant_params)

    # -- waiting and results ----------------------------------------------------------------------
    def spin_until(self, condition: Callable[[], bool], timeout: float | None = None, what: str = "a condition",
                   slice_s: float = 0.01) -> bool:
        """Spin until ``condition()`` (then True); raise GraphTimeout after ``timeout`` (default ``wait``) wall s."""
        limit = self.wait if timeout is None else float(timeout)
        deadline = time.monotonic() + limit
        while not condition():
            if time.monotonic() > deadline:
                raise GraphTimeout(f"timed out after {limit:g} s waiting for {what}")
            self.executor.spin_once(timeout_sec=slice_s)
        return True

    def run_until(self, stamp_ns: int) -> None:
        """Spin until a joint state of stamp >= ``stamp_ns`` [ns of graph time] was seen."""
        try:
            self.spin_until(lambda: self.latest >= stamp_ns, what=f"graph time {stamp_ns * 1e-9:.3f} s")
        except GraphTimeout:
            raise GraphTimeout(f"graph reached only {self.latest * 1e-9:.3f} s of {stamp_ns * 1e-9:.3f} s "
                               f"in {self.wait:g} s") from None

    def trace(self, start_ns: int, steps: int, dt_ns: int = 1_000_000) -> np.ndarray:
        """States at ``start_ns + k dt_ns``, k = 0..steps, shape (steps + 1, 4); a missing stamp: KeyError."""
        return np.array([self.joints[start_ns + k * dt_ns] for k in range(steps + 1)])

    def _on_joint(self, msg: JointState) -> None:
        stamp = to_ns(msg.header.stamp)
        self.latest = max(self.latest, stamp)
        self.joints[stamp] = np.array([msg.position[0], msg.velocity[0], msg.position[1], msg.velocity[1]])

    def _on_command(self, msg: JointState) -> None:
        self.commands[to_ns(msg.header.stamp)] = np.array(msg.effort)

    def close(self) -> None:
        """Every node, newest first (the plant stops publishing before its listeners go); then the executor."""
        nodes = list(reversed(self.nodes))
        for node in nodes:
            if hasattr(node, "close"):  # e.g. the recorder closes its bag, the plant its thread
                node.close()
            self.executor.remove_node(node)
        # All off the executor before any is destroyed: a lockstep run stopped mid-flight leaves events
        # (a command for the plant, a state for a controller) that must not reach a destroyed node.
        for _ in range(10):
            self.executor.spin_once(timeout_sec=0.01)
        for node in nodes:
            node.destroy_node()
        self.nodes.clear()
        self.executor.shutdown(timeout_sec=1.0)
