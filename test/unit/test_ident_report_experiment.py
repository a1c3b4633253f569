"""The identification experiments as plain values (dvsa_ident.experiment): plan, estimates,
relative errors, aggregation and the parameter file. No ROS."""
from __future__ import annotations

import math
import os
from datetime import datetime, timezone
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from dvsa_ident.errors import OutputError, PlanError
from dvsa_ident.experiment import (MAX_INITIAL_CONDITION, NO_SPRING, Aggregate, Experiment, aggregate,
                                   check_experiment, failed, identify, parameter_yaml, plan_experiments,
                                   relative_error, write_parameter_file, yaml_float)
from dvsa_common.config import node_parameters

N, K0 = 4.0, 7.16
TRUTH = {"motor": (0.005, 0.05), "load": (0.02, 0.1)}
NODES = ("lqr_controller", "ctc_controller")


def ringdown(side: str, bits: int, x0: float = 0.1, duration: float = 2.0, fs: float = 1000.0):
    """Exact free ringdown of the released side (eq. 9), released from rest at x0."""
    inertia, damping = TRUTH[side]
    k = N * bits * K0
    t = np.arange(int(round(duration * fs)) + 1) / fs
    sigma = damping / (2 * inertia)
    omega_d = math.sqrt(k / inertia - sigma**2)
    return t, x0 * np.exp(-sigma * t) * (np.cos(omega_d * t) + sigma / omega_d * np.sin(omega_d * t))


# -- the plan ---------------------------------------------------------------------------------
def test_default_plan_is_the_papers_fourteen_ringdowns_with_cycled_initial_conditions():
    plan = plan_experiments()
    assert [(e.side, e.bits) for e in plan] == [(s, b) for s in ("motor", "load") for b in range(1, 8)]
    assert [e.index for e in plan] == list(range(1, 15))
    assert [e.initial_condition for e in plan[:4]] == [0.1, 0.2, 0.1, 0.2]
    assert all(e.runnable for e in plan)
    motor, load = plan[0], plan[7]
    assert (motor.clamp, motor.reset_position) == ("load", (0.1, 0.0))  # first test: theta_L clamped
    assert (load.clamp, load.reset_position) == ("motor", (0.0, 0.2))   # second test: theta_m clamped


def test_all_combinations_runs_every_initial_condition_at_every_bits_level():
    plan = plan_experiments(["motor"], [1, 2], [0.05, -0.1, 0.25], all_combinations=True)
    assert [(e.bits, e.initial_condition) for e in plan] == [
        (1, 0.05), (1, -0.1), (1, 0.25), (2, 0.05), (2, -0.1), (2, 0.25)]


def test_bits_0_is_refused_because_it_engages_no_spring():
    plan = plan_experiments(["load"], [0, 3], [0.1])
    assert plan[0].problem == NO_SPRING and not plan[0].runnable
    assert "bits 0 engages no spring" in NO_SPRING and "cannot be identified" in NO_SPRING
    assert plan[1].runnable


@pytest.mark.parametrize("ic, says", [
    (0.3, "0.3 rad is at or above the 0.3 rad limit"), (-0.3, "-0.3 rad is at or above"),
    (0.45, "0.45 rad is at or above"), (math.nan, "not finite"), (math.inf, "not finite"),
    (0.0, "0 rad: the springs are not deflected"),
])
def test_initial_conditions_outside_the_papers_range_are_named(ic, says):
    with pytest.raises(PlanError, match=says):
        check_experiment("motor", 1, ic)
    (e,) = plan_experiments(["motor"], [1], [ic])
    assert not e.runnable and says.split(" rad")[0] in e.problem


def test_initial_conditions_just_below_the_limit_are_accepted():
    check_experiment("motor", 7, MAX_INITIAL_CONDITION - 1e-9)
    check_experiment("load", 1, -0.299)


@pytest.mark.parametrize("side, bits, says", [
    ("motor", 8, "bits 8 outside 1..7"), ("motor", -1, "outside 1..7"), ("elbow", 1, "unknown side 'elbow'"),
    ("motor", 1.5, "integer"), ("motor", True, "integer"),
])
def test_bad_sides_and_bits_are_named(side, bits, says):
    with pytest.raises(PlanError, match=says):
        check_experiment(side, bits, 0.1)


@pytest.mark.parametrize("what", ["sides", "bits_levels", "initial_conditions"])
def test_an_empty_plan_is_refused(what):
    args = {"sides": ["motor"], "bits_levels": [1], "initial_conditions": [0.1], what: []}
    with pytest.raises(PlanError, match=f"{what} is empty"):
        plan_experiments(**args)


# -- estimates and errors -----------------------------------------------------------------------
@pytest.mark.parametrize("side, bits", [("motor", 1), ("motor", 7), ("load", 1), ("load", 4)])
def test_identify_recovers_the_truth_with_both_estimators(side, bits):
    # exact traces: floating point only (see test_estimator.py); 1e-8 still proves the mapping
    exp = Experiment(1, side, bits, 0.1)
    outcomes = identify(exp, *ringdown(side, bits), N, K0, TRUTH[side])
    assert [o.method for o in outcomes] == ["log_decrement", "sine_fit", "coulomb_fit"]
    for o in outcomes:
        assert o.success, o.message
        assert o.k_eq == pytest.approx(bits * K0) and o.stiffness == pytest.approx(N * bits * K0)
        assert abs(o.inertia_error) < 1e-8 and abs(o.damping_error) < 1e-8
        assert o.inertia == pytest.approx(TRUTH[side][0], rel=1e-8)
        d = o.as_dict()
        assert d["success"] and d["side"] == side and d["bits"] == bits and d["cycles"] >= 3


def test_without_a_truth_the_errors_are_nan_but_the_numbers_are_there():
    (ld, sf, cf) = identify(Experiment(1, "motor", 2, 0.1), *ringdown("motor", 2), N, K0, None)
    assert ld.success and math.isnan(ld.inertia_error) and math.isnan(sf.damping_error)
    assert ld.inertia == pytest.approx(0.005, rel=1e-8)
    # coulomb_fit on an ideal ringdown: F_c ~ 0 and I within its (tiny) interval of the truth
    assert cf.success and math.isnan(cf.coulomb_friction_error) and cf.coulomb_friction < 1e-6
    assert abs(cf.inertia - 0.005) <= max(cf.as_dict()["inertia_ci"], 1e-10)


def test_a_trace_with_nan_gives_a_failed_result_naming_it():
    t, x = ringdown("load", 3)
    x[100] = math.nan
    for o in identify(Experiment(4, "load", 3, 0.1), t, x, N, K0, TRUTH["load"]):
        assert not o.success and math.isnan(o.inertia)
        assert "NaN" in o.message and "experiment 4 (load side, bits 011, IC 0.1 rad)" in o.message


def test_a_ringdown_with_fewer_than_three_cycles_gives_a_failed_result_with_the_count():
    t, x = ringdown("motor", 1, duration=0.15)  # ~12 Hz: under 2 cycles
    for o in identify(Experiment(1, "motor", 1, 0.1), t, x, N, K0, TRUTH["motor"]):
        # coulomb_fit counts decaying half cycles (it needs 3, i.e. "at least 2" complete cycles' extrema)
        need = "need at least 2" if o.method == "coulomb_fit" else "need at least 3"
        assert not o.success and need in o.message and "usable complete cycle" in o.message


def test_zero_stiffness_gives_a_failed_result_saying_k_eq_is_0():
    # K0 = 0 (a spring that is not there): N*K_eq = 0, no oscillation
    for o in identify(Experiment(1, "motor", 3, 0.1), *ringdown("motor", 3), N, 0.0, TRUTH["motor"]):
        assert not o.success and "K_eq = 0" in o.message


def test_an_experiment_that_cannot_run_fails_with_its_problem_for_both_estimators():
    (e,) = plan_experiments(["motor"], [0], [0.1])
    outs = identify(e, *ringdown("motor", 1), N, K0, TRUTH["motor"])
    assert [o.method for o in outs] == ["log_decrement", "sine_fit", "coulomb_fit"]
    assert all(not o.success and NO_SPRING in o.message and o.k_eq == 0.0 for o in outs)
    assert [o.message for o in failed(e, "clamp failed", N, K0)] == [
        "experiment 1 (motor side, bits 000, IC 0.1 rad): clamp failed"] * 3


def test_relative_errors_are_signed_fractions_and_nan_without_truth():
    assert relative_error(0.0051, 0.005) == pytest.approx(0.02)
    assert relative_error(0.0049, 0.005) == pytest.approx(-0.02)
    for truth in (None, 0.0, math.nan):
        assert math.isnan(relative_error(1.0, truth))


# -- aggregation --------------------------------------------------------------------------------
def test_aggregate_averages_the_successful_configurations_with_their_spread():
    results = [
        {"side": "motor", "bits": b, "method": "log_decrement", "initial_condition": 0.1,
         "inertia": i, "damping": d, "success": True}
        for b, i, d in ((1, 0.0049, 0.050), (2, 0.0050, 0.052), (3, 0.0051, 0.054))
    ] + [
        {"side": "motor", "bits": 4, "method": "log_decrement", "initial_condition": 0.2,
         "inertia": math.nan, "damping": math.nan, "success": False},            # failed: left out
        {"side": "motor", "bits": 1, "method": "sine_fit", "initial_condition": 0.1,
         "inertia": 1.0, "damping": 1.0, "success": True},                        # other method
        SimpleNamespace(side="load", bits=2, method="log_decrement", initial_condition=0.2,
                        inertia=0.02, damping=0.1, success=True),                  # message-like
    ]
    agg = aggregate(results, "log_decrement")
    m = agg["motor_inertia"]
    assert (m.count, m.bits, m.initial_conditions) == (3, (1, 2, 3), (0.1,))
    assert m.mean == pytest.approx(0.005) and m.std == pytest.approx(1e-4)
    assert (m.minimum, m.maximum) == (0.0049, 0.0051)
    assert m.relative_spread == pytest.approx(0.04)
    assert agg["motor_damping"].mean == pytest.approx(0.052)
    assert agg["load_inertia"].count == 1 and agg["load_inertia"].std == 0.0
    assert set(aggregate(results[:3])) == {"motor_inertia", "motor_damping"}  # no load side: absent
    with pytest.raises(ValueError, match="unknown method"):
        aggregate(results, "least_squares")


# -- the parameter file -------------------------------------------------------------------------
@pytest.mark.parametrize("value", [0.005, 1e-05, 2.5e-07, 1e16, 3.0, 0.1 + 0.2, 123456.789])
def test_yaml_floats_stay_floats_in_every_reader(value):
    text = yaml_float(value)
    loaded = yaml.safe_load(f"v: {text}")["v"]
    assert isinstance(loaded, float) and loaded == value  # repr precision: exact round trip


def test_yaml_float_refuses_non_finite_values():
    with pytest.raises(ValueError, match="non-finite"):
        yaml_float(math.nan)


def aggregates(sides=("motor", "load")):
    values = {"motor_inertia": 0.00501, "motor_damping": 0.0499, "load_inertia": 0.0201, "load_damping": 0.1002}
    return {name: Aggregate(name, "log_decrement", v, v * 1e-3, v * 0.999, v * 1.001, 7, (1, 2, 3, 4, 5, 6, 7),
                            (0.1, 0.2))
            for name, v in values.items() if name.split("_")[0] in sides}


def test_parameter_file_has_a_section_per_controller_with_the_four_parameters(tmp_path):
    when = datetime(2024, 5, 1, 12, 0, tzinfo=timezone.utc)
    text = parameter_yaml(aggregates(), NODES, "log_decrement", when)
    path = write_parameter_file(tmp_path / "p.yaml", text)
    data = yaml.safe_load(path.read_text())
    assert set(data) == {"/**/lqr_controller", "/**/ctc_controller"}
    for node in NODES:
        params = node_parameters(path, node, "/dvsa")  # the project's loader, as for --params-file
        assert params == {"motor_inertia": 0.00501, "motor_damping": 0.0499,
                          "load_inertia": 0.0201, "load_damping": 0.1002}
    assert "Method: log_decrement" in text and "2024-05-01T12:00:00+00:00" in text
    assert "mean of 7 (bits 1, 2, 3, 4, 5, 6, 7; IC 0.1, 0.2 rad): std 5.01e-06" in text
    assert "min 0.00500499" in text and "max 0.00501501" in text


def test_parameter_file_names_what_was_not_identified():
    text = parameter_yaml(aggregates(("motor",)), NODES, "sine_fit")
    assert "Not identified (no successful experiment): load_inertia, load_damping" in text
    assert "load_inertia:" not in text.replace("# Not identified", "")
    assert yaml.safe_load(text)["/**/lqr_controller"]["ros__parameters"]["motor_inertia"] == 0.00501
    with pytest.raises(ValueError, match="nothing to write"):
        parameter_yaml({}, NODES, "log_decrement")


def test_parameter_file_is_written_atomically_into_a_new_folder(tmp_path):
    path = write_parameter_file(tmp_path / "a" / "b" / "p.yaml", "x: 1.0\n")
    assert path.read_text() == "x: 1.0\n" and oct(path.stat().st_mode & 0o777) == "0o644"
    write_parameter_file(path, "x: 2.0\n")  # replaces
    assert path.read_text() == "x: 2.0\n"
    assert os.listdir(path.parent) == ["p.yaml"]  # no temporary file left behind


def test_an_unwritable_output_is_a_clear_error_naming_the_path(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OutputError, match=r"cannot write the identified parameters to .*file/p\.yaml"):
        write_parameter_file(blocker / "p.yaml", "x: 1.0\n")
    (tmp_path / "dir.yaml").mkdir()
    with pytest.raises(OutputError, match="is a directory"):
        write_parameter_file(tmp_path / "dir.yaml", "x: 1.0\n")
    assert blocker.read_text() == "not a folder"
