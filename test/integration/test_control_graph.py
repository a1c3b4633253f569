"""Plant + clutch manager + controller in one process (EventsExecutor, lockstep) against simulate().

The graph is the test kit's (``dvsa_graph``, dvsa_bringup.testing): it puts the reference and the
schedule in place and waits until every controller holds them before it starts the plant.

The reference and the stiffness schedule are in place before the plant starts, with the
reference starting at T0 = 0.5 s of sim time: until then the plant rests at zero with zero torque
(both controllers hold the first measured position exactly), so from T0 on the graph must repeat
the no-ROS baseline step for step. The contract allows the graph 5 % more RMS error.
"""
from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from dvsa_control.registry import make_controller
from dvsa_control.simulate import simulate
from dvsa_control.trajectory import PAPER_ANGLE, paper_reference
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams
from dvsa_common.rosutil import from_ns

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


@pytest.fixture
def graph(dvsa_graph):
    return dvsa_graph(wait=WAIT)


def rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(x**2, axis=0))


@pytest.mark.parametrize("kind, scenario, underactuated", [
    ("lqr", "bits7", False), ("lqr", "switching", False), ("ctc", "bits7", False), ("ctc", "switching", False),
    ("lqr", "switching", True), ("ctc", "switching", True)])
def test_graph_tracks_the_paper_cubic_like_the_no_ros_simulation(graph, kind, scenario, underactuated):
    bits, schedule = (7, ()) if scenario == "bits7" else (2, SWITCHES)
    graph.controller(kind, underactuated=underactuated)
    plant = graph.start(bits, schedule, reference=paper_message(T0_NS), start=T0_NS * 1e-9)
    steps = 3000
    graph.run_until(T0_NS + steps * DT_NS)
    q = graph.trace(T0_NS, steps)
    ref = paper_reference()
    baseline = simulate(make_controller(kind, ActuatorParams(), 1e-3, underactuated=underactuated), ref,
                        ClutchPlan(bits, 0.0, schedule), 3.0)
    err_graph = q[:, [0, 2]] - baseline.reference
    # Everything before T0 was an exact rest: the graph starts where the baseline starts.
    assert np.all(graph.trace(T0_NS, 0) == 0.0)
    assert np.all(rms(err_graph) <= 1.05 * rms(baseline.error)), (rms(err_graph), rms(baseline.error))
    # Lockstep is deterministic and uses the same arithmetic: in practice the traces agree to rounding.
    assert np.max(np.abs(q - baseline.q)) < 1e-9
    assert plant.plant.stale == 0 and plant.rejected == 0


@pytest.mark.parametrize("first, second", [("lqr", "ctc"), ("ctc", "lqr")])
def test_one_controller_drops_in_for_the_other_mid_run(graph, first, second):
    # Same topics, same behaviour: replacing the node mid-trajectory keeps the plant stepping and tracking.
    node = graph.controller(first)
    graph.start(7, reference=paper_message(T0_NS), start=T0_NS * 1e-9)
    graph.run_until(T0_NS + 1500 * DT_NS)
    graph.remove(node)
    swap = (graph.latest - T0_NS) // DT_NS
    graph.controller(second)  # gets the latched reference and clutch plan like the first one did
    graph.run_until(T0_NS + 3500 * DT_NS)
    stamps = sorted(k for k in graph.joints if k <= T0_NS + 3500 * DT_NS)
    assert np.all(np.diff(stamps) == DT_NS), "the plant's time has a gap"
    assert all(s in graph.commands for s in stamps[:-1]), "a state went unanswered"
    q = graph.trace(T0_NS, 3500)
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
    graph.publish_reference(paper_message(T0_NS))
    graph.spin_until(lambda: node.loop.holder.trajectory is not None, what="the first reference")
    kept = node.loop.holder.trajectory
    bad = [paper_message(0) for _ in range(4)]
    bad[0].points[1].positions = [float("nan"), 0.0]
    bad[1].joint_names = ["motor", "elbow"]
    bad[2].points[1].time_from_start = Duration(sec=0)
    bad[3].points[1].velocities = [0.0]
    for i, msg in enumerate(bad, 1):  # one at a time: the latched topic keeps only the newest
        graph.publish_reference(msg)
        graph.spin_until(lambda: node.refused_references == i, what=f"refusal {i}")
    assert node.loop.holder.trajectory is kept and node.loop.holder.start == T0_NS * 1e-9


@pytest.mark.slow
def test_the_kit_records_the_same_run_in_process_and_as_processes(run_scenario):
    # The kit's two graphs (the dvsa command's processes, and in-process), both lockstep from t = 0 on
    # the same nominal model: the recorded states agree on every common stamp. The processes stop a
    # few steps after the end (their SIGINT lands while lockstep still runs), so the metrics cover
    # 0-10 more samples of the final hold, whose error is ~1e-9 deg: 1 % on the RMS covers that.
    from dvsa_bringup.bag import read_run

    inside = run_scenario("paper-ctc-switching", in_process=True)
    outside = run_scenario("paper-ctc-switching")
    a, b = read_run(inside.bag).joint_states, read_run(outside.bag).joint_states
    common, ia, ib = np.intersect1d(a.stamp_ns, b.stamp_ns, return_indices=True)
    assert common.size >= 3500
    assert np.max(np.abs(a.position[ia] - b.position[ib])) < 1e-12
    assert 3500 <= inside.samples <= outside.samples <= 3500 + 50
    for axis in ("motor", "load"):
        assert inside.rms_error_deg[axis] == pytest.approx(outside.rms_error_deg[axis], rel=1e-2)
        assert inside.max_error_deg[axis] == pytest.approx(outside.max_error_deg[axis], rel=1e-9)
    assert all(code == 0 for code in outside.codes.values()), outside.codes
