"""The identifier against a running plant in one process: over ROS only, as the paper's Section 3.

Plant (lockstep), clutch manager and identifier share one EventsExecutor (the test kit's in-process
graph); the identifier reaches the plant only through its services and topics. Every wait is bounded.
"""
from __future__ import annotations

import math
import time
from typing import Any

import pytest
from dvsa_interfaces.msg import ActuatorState, IdentificationResult
from dvsa_interfaces.srv import Clamp, ResetState, SetStiffness
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from dvsa_ident.experiment import METHODS
from dvsa_ident.identifier_node import IdentifierNode
from dvsa_common import names, qos
from dvsa_sim.clutch_manager_node import ClutchManagerNode
from dvsa_common.config import default_parameter_file, node_parameters
from dvsa_sim.plant_node import PlantNode
from dvsa_sim.model import ActuatorParams
from dvsa_common.rosutil import declare_dataclass
from dvsa_bringup.testing.inprocess import InProcessGraph

WALL = 120.0  # wall seconds a whole run may take on a loaded 2-core host (it takes ~5-10 s)
# Configured truth, deliberately not config/dvsa.yaml's values, so that loading the written file
# after config/dvsa.yaml visibly overrides the nominal parameters.
TRUTH = {"motor_inertia": 0.006, "motor_damping": 0.04, "load_inertia": 0.025, "load_damping": 0.12}
# spec: within 0.1 %. Noise-free ringdowns stepped exactly (ZOH) leave only floating point
# (~1e-12 measured), so 0.1 % is a wide margin that still catches a wrong stiffness or time base.
TOLERANCE = 1e-3


@pytest.fixture
def graph(dvsa_graph):
    return dvsa_graph(wait=WALL)  # the test kit's in-process graph (dvsa_bringup.testing)


def listener(graph: InProcessGraph) -> list[IdentificationResult]:
    got: list[IdentificationResult] = []
    node = graph.add(Node("result_listener", namespace=names.NAMESPACE, context=graph.context))
    node.create_subscription(IdentificationResult, names.IDENTIFICATION, got.append, qos.RESULTS)
    return got


def identifier(graph: InProcessGraph, **params: Any) -> IdentifierNode:
    return graph.add(IdentifierNode(context=graph.context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()]))


def test_identifier_recovers_the_configured_parameters_over_ros(graph, tmp_path):
    truth = [Parameter(k, value=v) for k, v in TRUTH.items()]
    plant = graph.add(PlantNode(context=graph.context, parameter_overrides=[
        Parameter("mode", value="lockstep"), *truth]))
    graph.add(ClutchManagerNode(context=graph.context, parameter_overrides=[
        Parameter("use_sim_time", value=True), Parameter("learn_timeout", value=0.5)]))
    results = listener(graph)
    output = tmp_path / "out" / "identified.yaml"  # the folder does not exist yet
    ident = graph.add(IdentifierNode(context=graph.context, parameter_overrides=[
        *truth, Parameter("output", value=str(output)), Parameter("bits_levels", value=list(range(8))),
        Parameter("initial_conditions", value=[0.1]), Parameter("record_duration", value=1.5)]))

    assert graph.spin_until(lambda: ident.runs and ident.runs[-1].done, WALL), "run did not finish"
    run = ident.runs[-1]
    assert run.error is None, run.error
    assert len(run.outcomes) == 2 * 8 * len(METHODS)  # sides x bits 0..7 x the estimators

    for o in run.outcomes:
        if o.bits == 0:
            # bits 0 engages no spring: a clear refusal, not numbers
            assert not o.success and "no spring" in o.message and "bits 0" in o.message
            assert math.isnan(o.inertia) and math.isnan(o.inertia_error)
            continue
        assert o.success, o.message
        i_name, b_name = (("motor_inertia", "motor_damping") if o.side == "motor"
                          else ("load_inertia", "load_damping"))
        assert abs(o.inertia / TRUTH[i_name] - 1) < TOLERANCE, o.message
        assert abs(o.damping / TRUTH[b_name] - 1) < TOLERANCE, o.message
        assert abs(o.inertia_error) < TOLERANCE and abs(o.damping_error) < TOLERANCE
        assert o.cycles >= 3

    # every result went out on `identification` (reliable, kept for late subscribers)
    assert graph.spin_until(lambda: len(results) >= len(run.outcomes), 10.0)
    assert {(r.side, r.bits, r.method) for r in results} == {(o.side, o.bits, o.method) for o in run.outcomes}
    refused = [r for r in results if r.bits == 0]
    assert refused and all(not r.success and "no spring" in r.message for r in refused)
    assert all(r.success and abs(r.inertia_error) < TOLERANCE for r in results if r.bits)
    assert {r.method for r in results} == set(METHODS)
    assert not plant.actuator.motor_clamped and not plant.actuator.load_clamped  # released at the end

    # the written file loads through rcl exactly as the controllers load it: after config/dvsa.yaml
    assert run.output is not None and run.output.is_file()
    for controller in (names.LQR_CONTROLLER, names.CTC_CONTROLLER):
        node = Node(controller, namespace=names.NAMESPACE, context=graph.context, cli_args=[
            "--ros-args", "--params-file", str(default_parameter_file()), "--params-file", str(output)])
        try:
            loaded = declare_dataclass(node, ActuatorParams)
        finally:
            node.destroy_node()
        for key, value in TRUTH.items():
            assert getattr(loaded, key) == pytest.approx(value, rel=TOLERANCE), (controller, key)
        assert loaded.k0 == pytest.approx(7.16)  # untouched nominal values still come from dvsa.yaml
        from_file = node_parameters(output, controller)
        assert set(from_file) == set(TRUTH)
        assert all(isinstance(v, float) for v in from_file.values())
    text = output.read_text()
    assert "log_decrement" in text and "std" in text and "mean of 7" in text


def test_a_missing_plant_is_named_within_the_timeout_and_the_node_stays_up(graph):
    ident = identifier(graph, plant_timeout=0.5, output="/nonexistent/never-written.yaml")
    start = time.monotonic()
    assert graph.spin_until(lambda: ident.runs and ident.runs[-1].done, 10.0)
    elapsed = time.monotonic() - start
    error = ident.runs[-1].error
    assert error is not None and "plant not found within 0.5 s" in error
    for missing in ("/dvsa/plant/clamp", "/dvsa/plant/reset", "/dvsa/clutch_manager/set_stiffness",
                    "/dvsa/joint_states"):
        assert missing in error
    assert elapsed < 5.0

    # still up: identifier/run answers at once, started, then busy while that run waits
    probe = graph.add(Node("probe", namespace=names.NAMESPACE, context=graph.context))
    client = probe.create_client(Trigger, names.IDENTIFIER_RUN)
    assert graph.spin_until(client.service_is_ready, 10.0)
    replies = []
    for _ in range(2):
        future = client.call_async(Trigger.Request())
        assert graph.spin_until(future.done, 10.0)
        replies.append(future.result())
    assert replies[0].success and "started" in replies[0].message
    assert not replies[1].success and "busy" in replies[1].message
    assert graph.spin_until(lambda: len(ident.runs) == 2 and ident.runs[-1].done, 10.0)
    assert "plant not found" in ident.runs[-1].error


class FakePlant:
    """Services and topics of plant + clutch manager, whose clamp refuses (a failing clamp)."""

    def __init__(self, graph: InProcessGraph) -> None:
        self.node = graph.add(Node(names.PLANT, namespace=names.NAMESPACE, context=graph.context))
        self.state_pub = self.node.create_publisher(ActuatorState, names.ACTUATOR_STATE, qos.STREAM)
        self.node.create_publisher(JointState, names.JOINT_STATES, qos.STREAM)
        self.node.create_service(SetStiffness, names.SET_STIFFNESS, self.set_stiffness)
        self.node.create_service(Clamp, names.CLAMP, self.clamp)
        self.node.create_service(ResetState, names.RESET, self.reset)
        self.clamps: list[str] = []

    def set_stiffness(self, request, response):
        self.state_pub.publish(ActuatorState(bits=request.bits))
        response.success, response.bits, response.k_eq = True, request.bits, request.bits * 7.16
        return response

    def clamp(self, request, response):
        self.clamps.append(request.joint)
        response.success, response.message = False, "clamp hardware fault (test)"
        return response

    def reset(self, request, response):
        response.success = True
        return response


def test_a_failing_clamp_and_a_bad_initial_condition_are_named_and_the_run_goes_on(graph, tmp_path):
    fake = FakePlant(graph)
    ident = identifier(graph, sides=["motor"], bits_levels=[1, 2], initial_conditions=[0.35, 0.1],
                       output=str(tmp_path / "x.yaml"), service_timeout=2.0, plant_timeout=5.0)
    assert graph.spin_until(lambda: ident.runs and ident.runs[-1].done, 30.0)
    run = ident.runs[-1]
    first, second = run.outcomes[0], run.outcomes[len(METHODS)]
    assert not first.success and "0.35 rad is at or above the 0.3 rad" in first.message
    assert not second.success
    assert "clamp load failed" in second.message and "/dvsa/plant/clamp" in second.message
    assert "clamp hardware fault (test)" in second.message
    assert fake.clamps[0] == "load"  # experiment 2 went ahead after experiment 1 was refused
    assert "not written" in run.error and not (tmp_path / "x.yaml").exists()


def test_a_ringdown_shorter_than_three_cycles_is_refused_with_the_count(graph, tmp_path):
    # motor side, bits 1: about 12 Hz, so 0.15 s of graph time holds fewer than 3 cycles
    graph.add(PlantNode(context=graph.context, parameter_overrides=[Parameter("mode", value="lockstep")]))
    graph.add(ClutchManagerNode(context=graph.context, parameter_overrides=[Parameter("use_sim_time", value=True)]))
    ident = identifier(graph, sides=["motor"], bits_levels=[1], initial_conditions=[0.1], record_duration=0.15,
                       skip_time=0.0, output=str(tmp_path / "x.yaml"))
    assert graph.spin_until(lambda: ident.runs and ident.runs[-1].done, WALL)
    for o in ident.runs[-1].outcomes:
        assert not o.success
        # the log decrement and the sine fit need 3 cycles (min_cycles), the Coulomb fit 2 half-cycle pairs
        assert "usable complete cycle(s)" in o.message and ("need at least 3" in o.message or o.method == "coulomb_fit")
        assert "experiment 1 (motor side, bits 001, IC 0.1 rad)" in o.message


def test_a_realtime_plant_is_identified_the_same_way(graph, tmp_path):
    # realtime: the plant steps on its 1 kHz wall loop and the zero commands are merely harmless;
    # skip_time (default 20 ms) keeps states published before the reset out of the trace. The
    # stepping is still exact, so the 0.1 % of the lockstep test holds unless the host stalls
    # for more than max_catch_up steps (the plant then skips time: it would say so).
    graph.add(PlantNode(context=graph.context, parameter_overrides=[Parameter("mode", value="realtime")]))
    graph.add(ClutchManagerNode(context=graph.context))
    ident = identifier(graph, bits_levels=[5], initial_conditions=[0.15], record_duration=1.0,
                       output=str(tmp_path / "rt.yaml"))
    assert graph.spin_until(lambda: ident.runs and ident.runs[-1].done, 30.0)
    run = ident.runs[-1]
    assert run.error is None, run.error
    assert len(run.outcomes) == 2 * len(METHODS)
    for o in run.outcomes:
        assert o.success, o.message
        assert abs(o.inertia_error) < TOLERANCE and abs(o.damping_error) < TOLERANCE, o.message
    assert node_parameters(run.output, names.CTC_CONTROLLER)["load_damping"] == pytest.approx(0.1, rel=TOLERANCE)
