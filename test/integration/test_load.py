"""Realtime control survives a loaded host: one trial per controller (bench/bench_load.py runs 20)."""
import numpy as np
import pytest
from dvsa_control import registry
from dvsa_harness.load import run_trial


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["lqr", "ctc", "mpc"])
def test_the_paper_reference_in_realtime_with_a_cpu_hog_and_stopped_controller(tmp_path, controller):
    assert controller in registry.names()
    trial = run_trial(controller, tmp_path / controller, np.random.default_rng(7), stops=2)
    # No wind-up, no divergence, at the target at the end (thresholds and why: dvsa_harness/load.py).
    assert not trial.failures, (trial, trial.failures)
