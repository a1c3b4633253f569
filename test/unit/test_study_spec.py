"""Bad study files are refused before any work, naming the key, its line and what is valid."""
from __future__ import annotations

import textwrap

import pytest
from dvsa_control import registry

from dvsa_bringup.study import spec
from dvsa_bringup.study.cli import main

GOOD = """\
name: tiny
seed: 3
scenario: smoke
controllers: [lqr, ctc]
parameters:
  K0: {dist: uniform, low: 0.9, high: 1.1}
  I_m: {dist: lognormal, median: 1.0, sigma: 0.1}
design: {type: montecarlo, samples: 8}
chunk_size: 4
"""


def write(tmp_path, text):
    path = tmp_path / "study.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def refused(tmp_path, text) -> str:
    with pytest.raises(spec.StudyError) as exc:
        spec.load(write(tmp_path, text))
    return str(exc.value)


def test_the_examples_and_a_good_file_load(tmp_path):
    study = spec.load(write(tmp_path, GOOD))
    assert study.varied == ["K0", "I_m"] and [c.name for c in study.controllers] == ["lqr", "ctc"]
    assert study.scenario.duration == pytest.approx(0.6) and study.plant.k0 == pytest.approx(7.16)
    for name in ("mismatch-sobol", "mismatch-montecarlo", "stiffness-inertia-grid"):
        spec.load(spec.Path(__file__).parents[2] / "config" / "studies" / f"{name}.yaml")


def test_unknown_parameter_names_the_line_and_the_valid_names(tmp_path):
    msg = refused(tmp_path, GOOD.replace("  K0:", "  K1:"))
    assert "line 6" in msg and "'K1'" in msg and "I_m, I_L, B_m, B_L, K0" in msg


def test_low_above_high_is_refused(tmp_path):
    msg = refused(tmp_path, GOOD.replace("low: 0.9, high: 1.1", "low: 1.2, high: 1.1"))
    assert "line 6" in msg and "low = 1.2 > high = 1.1" in msg


def test_unknown_distribution_lists_the_known_ones(tmp_path):
    msg = refused(tmp_path, GOOD.replace("dist: lognormal", "dist: weibull"))
    assert "line 7" in msg and "'weibull'" in msg and "uniform, normal, lognormal" in msg


def test_yaml_syntax_error_gives_the_line(tmp_path):
    msg = refused(tmp_path, GOOD.replace("design: {type: montecarlo, samples: 8}", "design: {type: montecarlo"))
    # Where the parser gave up (the next key) and where the unclosed mapping starts.
    assert "line 9: invalid YAML" in msg and "flow mapping that starts on line 8" in msg
    assert "line 7: invalid YAML" in refused(tmp_path, GOOD.replace("  I_m:", "\tI_m:"))


def test_a_key_given_twice_is_refused_with_both_lines(tmp_path):
    msg = refused(tmp_path, GOOD.replace("  I_m:", "  K0: 1.0\n  I_m:"))
    assert "line 7, key 'K0': given twice (also on line 6)" in msg


def test_a_distribution_without_dist_says_which_are_known(tmp_path):
    msg = refused(tmp_path, GOOD.replace("{dist: uniform, low: 0.9, high: 1.1}", "{low: 0.9, high: 1.1}"))
    assert "line 6" in msg and "K0 needs dist: one of uniform, normal, lognormal" in msg


def test_a_bad_file_is_refused_by_the_command_before_any_work(tmp_path, capsys):
    bad = write(tmp_path, GOOD.replace("low: 0.9, high: 1.1", "low: 1.2, high: 1.1"))
    assert main(["--runs", str(tmp_path / "runs"), str(bad), "--workers", "2", "--no-progress"]) == 2
    assert "line 6, key 'low'" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # no run folder, no cluster started


def test_nonideal_effects_not_in_the_plant_yet_are_refused_as_such(tmp_path):
    msg = refused(tmp_path, GOOD.replace("parameters:\n", "parameters:\n  coulomb_friction: 0.1\n"))
    assert "no coulomb_friction yet" in msg and "line 6" in msg


def test_a_normal_ratio_that_can_go_negative_is_refused(tmp_path):
    msg = refused(tmp_path, GOOD.replace("{dist: uniform, low: 0.9, high: 1.1}", "{dist: normal, mean: 1.0, std: 0.3}"))
    assert "K0 must stay > 0" in msg and "lognormal" in msg


def test_unknown_controller_and_option(tmp_path):
    assert f"registered: {', '.join(registry.names())}" in refused(tmp_path, GOOD.replace("[lqr, ctc]", "[lqr, pid]"))
    msg = refused(tmp_path, GOOD.replace("[lqr, ctc]", "[{kind: ctc, options: {kq: 3}}]"))
    assert "'kq'" in msg and "kp" in msg


def test_grid_needs_two_uniform_parameters(tmp_path):
    msg = refused(tmp_path, GOOD.replace("{type: montecarlo, samples: 8}", "{type: grid, steps: 3}"))
    assert "grid needs exactly 2 varied parameters with uniform ranges" in msg


def test_unreachable_scheduler_is_refused_within_the_bounded_wait(tmp_path, capsys):
    import time

    start = time.monotonic()
    code = main(["--runs", str(tmp_path / "runs"), str(write(tmp_path, GOOD)), "--scheduler", "tcp://127.0.0.1:9",
                 "--connect-timeout", "2", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "no scheduler answered within 2 s" in err
    assert time.monotonic() - start < 15  # 2 s wait plus imports; never the default unbounded retry
    assert not (tmp_path / "runs").exists()  # refused before any run folder or work


def test_a_scheduler_address_without_protocol_is_refused_with_the_form(tmp_path, capsys):
    code = main(["--runs", str(tmp_path / "runs"), str(write(tmp_path, GOOD)), "--scheduler", "127.0.0.1:8786"])
    assert code == 2 and "give protocol://host:port, e.g. tcp://127.0.0.1:8786" in capsys.readouterr().err
