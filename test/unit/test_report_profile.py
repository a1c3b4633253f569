"""report.md pieces: registry-driven findings, the profile's rows, Table 4's window and released energy."""
from __future__ import annotations


import numpy as np
import pytest
from dvsa_bringup import report
from dvsa_bringup.scenarios import Scenario
from dvsa_bringup.summary import move_window, released_energy
from dvsa_ident.report import profile_table
from dvsa_sim.model import ActuatorParams
from dvsa_sim.power import mean_power, signed_work


def summary(rms: float, energy: float, work: float = 0.0, released: float = 0.0) -> dict:
    return {"tracking": {"motor": {"rms_error_deg": rms, "max_error_deg": 2 * rms},
                         "load": {"rms_error_deg": rms / 2, "max_error_deg": rms}},
            "power": {"motor": {"mean_power_W": energy / 3, "energy_J": energy, "signed_work_J": work},
                      "load": {"mean_power_W": 0.0, "energy_J": 0.0, "signed_work_J": 0.0},
                      "total": {"mean_power_W": energy / 3, "energy_J": energy, "signed_work_J": work},
                      "window_s": 3.0},
            "stiffness": {"switches": [], "released": [{"t_s": 1.0, "from": 2, "to": 5, "released_J": released}]}}


def scen(name: str, controller: str) -> Scenario:
    return Scenario(name, controller, "lockstep", 3.5, 7, (), (), section="5.2.1")


def test_findings_compare_every_registered_controller_that_ran() -> None:
    runs = {"paper-lqr-bits7": summary(0.06, 0.0104), "paper-ctc-bits7": summary(9e-6, 0.005),
            "paper-mpc-bits7": summary(4e-7, 0.006)}
    lines = report.findings(runs, {n: scen(n, n.split("-")[1]) for n in runs})
    assert len(lines) == 1
    assert "MPC tracks most closely" in lines[0] and "CTC spends least" in lines[0] and "differs" in lines[0]


def test_table4_shows_the_profile_rows_signed_work_and_released_energy() -> None:
    runs = {"deflection-ctc-switching": summary(1e-5, 4.0, 3.9, 0.015)}
    prof = {"deflection-ctc-switching": summary(1e-3, 4.4, 4.2, 0.02)}
    text = report.table4(runs, {n: scen(n, "ctc") for n in runs}, "deflection-", prof, "realistic")
    rows = [line for line in text.splitlines() if "deflection-ctc-switching" in line]
    assert len(rows) == 2 and rows[1].startswith("| realistic: deflection-ctc-switching")
    assert rows[0].endswith("| 0.015 |") and "3.9 / 0 / 3.9" in rows[0]


def test_mean_power_over_a_window_and_signed_work() -> None:
    t = np.linspace(0.0, 3.5, 3501)
    T = np.where(t <= 3.0, 2.0, 0.0)[:, None] * np.ones((1, 2))
    w = np.ones_like(T) * np.array([1.0, -1.0])
    # 2 N*m at +-1 rad/s for 3 s: 6 J of |T w| per axis (trapezoid loses half a step at the edge, 1e-3 J).
    assert mean_power(t, T, w, 3.0) == pytest.approx([2.0, 2.0], abs=1e-3)
    assert mean_power(t, T, w) == pytest.approx([6.0 / 3.5, 6.0 / 3.5], abs=1e-3)
    assert signed_work(t, T, w) == pytest.approx([6.0, -6.0], abs=2e-3)


def test_move_window_is_the_reference_move() -> None:
    t = np.arange(0, 3501) * 1e-3
    pos = np.minimum(t, 3.0)[:, None] * np.ones((1, 2))
    assert move_window(t, pos) == pytest.approx(3.0, abs=1e-9)


class _Act:
    def __init__(self) -> None:
        self.t = np.array([0.999, 1.0])
        self.bits = np.array([2, 5])  # spring 1 (2 K0) disengages, springs 0 and 2 engage
        self.deflection = np.array([0.05, 0.05])
        self.engage_deflection = np.array([[0.0, 0.01, 0.0], [0.05, 0.0, 0.05]])


def test_released_energy_is_the_disengaging_springs_stored_energy() -> None:
    p = ActuatorParams()
    out = released_energy(_Act(), p)
    # Spring 1 has 2 K0, rest deflection 0.01: 0.5 * N * 2 K0 * 0.04^2.
    assert out == [{"t_s": 1.0, "from": 2, "to": 5,
                    "released_J": pytest.approx(0.5 * p.gear_ratio * 2 * p.k0 * 0.04 ** 2, rel=1e-12)}]


def test_profile_table_puts_ideal_profile_and_paper_side_by_side() -> None:
    ideal = [{"side": "motor", "bits": 1, "method": "log_decrement", "initial_condition": 0.1, "cycles": 10,
              "inertia_error": 1e-12, "damping_error": 1e-12, "success": True, "message": ""}]
    prof = [{**ideal[0], "inertia_error": 0.0076, "damping_error": 1.02},
            {**ideal[0], "method": "coulomb_fit", "inertia_error": -2e-5, "damping_error": 0.0027,
             "coulomb_friction_error": -0.0022}]
    text = profile_table(ideal, prof, "motor", "realistic")
    row = [line for line in text.splitlines() if line.startswith("| 1 |")][0]
    assert "0.7600 / 102.0000" in row and "0.0020 / 0.2700 / 0.2200" in row and "0.3938 / 0.1075" in row
