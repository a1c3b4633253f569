"""The identification procedure on the in-process port: the same experiments the node runs over ROS."""
from dvsa_ident.experiment import METHODS, plan_experiments
from dvsa_ident.procedure import InProcessPort, RunReport, Settings, run_plan, write_results
from dvsa_sim.model import ActuatorParams
from dvsa_sim.plant import Plant, Sensor


def test_the_in_process_port_identifies_the_true_parameters_noise_free(tmp_path):
    params = ActuatorParams()
    port = InProcessPort(Plant(params, 1e-3, bits=0))
    plan = plan_experiments(("motor", "load"), (2, 7), (0.1,))
    report = run_plan(port, plan, params, Settings(record_duration=2.0), RunReport(1))
    ok = [o for o in report.outcomes if o.success]
    assert len(ok) == len(report.outcomes) == 4 * len(METHODS)
    # Noise-free exact-ZOH ringdowns: the estimators' own tolerance (Tables 2-3 target 0.05 %).
    assert max(max(abs(o.inertia_error), abs(o.damping_error)) for o in ok) < 5e-4
    assert not port.plant.actuator.motor_clamped and not port.plant.actuator.load_clamped  # released
    path = write_results(report, "log_decrement", tmp_path / "p.yaml", ["lqr_controller"])
    assert path is not None and "motor_inertia" in path.read_text()


def test_sensors_degrade_the_estimates_but_within_the_one_percent_target():
    params = ActuatorParams()
    port = InProcessPort(Plant(params, 1e-3, sensor=Sensor(4096, 1e-4, seed=2)))
    plan = plan_experiments(("motor",), (7,), (0.2,))
    report = run_plan(port, plan, params, Settings(record_duration=2.0), RunReport(1))
    errors = [abs(o.inertia_error) for o in report.outcomes if o.success]
    assert errors and max(errors) < 0.01 and max(errors) > 1e-9  # quantization shows, within 1 %
