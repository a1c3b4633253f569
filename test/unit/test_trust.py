"""The trust verdict on a run's actuator_state counts (pure): thresholds, reasons, spans."""
import numpy as np
import pytest

from dvsa_bringup.trust import Counts, Thresholds, counts_from_series, verdict


def test_a_clean_run_is_trustworthy_and_says_its_numbers():
    v = verdict(Counts(steps=3500, watchdog_steps=0, late_steps=12, skipped_steps=0))
    assert v.trustworthy and v.reasons == ()
    assert v.summary() == "trustworthy: 3500 steps, watchdog 0.00 %, late 0.34 %, skipped 0"


@pytest.mark.parametrize("counts, words", [
    # Issue 12's session: the watchdog zeroed 8.6 % of the steps.
    (Counts(70_000, 6020, 0, 0), "watchdog held zero torque on 6020 of 70000 steps (8.60 % > 1 %)"),
    (Counts(1000, 0, 0, 1), "1 steps skipped (the plant jumped over time; allowed: 0)"),
    (Counts(1000, 0, 51, 0), "51 of 1000 steps late (5.10 % > 5 %)"),
])
def test_each_threshold_makes_a_run_untrustworthy_with_a_reason_naming_the_numbers(counts, words):
    v = verdict(counts)
    assert not v.trustworthy and v.reasons == (words,) and v.summary() == "NOT trustworthy: " + words


def test_thresholds_are_inclusive_at_the_limit_and_configurable():
    # 1 % and 5 % exactly are still trustworthy: the limits say "more than".
    assert verdict(Counts(1000, 10, 50, 0)).trustworthy
    assert not verdict(Counts(1000, 11, 0, 0)).trustworthy
    assert verdict(Counts(1000, 0, 0, 3), Thresholds(skipped_steps=3)).trustworthy
    both = verdict(Counts(1000, 20, 60, 2))
    assert len(both.reasons) == 3 and both.as_dict()["counts"] == {"steps": 1000, "watchdog_steps": 20,
                                                                   "late_steps": 60, "skipped_steps": 2}


def test_no_steps_is_no_verdict_and_bad_counts_are_refused():
    assert verdict(Counts(0, 0, 0, 0)).reasons == ("no plant steps recorded (no actuator_state)",)
    with pytest.raises(ValueError, match="late_steps must be a count >= 0"):
        Counts(10, 0, -1, 0)
    with pytest.raises(ValueError, match="watchdog_steps 11 > steps 10"):
        Counts(10, 11, 0, 0)


def test_counts_from_series_take_the_running_counters_over_the_span():
    tripped = np.zeros(100, bool)
    tripped[40:45] = True
    late, skipped = np.arange(100) // 10, np.zeros(100, int)  # 9 late steps by the last message
    # From the plant's first step (step 0): the counters as they stand at the end.
    assert counts_from_series(tripped, late, skipped, np.arange(100)) == Counts(100, 5, 9, 0)
    # A window from step 50 on: what accrued after the window's first message (9 - 5).
    assert counts_from_series(tripped[50:], late[50:], skipped[50:], np.arange(50, 100)) == Counts(50, 0, 4, 0)
    # Messages lost between stamps: the step index still counts the plant's steps.
    assert counts_from_series(tripped[::2], late[::2], skipped[::2], np.arange(0, 100, 2)).steps == 99
    assert counts_from_series(np.zeros(0, bool), [], []) == Counts(0, 0, 0, 0)


def test_the_live_watch_says_once_when_the_run_stops_being_trustworthy():
    from types import SimpleNamespace

    from dvsa_bringup.runner import TrustWatch

    said: list[str] = []
    status = {"step": "0", "watchdog_steps": "0", "late_steps": "0", "skipped_steps": "0"}
    sup = SimpleNamespace(diagnostics={"/dvsa/plant": status})
    watch = TrustWatch(sup, said.append)
    watch()
    assert said == []  # a plant that has not stepped yet (lockstep, waiting for its first answer): no verdict
    status["step"], status["watchdog_steps"] = "1000", "5"
    watch()
    assert said == []  # 0.5 % of the steps at zero torque: still trustworthy
    status["step"], status["watchdog_steps"] = "2000", "60"  # 3 %
    watch()
    watch()
    assert len(said) == 1 and "no longer trustworthy" in said[0] and "watchdog" in said[0]
