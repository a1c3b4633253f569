"""A 30 s soak of the full realtime graph (the 10 min one is bench/bench_soak.py): correctness only."""
from __future__ import annotations

from dvsa_harness.longrun import run_realtime_graph


def test_thirty_seconds_with_a_switch_every_second_loses_nothing(tmp_path):
    r = run_realtime_graph(tmp_path, 30.0, switch_period=1.0)
    js, c = r["joint_states"], r["controller"]
    assert js["lost_plant_to_recorder"] == 0 and js["duplicates"] == 0
    assert js["recorded"] == js["published_expected"] > 30_000
    assert c["lost_controller_to_plant"] == 0, c
    # The controller answers the newest state: states it passed over in a stall are counted, not answered
    # late (issue 14); what it answers, it answers in stamp order (the fraction is a benchmark figure).
    assert c["answers_in_stamp_order"] and 0 < c["answered"] <= c["states_in_span"], c
    assert r["switches"]["requested"] >= 29 and r["switches"]["observed"] == r["switches"]["requested"]
    assert not r["bag_truncated"]
    assert set(r["processes"]) == {"plant", "clutch_manager", "lqr_controller", "recorder"}
