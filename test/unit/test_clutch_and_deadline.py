"""Clutch plans and the realtime deadline scheduler (pure, with a fake clock)."""
import pytest

from dvsa_sim.clutch import MAX_SCHEDULE_ENTRIES, ClutchPlan, validate_schedule
from dvsa_sim.deadline import DeadlineScheduler
from dvsa_sim.errors import InvalidScheduleError

DT = 1e-3


def test_paper_schedule_gives_bits_2_5_7_on_their_intervals():
    plan = ClutchPlan(2, 0.0, validate_schedule([1.0, 2.0], [5, 7], now=0.0))
    steps = {k: plan.bits_at(k * DT, tolerance=DT / 2) for k in (0, 999, 1000, 1999, 2000, 3000)}
    assert steps == {0: 2, 999: 2, 1000: 5, 1999: 5, 2000: 7, 3000: 7}


def test_advanced_plan_folds_passed_switches():
    plan = ClutchPlan(2, 0.0, ((1.0, 5), (2.0, 7)))
    later = plan.advanced(1.5)
    assert (later.bits, later.since, later.schedule) == (5, 1.0, ((2.0, 7),))
    assert plan.advanced(0.5) is plan


@pytest.mark.parametrize("times, bits, reason", [
    ([], [], "empty"),
    ([1.0, 0.5], [1, 2], "strictly increasing"),
    ([1.0, 1.0], [1, 2], "strictly increasing"),
    ([1.0], [1, 2], "pair up"),
    ([1.0], [8], "0..7"),
    ([-1.0], [3], "in the past"),
    ([float("nan")], [3], "not finite"),
    ([float(i + 1) for i in range(MAX_SCHEDULE_ENTRIES + 1)], [1] * (MAX_SCHEDULE_ENTRIES + 1), "at most"),
])
def test_bad_schedules_are_refused_with_the_reason(times, bits, reason):
    with pytest.raises(InvalidScheduleError, match=reason):
        validate_schedule(times, bits, now=0.0)


def test_scheduler_runs_one_step_per_period_on_time():
    s = DeadlineScheduler(DT, t0=100.0)
    total = sum(s.due(100.0 + k * DT + 1e-5) for k in range(60_000))
    assert total == 60_000 and s.late_steps == 0 and s.skipped_steps == 0


def test_scheduler_catches_up_after_a_stall_and_counts_late_steps():
    s = DeadlineScheduler(DT, t0=0.0, max_catch_up=200)
    assert s.due(0.0005) == 1          # step 0 is due at t0
    assert s.due(0.0505) == 50         # a 50 ms stall: 50 steps run back to back
    assert s.late_steps == 49 and s.skipped_steps == 0
    assert s.steps == 51               # = elapsed / dt + 1: no drift


def test_scheduler_skips_past_the_catch_up_limit_and_says_how_many():
    s = DeadlineScheduler(DT, t0=0.0, max_catch_up=100)
    s.due(0.0)
    ran = s.due(0.2)                   # 200 steps due after a 200 ms stall
    assert ran == 100 and s.skipped_steps == 100
    assert s.steps + s.skipped_steps == 201   # run + skipped still equals elapsed time
    assert s.next_deadline() == pytest.approx(0.201)


def test_scheduler_does_nothing_before_the_next_deadline():
    s = DeadlineScheduler(DT, t0=0.0)
    s.due(0.0)
    assert s.due(0.0009) == 0


def test_scheduler_behind_counts_due_steps_without_running_them():
    s = DeadlineScheduler(0.001, 0.0, max_catch_up=50)
    assert s.behind(0.0105) == 11 and s.steps == 0  # steps 0..10 are due, none run
    s.due(0.0105)
    assert s.behind(0.0105) == 0 and s.behind(0.0115) == 1


def test_sixty_seconds_of_fake_clock_with_stalls_accounts_for_every_step():
    """Steps run + skipped = elapsed / dt exactly, whatever the wake-up pattern (no drift)."""
    import numpy as np

    rng = np.random.default_rng(3)
    s = DeadlineScheduler(0.001, 0.0, max_catch_up=200)
    now, run = 0.0, 0
    while now < 60.0:
        now += float(rng.choice([0.001, 0.0013, 0.004, 0.05, 0.3], p=[0.9, 0.05, 0.03, 0.015, 0.005]))
        run += s.due(now)
    assert run + s.skipped_steps + s.behind(now) == int(np.floor(now / 0.001 + 1e-9)) + 1
    assert s.late_steps > 0 and s.skipped_steps > 0
