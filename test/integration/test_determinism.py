"""Lockstep is deterministic: one scenario run three times records the same bits, equal to simulate().

Each run is a fresh graph (plant, clutch manager, recorder, controller processes; the last run with
them all composed in one container process, ``--compose``), so discovery order, which copy of the
waiting t = 0 state the controller answers first, and when the reference and the clutch plan arrive
all differ between runs; none of it may show in the bag.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import spin_until

from dvsa_bringup import scenarios
from dvsa_bringup.bag import JointSeries, read_run
from dvsa_bringup.runner import Session, composed_nodes, run_scenario
from dvsa_control.registry import make_controller
from dvsa_control.simulate import simulate
from dvsa_control.trajectory import CubicTrajectory
from dvsa_sim.actuator import Actuator
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams

DT = 1e-3
RUNS = 3
# CTC (no integrator to hide a perturbation: a wrong first step stays visible) through two switches,
# so both of the controller's clutch sources (actuator_state, plan) meet a switch step. 0.3 s keeps
# three fresh graphs under a minute.
SCENARIO = """\
scenarios:
  determinism:
    controller: ctc
    mode: lockstep
    duration: 0.3
    stiffness: {bits: 2, schedule: [[0.1, 5], [0.2, 7]]}
    trajectory:
      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}
      - {time: 0.25, motor_deg: 2.0, load_deg: 1.0}
"""


def torque_for(stamp_ns: int) -> float:
    """A torque that differs per step [N*m], so a step taken with another step's answer shows."""
    return 0.1 * (1 + stamp_ns // 1_000_000)


def test_plant_steps_once_per_stamp_from_zero_and_holds_at_lockstep_end(ros_context) -> None:
    """Late copies of the t = 0 answer are stale (a zero stamp is t = 0, not "now"); lockstep_end holds
    the state without announcing it again, and a later lockstep_end resumes (in-process, ~1 s)."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from dvsa_common import names, qos
    from dvsa_sim.plant_node import PlantNode
    from dvsa_common.rosutil import make_executor, to_ns

    plant = PlantNode(context=ros_context, parameter_overrides=[
        Parameter("mode", value="lockstep"), Parameter("initial_bits", value=7), Parameter("lockstep_end", value=0.02)])
    probe = Node("probe", namespace=names.NAMESPACE, context=ros_context)
    pub = probe.create_publisher(JointState, names.TORQUE_COMMAND, qos.STREAM)
    heard: list[int] = []

    def answer(msg: JointState) -> None:
        stamp = to_ns(msg.header.stamp)
        heard.append(stamp)
        command = JointState(name=["motor", "load"], effort=[torque_for(stamp), 0.0])
        command.header.stamp = msg.header.stamp
        for _ in range(3 if stamp == 0 else 1):  # as a controller answering re-announced copies
            pub.publish(command)

    probe.create_subscription(JointState, names.JOINT_STATES, answer, qos.STREAM)
    ex = make_executor(ros_context)
    for n in (plant, probe):
        ex.add_node(n)
    try:
        assert spin_until(ex, lambda: plant.actuator.step_count >= 20, 20.0)
        spin_until(ex, lambda: False, 0.5)  # five announce periods: nothing may happen at the end
        assert plant.actuator.step_count == 20 and heard.count(20_000_000) == 1
        assert plant.plant.stale >= 2  # the two late copies of the t = 0 answer
        plant.set_parameters([Parameter("lockstep_end", value=0.03)])
        assert spin_until(ex, lambda: plant.actuator.step_count >= 30, 20.0)
        spin_until(ex, lambda: False, 0.3)
        assert plant.actuator.step_count == 30
        # The same steps as the plant model driven directly, to the bit: each step with its own answer.
        act = Actuator(ActuatorParams(), 1e-3, bits=7)
        for k in range(30):
            act.step([torque_for(k * 1_000_000), 0.0])
        assert np.array_equal(plant.actuator.q, act.q), (plant.actuator.q, act.q)
    finally:
        plant.close()
        for n in (plant, probe):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown(timeout_sec=1.0)


def test_controller_answers_a_state_only_with_its_clutches_and_then_unramped(ros_context) -> None:
    """No actuator_state or plan yet: the state waits (a zero answer stepped a lockstep plant and the
    next answer counted as joining a running plant: ramped); its actuator_state brings the answer."""
    from dvsa_interfaces.msg import ActuatorState
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from dvsa_control.controller import Clutch
    from dvsa_control.controller_node import ControllerNode
    from dvsa_control.trajectory import Reference
    from dvsa_common import names, qos
    from dvsa_common.rosutil import from_ns, make_executor, to_ns

    ctrl = ControllerNode("ctc", context=ros_context)
    probe = Node("probe", namespace=names.NAMESPACE, context=ros_context)
    joints = probe.create_publisher(JointState, names.JOINT_STATES, qos.STREAM)
    actuator = probe.create_publisher(ActuatorState, names.ACTUATOR_STATE, qos.STREAM)
    answers: list[JointState] = []
    probe.create_subscription(JointState, names.TORQUE_COMMAND, answers.append, qos.STREAM)
    ex = make_executor(ros_context)
    for n in (ctrl, probe):
        ex.add_node(n)
    q = [(0.01, 0.0, 0.0, 0.0), (0.0101, 0.2, 0.0001, 0.1)]  # [theta_m, theta_m', theta_L, theta_L'] at 0, 1 ms
    try:
        assert spin_until(ex, lambda: joints.get_subscription_count() and actuator.get_subscription_count()
                          and ctrl._command_pub.get_subscription_count(), 20.0)
        for k, x in enumerate(q):
            stamp = from_ns(k * 1_000_000)
            js = JointState(name=["motor", "load"], position=[x[0], x[2]], velocity=[x[1], x[3]])
            js.header.stamp = stamp
            joints.publish(js)
            spin_until(ex, lambda: False, 0.3)
            assert len(answers) == k, "answered a state whose clutches it did not know"
            state = ActuatorState(bits=7, engage_deflection=[0.0, 0.0, 0.0])
            state.header.stamp = stamp
            actuator.publish(state)
            assert spin_until(ex, lambda: len(answers) == k + 1, 20.0)
            assert to_ns(answers[k].header.stamp) == k * 1_000_000
        # Both answers are the control law's own, the second not scaled by a join ramp (bit for bit):
        # the holding reference is the first state's angles, as ReferenceHolder samples it.
        law = make_controller("ctc", ActuatorParams(), DT)
        hold = Reference.hold(np.array([q[0][0], q[0][2]]))
        for k, x in enumerate(q):
            expected = law.update(k * 1e-3, np.array(x), hold, Clutch(7))
            assert list(answers[k].effort) == expected.tolist()
    finally:
        for n in (ctrl, probe):
            ex.remove_node(n)
            n.destroy_node()
        ex.shutdown(timeout_sec=1.0)


def one_per_stamp(series: JointSeries) -> tuple[np.ndarray, np.ndarray]:
    """Stamps and [position, velocity, effort] rows, one per stamp; copies must be identical.

    The waiting t = 0 state is announced again until the controller answers, and the controller
    answers every copy it got: those answers (and states) must agree to the bit.
    """
    rows = np.hstack([series.position, series.velocity, series.effort])
    stamps, first = np.unique(series.stamp_ns, return_index=True)
    for stamp, row in zip(stamps, rows[first]):
        copies = rows[series.stamp_ns == stamp]
        assert np.array_equal(copies, np.broadcast_to(row, copies.shape), equal_nan=True), \
            f"copies of stamp {stamp} ns differ: {copies.tolist()}"
    return stamps, rows[first]


@pytest.mark.slow
def test_lockstep_runs_are_bit_identical_and_equal_simulate(tmp_path: Path) -> None:
    path = tmp_path / "scenarios.yaml"
    path.write_text(SCENARIO)
    sc = scenarios.get("determinism", path)
    n = int(round(sc.duration / DT))
    recorded = []
    for i in range(RUNS):
        compose = composed_nodes("all" if i == RUNS - 1 else None)  # the last: one process, one executor
        run = read_run(run_scenario(sc, tmp_path / f"run{i}", compose=compose).bag)
        assert not run.truncated, run.truncation_reasons
        js_stamps, js = one_per_stamp(run.joint_states)
        cmd_stamps, cmd = one_per_stamp(run.torque_command)
        # The plant holds at lockstep_end: exactly the stamps 0..n, however late the stop came.
        expected = np.arange(n + 1, dtype=np.int64) * 1_000_000
        assert np.array_equal(js_stamps, expected) and np.array_equal(cmd_stamps, expected), (
            f"run {i}: states {js_stamps[[0, -1]]}, commands {cmd_stamps[[0, -1]]} ({len(js_stamps)}, "
            f"{len(cmd_stamps)}), expected 0..{n} ms")
        recorded.append((js, cmd[:, 4:6]))

    # One persistent graph (dvsa paper's): another run first, so the plant, controller and recorder
    # this run loads follow a used graph; its bag must equal a fresh graph's.
    with Session(tmp_path / "session-logs") as session:
        run_scenario(scenarios.for_controller(sc, "lqr"), tmp_path / "session-first", session=session)
        run = read_run(run_scenario(sc, tmp_path / "session-second", session=session).bag)
    _, js = one_per_stamp(run.joint_states)
    _, cmd = one_per_stamp(run.torque_command)
    recorded.append((js, cmd[:, 4:6]))

    # Bit for bit: the same IEEE doubles, not merely close.
    for i, (js, cmd) in enumerate(recorded[1:], start=1):
        assert np.array_equal(js, recorded[0][0]), \
            f"run {i} joint_states differ from run 0 from stamp {np.argmax(np.any(js != recorded[0][0], axis=1))} ms"
        assert np.array_equal(cmd, recorded[0][1]), \
            f"run {i} torque_command differs from run 0 from stamp {np.argmax(np.any(cmd != recorded[0][1], axis=1))} ms"

    traj = CubicTrajectory([w.time for w in sc.trajectory], [w.position for w in sc.trajectory],
                           [w.velocity for w in sc.trajectory])
    base = simulate(make_controller(sc.controller, ActuatorParams(), DT), traj,
                    ClutchPlan(sc.bits, 0.0, sc.schedule), sc.duration)
    js, cmd = recorded[0]
    q = js[:, [0, 2, 1, 3]]  # [theta_m, theta_m', theta_L, theta_L'] from [pos m, pos L, vel m, vel L]
    # 1e-9 rad: the bound; the graph runs the same float operations on the same stamps as
    # simulate(), so anything above rounding (a step early, late, or with another torque) is a bug.
    # (A single wrong step at the start moved the CTC run by 1e-6..4e-5 rad.)
    assert np.max(np.abs(q - base.q)) <= 1e-9, np.max(np.abs(q - base.q))
    # The answer to each state: the torques simulate() applied, to the same rounding (1e-9 N*m).
    assert np.max(np.abs(cmd - base.u)) <= 1e-9, np.max(np.abs(cmd - base.u))
    assert base.bits[[0, 99, 100, 199, 200]].tolist() == [2, 2, 5, 5, 7]  # the run did meet both switches
