"""The PD example, first without ROS, then on the emulated actuator with the dvsa test kit's fixtures.

``run_scenario`` and ``dvsa_graph`` come from the kit (dvsa_bringup.testing, loaded by pytest through
its ``pytest11`` entry point); the package must be installed (``pip install -e examples/dvsa_pd``)
so that the graph's nodes find ``pd`` in the registry.
"""
from __future__ import annotations

import numpy as np
import pytest
from dvsa_control import registry
from dvsa_control.controller import Clutch
from dvsa_control.simulate import simulate
from dvsa_control.trajectory import paper_reference
from dvsa_sim import model
from dvsa_sim.model import ActuatorParams

from dvsa_pd import PdController, PdError

pytestmark = pytest.mark.skipif("pd" not in registry.names(),
                                reason="dvsa_pd is not installed: pip install -e examples/dvsa_pd")


def test_the_feedforward_inverts_the_nominal_model_on_the_reference():
    # Springs deflected and preloaded (phi != 0), mid-move: the model's accelerations at the reference
    # state under the feedforward torques are the reference's. Only rounding differs (~1e-13 rad/s^2).
    params, clutch = ActuatorParams(), Clutch(5, np.array([0.01, 0.0, -0.02]))
    ref = paper_reference().reference(1.2)
    q = np.array([ref.position[0], ref.velocity[0], ref.position[1], ref.velocity[1]])
    u = PdController(params).feedforward(ref, clutch)
    dq = model.accelerations(q, u, clutch.bits, clutch.phi, params)
    np.testing.assert_allclose(dq[[1, 3]], ref.acceleration, rtol=0, atol=1e-9)  # dq/dt: [w_m, a_m, w_L, a_L]


def test_gains_out_of_range_and_the_underactuated_variant_are_refused():
    with pytest.raises(PdError, match=r"kd must be in \[0, 5\], got \[9.0, 9.0\]"):
        registry.make_controller("pd", ActuatorParams(), 1e-3, kd=9.0)
    with pytest.raises(PdError, match="underactuated=True is not supported"):
        registry.make_controller("pd", ActuatorParams(), 1e-3, underactuated=True)


def test_pd_tracks_the_papers_cubic_without_ros():
    # The feedforward does almost all the work: about 7e-6 deg RMS (CTC: 9e-6, LQR: 0.06).
    result = simulate(registry.make_controller("pd", ActuatorParams(), 1e-3), paper_reference(), 7, 3.5)
    assert np.degrees(np.sqrt(np.mean(result.error**2, axis=0))).max() < 2e-5


@pytest.fixture(scope="module")
def simulated_rms() -> float:
    """Worst-axis RMS [deg] of the no-ROS simulation of paper-pd-bits7, the graph's yardstick."""
    result = simulate(PdController(ActuatorParams()), paper_reference(), 7, 3.5)
    return float(np.degrees(np.sqrt(np.mean(result.error**2, axis=0))).max())


def test_on_the_graph_pd_tracks_as_in_simulation_within_the_torque_limit(run_scenario, simulated_rms):
    run = run_scenario("paper-pd-bits7", in_process=True)
    # Lockstep repeats the simulation step for step; the contract allows the graph 5 % more RMS.
    assert run.samples >= 3500
    assert run.worst_rms_deg <= 1.05 * simulated_rms, (run.rms_error_deg, simulated_rms)
    assert max(run.peak_torque_Nm.values()) < 35.0
    assert run.energy_J["total"] > 0.0 and run.bag.is_dir()


def test_pd_beside_the_built_in_controllers(run_scenario):
    # One row per controller, as in the report's tracking table; printed for the reader (pytest -s).
    runs = {kind: run_scenario("paper-lqr-switching", controller=kind, in_process=True)
            for kind in ("lqr", "ctc", "mpc", "pd")}
    print("\n" + "\n".join([runs["pd"].table().splitlines()[0], runs["pd"].table().splitlines()[1]]
                           + [r.table().splitlines()[-1] for r in runs.values()]))
    assert runs["pd"].worst_rms_deg < 0.01 * runs["lqr"].worst_rms_deg  # LQR has no feedforward
    assert all(max(r.peak_torque_Nm.values()) <= 35.0 for r in runs.values())


def test_as_separate_processes_like_dvsa_scenario(run_scenario, simulated_rms):
    # The generic `controller` executable with -p kind:=pd, beside plant, clutch manager, recorder.
    run = run_scenario("paper-pd-bits7", kp=[20.0, 60.0])
    assert run.scenario.extra_parameters == {"kp": [20.0, 60.0]}
    assert all(code == 0 for code in run.codes.values()), run.codes
    assert run.worst_rms_deg < 2 * simulated_rms  # other gains: the same order, not the same number
