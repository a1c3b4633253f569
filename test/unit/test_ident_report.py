"""The Markdown report laid out like the paper's Tables 2 and 3 (dvsa_ident.report). No ROS."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from dvsa_ident.experiment import NO_SPRING, Experiment, Outcome
from dvsa_ident.report import (ALIGNMENT_NOTE, PAPER_TABLES, error_growth_table, identification_tables,
                               percent, side_table, worst_errors)


def result(side, bits, ei=1e-4, eb=-2e-4, method="log_decrement", ic=0.1, success=True, message="ok"):
    return {"side": side, "bits": bits, "method": method, "initial_condition": ic, "cycles": 30,
            "inertia_error": ei if success else math.nan, "damping_error": eb if success else math.nan,
            "success": success, "message": message}


def full_run(scale=1.0):
    return [result(s, b, 1e-4 * b * scale, -2e-4 * scale, m) for m in ("log_decrement", "sine_fit", "coulomb_fit")
            for s in ("motor", "load") for b in range(1, 8)]


def rows(table: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()
            if line.startswith("| ") and not line.startswith("| No.")]


def test_the_papers_values_are_kept_as_printed():
    # Table 2 and 3 of the paper, rows labelled 000..110 (spot checks against the text)
    assert [r[1] for r in PAPER_TABLES["motor"]] == list(range(7))
    assert PAPER_TABLES["motor"][0] == (1, 0b000, 0.3938, 0.1075)
    assert PAPER_TABLES["motor"][6] == (7, 0b110, 0.0111, 0.0035)
    assert PAPER_TABLES["load"][1] == (2, 0b001, 0.5582, 0.2997)
    assert PAPER_TABLES["load"][4] == (5, 0b100, 0.4679, 0.2155)


def test_table_rows_align_by_number_with_our_bits_shown_and_the_papers_beside():
    table = side_table(full_run(), "motor", "log_decrement")
    header = table.splitlines()[0]
    assert "I_m est. (%)" in header and "B_m est. (%)" in header and "paper I_m (%)" in header
    body = rows(table)
    assert len(body) == 7
    # No. 3 is our bits 011 (0.03 % and 0.02 %), beside the paper's row 3 (labelled 010)
    assert body[2] == ["3", "0", "1", "1", "0.0300", "0.0200", "0.1", "30", "010", "0.1986", "0.0445"]
    assert body[6][:4] == ["7", "1", "1", "1"] and body[6][8:] == ["110", "0.0111", "0.0035"]
    load = rows(side_table(full_run(), "load", "sine_fit"))
    assert load[1][8:] == ["001", "0.5582", "0.2997"]


def test_several_initial_conditions_show_the_worst_error():
    res = [result("motor", 1, 1e-4, 1e-4, ic=0.2), result("motor", 1, -5e-4, 2e-4, ic=0.1),
           dict(result("motor", 1, 1e-4, 1e-4, ic=0.1), cycles=12)]
    first = rows(side_table(res, "motor", "log_decrement"))[0]
    assert first[4:8] == ["0.0500", "0.0200", "0.1, 0.2", "12-30"]


def test_bits_0_and_failures_are_listed_under_the_table_with_their_reason():
    res = [result("motor", 0, success=False, message=f"experiment 1: {NO_SPRING}"),
           result("motor", 2, success=False, message="experiment 3: clamp load failed: hardware fault"),
           result("motor", 3)]
    table = side_table(res, "motor", "log_decrement")
    body = rows(table)
    assert body[0][4:6] == ["not run", "not run"] and body[1][4:6] == ["failed", "failed"]
    assert "- bits 000: experiment 1: bits 0 engages no spring" in table
    assert "- bits 010: experiment 3: clamp load failed: hardware fault" in table


def test_tables_for_each_estimator_with_the_alignment_note():
    text = identification_tables(full_run(), conditions="noise-free")
    assert text.startswith("noise-free") and ALIGNMENT_NOTE in text
    assert "bits 000...110" in ALIGNMENT_NOTE and "none for 111" in ALIGNMENT_NOTE
    headings = [line for line in text.splitlines() if line.startswith("### ")]
    assert len(headings) == 6  # 3 estimators x 2 sides
    assert headings[0].startswith("### Table 2") and headings[0].endswith("log_decrement")
    assert headings[3].startswith("### Table 3") and headings[3].endswith("sine_fit")
    assert headings[5].startswith("### Table 3") and headings[5].endswith("coulomb_fit")


def test_outcomes_and_message_like_results_are_accepted():
    exp = Experiment(1, "load", 5, 0.2)
    outcome = Outcome(exp, "sine_fit", 5 * 7.16, 4 * 5 * 7.16, None, message="failed: NaN")
    msg = SimpleNamespace(**result("load", 6, 3e-3, 1e-3, method="sine_fit"))
    body = rows(side_table([outcome, msg], "load", "sine_fit"))
    assert body[4][4] == "failed" and body[5][4:6] == ["0.3000", "0.1000"]


def test_percent_prints_like_the_paper_and_keeps_tiny_errors_visible():
    assert percent(0.003938) == "0.3938" and percent(-0.0005) == "0.0500"
    assert percent(3.2e-14) == "3.2e-12" and percent(math.nan) == "n/a" and percent(0.0) == "0.0000"


def test_worst_errors_and_their_growth_with_the_sensors():
    clean, noisy = full_run(1e-8), full_run(10.0)
    w = worst_errors(noisy)
    assert w[("log_decrement", "motor")] == pytest.approx((7e-3, 2e-3, 7, 7))
    table = error_growth_table({"noise-free": clean, "sensors": noisy})
    lines = table.splitlines()
    assert "noise-free (%)" in lines[0] and "sensors (%)" in lines[0] and "growth" in lines[0]
    assert len(lines) == 2 + 3 * 2 * 2  # estimators x sides x (I, B)
    assert "| log_decrement | motor | I_m | 7.0e-10 | 0.7000 | x1e+09 |" in lines
