"""Faults injected into the running graph (realtime unless said): each is survived and loses nothing.

The injections and observations live in dvsa_bringup.faults (bench/faults.py prints the same as
a table); here each result's figures are asserted. No timing asserts beyond the plant's own
contract in graph time (watchdog within command_timeout + 1 step).
"""
from __future__ import annotations

import signal

import pytest

from dvsa_harness import faults


def check(r: dict) -> None:
    assert r["ok"], f"{r['fault']}: expected {r['expected']}; observed {r['observed']}"
    assert r["lost"] == 0, r["observed"]


def test_killed_controller_trips_the_watchdog_and_a_restart_resumes_without_a_torque_step(tmp_path):
    r = faults.controller_killed(tmp_path)
    check(r)
    assert r["zeroed"] and r["recovered"]
    assert r["first_torque"] <= faults.RESTART_TORQUE_BOUND
    assert r["gap_missing"] == 0 and r["gap_states"] > 500  # joint_states kept coming while it was gone


def test_restarted_clutch_manager_learns_the_plants_bits_and_switches_nothing(tmp_path):
    r = faults.clutch_manager_restarted(tmp_path)
    check(r)
    assert r["bits_after_set"] == [5] and set(r["republished"]) == {5}


def test_lockstep_plant_holds_without_a_controller_and_resumes_with_a_new_one(tmp_path):
    r = faults.lockstep_controller_gone(tmp_path)
    check(r)
    assert r["held_after"] - r["held"] <= faults.DT + 1e-9 and r["resumed"]


def test_stalled_plant_catches_up_or_reports_the_skipped_time(tmp_path):
    r = faults.stalled_plant(tmp_path)
    check(r)
    assert r["consistent"], "stamps must equal steps run + steps skipped"
    assert r["late_steps"] >= 150 and r["skipped_steps"] >= 250


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_signalled_recorder_leaves_a_bag_that_reads_back_and_analyzes(tmp_path, sig):
    r = faults.recorder_signalled(tmp_path, sig)
    check(r)
    assert r["truncated"] == (sig == signal.SIGKILL) == r["analyze_says_truncated"]
    assert r["analyze_code"] == 0


def test_node_crash_under_dvsa_scenario_stops_the_rest_and_names_it(tmp_path):
    r = faults.crash_under_dvsa(tmp_path)
    check(r)
    assert r["exit_code"] == 1 and "'lqr_controller' exited with code -9" in r["stderr"]
    assert not r["truncated"] and r["left"] == []
