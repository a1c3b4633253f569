"""Tracking, power and energy of the LQR servo and the CTC on the paper's scenarios (no ROS).

For each controller x scenario (bits 7 for 3 s; bits 2 -> 5 -> 7 at 1 s and 2 s) and each reference
set (paper-*: both joints 0 -> 10 deg in 3 s; deflection-*: motor to 10 deg, load to 5 deg), runs
dvsa_control.simulate (the lockstep graph's step order) and prints RMS and max tracking error of
theta_m and theta_L [deg], mean |T omega| power [W] and energy [J] per axis and in total (the
columns of the paper's Table 4), then the underactuated variant (T_in only, tracking theta_L).

    .venv/bin/python bench/bench_control.py [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

try:
    from dvsa_control.controller import make_controller
except ImportError:  # a checkout without the packages installed
    root = Path(__file__).resolve().parents[1]
    sys.path[:0] = [str(root / "src" / "dvsa_sim"), str(root / "src" / "dvsa_control")]
    from dvsa_control.controller import make_controller
from dvsa_control.simulate import metrics, simulate
from dvsa_control.trajectory import paper_reference
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams

PLANS = {"bits7": ClutchPlan(7), "2-5-7": ClutchPlan(2, 0.0, ((1.0, 5), (2.0, 7)))}
REFERENCES = {"paper": paper_reference(), "deflection": paper_reference(load_angle=math.radians(5.0))}
DURATION = 3.0


def run(kind: str, reference: str, plan: str, underactuated: bool) -> dict:
    params = ActuatorParams()
    start = time.perf_counter()
    result = simulate(make_controller(kind, params, 1e-3, underactuated=underactuated),
                      REFERENCES[reference], PLANS[plan], DURATION, params)
    m = metrics(result)
    return {"controller": kind, "reference": reference, "plan": plan, "underactuated": underactuated,
            "rms_deg": np.degrees(m.rms_error).tolist(), "max_deg": np.degrees(m.max_error).tolist(),
            "power_w": m.mean_power.tolist() + [m.total_power], "energy_j": m.energy.tolist() + [m.total_energy],
            "max_torque": np.abs(result.u).max(axis=0).tolist(), "seconds": time.perf_counter() - start}


def table(rows: list[dict], title: str) -> None:
    print(f"\n{title}")
    print(f"{'case':<24}{'RMS m':>9}{'RMS L':>9}{'max m':>9}{'max L':>9} | {'P_m':>8}{'P_L':>8}{'P tot':>8}"
          f" | {'E_m':>8}{'E_L':>8}{'E tot':>8} | {'|T|max':>7}")
    print(f"{'':<24}{'[deg]':>36} | {'[W]':>24} | {'[J]':>24} | {'[N*m]':>7}")
    for r in rows:
        name = f"{r['reference']}-{r['controller']}-{r['plan']}"
        print(f"{name:<24}" + "".join(f"{x:9.2e}" for x in r["rms_deg"] + r["max_deg"]) + " | "
              + "".join(f"{x:8.4f}" for x in r["power_w"]) + " | " + "".join(f"{x:8.4f}" for x in r["energy_j"])
              + f" | {max(r['max_torque']):7.2f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="also write the rows to this file")
    args = parser.parse_args(argv)
    rows = []
    for underactuated in (False, True):
        for reference in REFERENCES:
            for kind in ("lqr", "ctc"):
                for plan in PLANS:
                    rows.append(run(kind, reference, plan, underactuated))
    table([r for r in rows if not r["underactuated"]], "Fully actuated (T_in and T_ext), no-ROS simulation, 3 s")
    table([r for r in rows if r["underactuated"]],
          "Underactuated (T_in only, T_ext = 0; tracks theta_L, theta_m leads it by the spring's deflection)")
    print(f"\n{len(rows)} runs, {sum(r['seconds'] for r in rows):.1f} s")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
