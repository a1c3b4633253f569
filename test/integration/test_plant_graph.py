"""The plant and clutch manager in one process on an EventsExecutor (lockstep and realtime)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from conftest import spin_until
from dvsa_interfaces.msg import ActuatorState, ClutchState
from dvsa_interfaces.srv import Clamp, ResetState, ScheduleStiffness, SetStiffness
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from dvsa_common import names, qos
from dvsa_sim.clutch_manager_node import ClutchManagerNode
from dvsa_sim.plant_node import PlantNode
from dvsa_common.rosutil import make_executor, to_ns

WAIT = 20.0  # wall seconds: generous for a loaded 2-core host, never unbounded


class Probe:
    """A test-side node that records the plant's output and can answer states with a torque."""

    def __init__(self, context: Any, answer: Any = None) -> None:
        self.node = Node("probe", namespace=names.NAMESPACE, context=context)
        self.joints: list[JointState] = []
        self.states: list[ActuatorState] = []
        self.answer = answer  # callable(JointState) -> effort list, or None
        self.cmd_pub = self.node.create_publisher(JointState, names.TORQUE_COMMAND, qos.STREAM)
        self.node.create_subscription(JointState, names.JOINT_STATES, self._on_joint, qos.STREAM)
        self.node.create_subscription(ActuatorState, names.ACTUATOR_STATE, self.states.append, qos.STREAM)

    def _on_joint(self, msg: JointState) -> None:
        self.joints.append(msg)
        if self.answer is not None:
            self.command(self.answer(msg), msg.header.stamp)

    def command(self, effort: list[float], stamp: Any = None, joint_names: list[str] | None = None) -> None:
        msg = JointState(name=joint_names if joint_names is not None else ["motor", "load"], effort=effort)
        if stamp is not None:
            msg.header.stamp = stamp
        self.cmd_pub.publish(msg)

    def call(self, executor: Any, srv_type: Any, name: str, **fields: Any) -> Any:
        client = self.node.create_client(srv_type, name)
        assert spin_until(executor, client.service_is_ready, WAIT), f"{name} not available"
        future = client.call_async(srv_type.Request(**fields))
        assert spin_until(executor, future.done, WAIT), f"{name} did not answer"
        self.node.destroy_client(client)
        return future.result()


@pytest.fixture
def graph(ros_context):
    """Factory: build plant (+ clutch manager) + probe on one executor; tears everything down."""
    built: list[Any] = []
    executor = make_executor(ros_context)

    def build(mode: str = "lockstep", answer: Any = None, manager: bool = True, **plant_params: Any):
        overrides = [Parameter("mode", value=mode)] + [Parameter(k, value=v) for k, v in plant_params.items()]
        plant = PlantNode(context=ros_context, parameter_overrides=overrides)
        nodes = [plant]
        if manager:
            nodes.append(ClutchManagerNode(context=ros_context, parameter_overrides=[
                Parameter("use_sim_time", value=mode == "lockstep"), Parameter("learn_timeout", value=0.5)]))
        probe = Probe(ros_context, answer)
        nodes.append(probe.node)
        for n in nodes:
            executor.add_node(n)
            built.append(n)
        return plant, probe, executor

    yield build
    for n in built:
        if hasattr(n, "close"):
            n.close()
        executor.remove_node(n)
        n.destroy_node()
    executor.shutdown(timeout_sec=1.0)


def by_stamp(joints: list[JointState], steps: int) -> dict[int, tuple]:
    """The last state published for each of the first ``steps`` stamps (a waiting state is re-sent)."""
    out = {to_ns(m.header.stamp): (tuple(m.position), tuple(m.velocity)) for m in joints}
    return {k: v for k, v in out.items() if k < steps * 1_000_000}


def zero(_msg: JointState) -> list[float]:
    return [0.0, 0.0]


def run_lockstep(build: Any, steps: int, answer: Any = zero, **params: Any) -> list[JointState]:
    plant, probe, ex = build("lockstep", answer=answer, manager=False, **params)
    assert spin_until(ex, lambda: plant.actuator.step_count >= steps, WAIT)
    return probe.joints


def test_two_lockstep_runs_give_identical_joint_states(graph, ros_context):
    def push(msg: JointState) -> list[float]:
        t = to_ns(msg.header.stamp) * 1e-9
        return [2.0 * math.sin(20 * t), -1.0]

    plant, probe, ex = graph("lockstep", answer=push, manager=False, initial_bits=5)
    assert spin_until(ex, lambda: plant.actuator.step_count >= 500, WAIT)
    first = by_stamp(probe.joints, 500)
    # A second, fresh plant on the same executor must reproduce the trace bit for bit.
    ex.remove_node(plant)
    plant.destroy_node()
    probe.joints.clear()
    plant2 = PlantNode(context=ros_context, parameter_overrides=[
        Parameter("mode", value="lockstep"), Parameter("initial_bits", value=5)])
    ex.add_node(plant2)
    try:
        assert spin_until(ex, lambda: plant2.actuator.step_count >= 500, WAIT)
        second = by_stamp(probe.joints, 500)
    finally:
        ex.remove_node(plant2)
        plant2.destroy_node()
    assert first == second
    assert sorted(first) == [k * 1_000_000 for k in range(500)]  # stamps are exactly k*dt, none missing


def test_set_stiffness_is_visible_in_actuator_state_on_the_next_step(graph):
    plant, probe, ex = graph("lockstep", answer=None)
    assert spin_until(ex, lambda: probe.states, WAIT)
    probe.answer = zero
    probe.command([0.0, 0.0], probe.joints[-1].header.stamp) if probe.joints else None
    assert spin_until(ex, lambda: plant.actuator.step_count >= 20, WAIT)
    reply = probe.call(ex, SetStiffness, names.SET_STIFFNESS, bits=6)
    assert reply.success and reply.bits == 6 and reply.k_eq == pytest.approx(6 * 7.16)
    step_at_reply = plant.actuator.step_count
    assert spin_until(ex, lambda: plant.actuator.step_count >= step_at_reply + 2, WAIT)
    later = [s for s in probe.states if s.step >= step_at_reply + 1]
    assert later and later[0].bits == 6


def test_paper_schedule_lands_on_the_exact_steps(graph):
    plant, probe, ex = graph("lockstep", answer=None)
    assert spin_until(ex, lambda: probe.states, WAIT)
    reply = probe.call(ex, ScheduleStiffness, names.SCHEDULE_STIFFNESS, times=[0.0, 0.25, 0.5], bits=[2, 5, 7])
    assert reply.success, reply.message
    probe.answer = zero
    probe.command([0.0, 0.0], probe.joints[-1].header.stamp)
    assert spin_until(ex, lambda: plant.actuator.step_count >= 700, WAIT)
    by_step = {s.step: s.bits for s in probe.states}
    assert (by_step[249], by_step[250], by_step[499], by_step[500], by_step[690]) == (2, 5, 5, 7, 7)


def test_clutch_state_is_latched_for_a_late_subscriber(graph, ros_context):
    plant, probe, ex = graph("realtime")
    assert probe.call(ex, SetStiffness, names.SET_STIFFNESS, bits=3).success
    late = Node("late", namespace=names.NAMESPACE, context=ros_context)
    got: list[ClutchState] = []
    late.create_subscription(ClutchState, names.CLUTCH_STATE, got.append, qos.LATCHED)
    ex.add_node(late)
    try:
        assert spin_until(ex, lambda: got, WAIT)
        assert got[-1].bits == 3 and list(got[-1].engaged) == [True, True, False]
    finally:
        ex.remove_node(late)
        late.destroy_node()


def test_watchdog_trips_without_fresh_commands_and_recovers(graph):
    plant, probe, ex = graph("realtime", manager=False, command_timeout=0.02)
    assert spin_until(ex, lambda: len(probe.joints) > 5, WAIT)
    probe.answer = lambda msg: [1.0, 0.0]
    assert spin_until(ex, lambda: any(abs(j.effort[0] - 1.0) < 1e-12 for j in probe.joints[-5:]), WAIT)
    probe.answer = None
    assert spin_until(ex, lambda: probe.states and probe.states[-1].watchdog_tripped, WAIT)
    assert spin_until(ex, lambda: probe.joints[-1].effort[0] == 0.0, WAIT)
    probe.answer = lambda msg: [1.0, 0.0]
    assert spin_until(ex, lambda: not probe.states[-1].watchdog_tripped, WAIT)


@pytest.mark.parametrize("name, call", [
    ("NaN effort", lambda p: p.command([float("nan"), 0.0])),
    ("inf effort", lambda p: p.command([float("inf"), 0.0])),
    ("wrong length", lambda p: p.command([1.0, 2.0, 3.0])),
    ("unknown joint", lambda p: p.command([1.0, 2.0], joint_names=["motor", "elbow"])),
    ("no names", lambda p: p.command([1.0, 2.0], joint_names=[])),
])
def test_bad_torque_commands_are_counted_and_ignored(graph, name, call):
    plant, probe, ex = graph("realtime", manager=False)
    assert spin_until(ex, lambda: len(probe.joints) > 5, WAIT)
    call(probe)
    assert spin_until(ex, lambda: plant.rejected == 1, WAIT), name
    assert spin_until(ex, lambda: probe.states and probe.states[-1].rejected_commands == 1, WAIT)
    assert all(j.effort[0] == 0.0 for j in probe.joints[-5:])
    n = len(probe.joints)
    assert spin_until(ex, lambda: len(probe.joints) > n + 10, WAIT)  # still publishing


@pytest.mark.parametrize("srv, name, fields, reason", [
    (SetStiffness, names.SET_STIFFNESS, {"bits": 8}, "0..7"),
    (ScheduleStiffness, names.SCHEDULE_STIFFNESS, {"times": [], "bits": []}, "empty"),
    (ScheduleStiffness, names.SCHEDULE_STIFFNESS, {"times": [2.0, 1.0], "bits": [1, 2]}, "increasing"),
    (ScheduleStiffness, names.SCHEDULE_STIFFNESS, {"times": [-5.0], "bits": [1]}, "past"),
    (Clamp, names.CLAMP, {"joint": "elbow"}, "unknown joint"),
    (ResetState, names.RESET, {"position": [0.1], "velocity": [0.0, 0.0]}, "2 entries"),
    (ResetState, names.RESET, {"position": [float("nan"), 0.0], "velocity": []}, "finite"),
])
def test_bad_service_requests_are_refused_and_state_is_untouched(graph, srv, name, fields, reason):
    plant, probe, ex = graph("lockstep", answer=None)
    assert spin_until(ex, lambda: probe.states, WAIT)
    before = (plant.actuator.q.copy(), plant.actuator.phi.copy(), plant.actuator.bits, plant.plant.plan)
    reply = probe.call(ex, srv, name, **fields)
    assert not reply.success and reason in reply.message
    assert np.array_equal(plant.actuator.q, before[0]) and np.array_equal(plant.actuator.phi, before[1])
    assert (plant.actuator.bits, plant.plant.plan) == before[2:]


def test_a_refused_set_stiffness_answers_the_bits_in_force(graph):
    plant, probe, ex = graph("lockstep", answer=None, initial_bits=5)
    assert spin_until(ex, lambda: probe.states, WAIT)
    assert probe.call(ex, SetStiffness, names.SET_STIFFNESS, bits=5).success
    reply = probe.call(ex, SetStiffness, names.SET_STIFFNESS, bits=9)
    # A user reading the answer must see what is in force, not "bits 0, K_eq 0".
    assert not reply.success and reply.bits == 5 and reply.k_eq == 5 * 7.16 and "bits stay 5" in reply.message
    assert plant.actuator.bits == 5


def test_clamp_and_reset_give_a_ringdown_on_the_released_joint(graph):
    plant, probe, ex = graph("lockstep", answer=None, manager=False, initial_bits=7)
    assert spin_until(ex, lambda: probe.states, WAIT)
    assert probe.call(ex, Clamp, names.CLAMP, joint="load").success
    assert probe.call(ex, ResetState, names.RESET, position=[0.1, 0.0], velocity=[0.0, 0.0]).success
    probe.answer = zero
    probe.command([0.0, 0.0], probe.joints[-1].header.stamp)
    assert spin_until(ex, lambda: plant.actuator.step_count >= 200, WAIT)
    motor = np.array([j.position[0] for j in probe.joints if to_ns(j.header.stamp) > 0])
    load = np.array([j.position[1] for j in probe.joints])
    assert motor.min() < -0.05 and np.all(load == 0.0)   # rings through zero, load held
    assert probe.states[-1].load_clamped and not probe.states[-1].motor_clamped


def test_two_controllers_at_once_are_reported_and_the_newest_stamp_wins(graph, ros_context):
    from diagnostic_msgs.msg import DiagnosticArray

    from dvsa_common.diagnostics import WARN, values_of

    plant, probe, ex = graph("realtime", manager=False)
    statuses: list = []
    probe.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, lambda m: statuses.extend(m.status), qos.DIAGNOSTICS)
    second = Node("second_controller", namespace=names.NAMESPACE, context=ros_context)
    other = second.create_publisher(JointState, names.TORQUE_COMMAND, qos.STREAM)
    ex.add_node(second)
    try:
        assert spin_until(ex, lambda: len(probe.joints) > 5, WAIT)

        def answer(msg: JointState) -> list[float]:  # the second one answers the same state, older stamp
            late = JointState(name=["motor", "load"], effort=[-2.0, 0.0])
            late.header.stamp.sec, late.header.stamp.nanosec = divmod(to_ns(msg.header.stamp) - 5_000_000, 10**9)
            other.publish(late)
            return [2.0, 0.0]

        probe.answer = answer
        warned = lambda: any(s.name == "/dvsa/plant" and values_of(s)["command_publishers"] == "2" for s in statuses)
        assert spin_until(ex, warned, WAIT), "no /diagnostics status counting two command publishers"
        last = [s for s in statuses if s.name == "/dvsa/plant"][-1]
        assert last.level == WARN and "2 command publishers" in last.message
        assert probe.joints[-1].effort[0] == 2.0  # the newest stamp's command is applied
    finally:
        ex.remove_node(second)
        ex.spin_once(timeout_sec=0.01)
        second.destroy_node()
