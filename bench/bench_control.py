"""Tracking, power and energy of the LQR servo, the CTC and the MPC on the paper's scenarios (no ROS).

For each controller x scenario (bits 7 for 3 s; bits 2 -> 5 -> 7 at 1 s and 2 s) and each reference
set (paper-*: both joints 0 -> 10 deg in 3 s; deflection-*: motor to 10 deg, load to 5 deg), runs
dvsa_control.simulate (the lockstep graph's step order) and prints RMS and max tracking error of
theta_m and theta_L [deg], mean |T omega| power [W] and energy [J] per axis and in total (the
columns of the paper's Table 4), then the underactuated variant (T_in only, tracking theta_L).
Then the saturating family (saturation-*: 0 -> 90 deg in 65 ms, where CTC would need 47.7 N*m),
the MPC's update + solve time per step, the delay table (commands applied 0-3 steps late,
delay-unaware vs delay-aware designs) and the issue 14/15 targets, each with PASS or FAIL.

    .venv/bin/python bench/bench_control.py [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

try:
    from dvsa_control.registry import make_controller
except ImportError:  # a checkout without the packages installed
    root = Path(__file__).resolve().parents[1]
    sys.path[:0] = [str(root / "src" / "dvsa_sim"), str(root / "src" / "dvsa_control")]
    from dvsa_control.registry import make_controller
from dvsa_control.lqr import REALTIME_Q, LqrServo
from dvsa_control.mpc import MpcController
from dvsa_control.simulate import metrics, simulate
from dvsa_control.trajectory import CubicTrajectory, paper_reference
from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams

PLANS = {"bits7": ClutchPlan(7), "2-5-7": ClutchPlan(2, 0.0, ((1.0, 5), (2.0, 7)))}
REFERENCES = {"paper": paper_reference(), "deflection": paper_reference(load_angle=math.radians(5.0))}
SATURATION = CubicTrajectory([0.0, 0.065], [[0.0, 0.0], [math.radians(90.0)] * 2])  # config/scenarios.yaml
DURATION = 3.0
SATURATION_DURATION = 1.0
KINDS = ("lqr", "ctc", "mpc")


class Timed:
    """A controller whose update() is timed: wall clock and this thread's CPU time [s] per call."""

    def __init__(self, controller: object) -> None:
        self.controller = controller
        self.preview_steps = getattr(controller, "preview_steps", 0)
        self.wall: list[float] = []
        self.cpu: list[float] = []

    def reset(self) -> None:
        self.controller.reset()

    def update(self, *args: object) -> np.ndarray:
        w, c = time.perf_counter(), time.thread_time()
        u = self.controller.update(*args)
        self.cpu.append(time.thread_time() - c)
        self.wall.append(time.perf_counter() - w)
        return u


def run(kind: str, reference: str, plan: str, underactuated: bool) -> dict:
    params = ActuatorParams()
    start = time.perf_counter()
    trajectory, duration = (SATURATION, SATURATION_DURATION) if reference == "saturation" else (
        REFERENCES[reference], DURATION)
    controller = Timed(make_controller(kind, params, 1e-3, underactuated=underactuated))
    result = simulate(controller, trajectory, PLANS[plan], duration, params)
    m = metrics(result)
    wall, cpu = np.array(controller.wall) * 1e3, np.array(controller.cpu) * 1e3
    return {"controller": kind, "reference": reference, "plan": plan, "underactuated": underactuated,
            "update_ms": {"wall_p50": float(np.percentile(wall, 50)), "wall_p99": float(np.percentile(wall, 99)),
                          "cpu_p50": float(np.percentile(cpu, 50)), "cpu_p99": float(np.percentile(cpu, 99)),
                          "wall_max": float(wall.max())},
            "fallbacks": int(getattr(controller.controller, "fallbacks", 0)),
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


def timing(rows: list[dict]) -> None:
    print("\nMPC update + solve per step [ms] (wall clock includes preemption by other processes; "
          "CPU is this thread's time)")
    print(f"{'case':<28}{'wall p50':>10}{'wall p99':>10}{'wall max':>10}{'CPU p50':>10}{'CPU p99':>10}{'fallbacks':>11}")
    for r in rows:
        t = r["update_ms"]
        name = f"{r['reference']}-{r['controller']}-{r['plan']}" + ("-under" if r["underactuated"] else "")
        print(f"{name:<28}{t['wall_p50']:10.3f}{t['wall_p99']:10.3f}{t['wall_max']:10.3f}{t['cpu_p50']:10.3f}"
              f"{t['cpu_p99']:10.3f}{r['fallbacks']:11d}")


def delay_rows() -> list[dict]:
    """Worst-axis RMS [rad] and peak |T| [N*m] with commands applied d steps late (paper reference).

    Designs: delay-unaware (designed for 0), delay-aware (designed for the actual d), and the
    fixed realtime choice (LQR with REALTIME_Q designed for 1 step) on every actual d.
    """
    params = ActuatorParams()
    designs = (("lqr", lambda d: (LqrServo(params, 1e-3), 0)),
               ("lqr-aware", lambda d: (LqrServo(params, 1e-3, delay_steps=d), d)),
               ("lqr-realtime", lambda d: (LqrServo(params, 1e-3, REALTIME_Q, delay_steps=1), 1)),
               ("mpc", lambda d: (MpcController(params, 1e-3), 0)),
               ("mpc-aware", lambda d: (MpcController(params, 1e-3, delay_steps=d), d)))
    out = []
    for plan in PLANS:
        for d in (0, 1, 2, 3):
            for name, build in designs:
                if d == 0 and name.endswith("aware"):
                    continue
                controller, designed_for = build(d)
                with np.errstate(all="ignore"):
                    result = simulate(controller, REFERENCES["paper"], PLANS[plan], DURATION + 0.5, params,
                                      delay_steps=d)
                rms = float(metrics(result).rms_error.max())
                out.append({"plan": plan, "delay_steps": d, "design": name, "designed_for": designed_for,
                            "worst_rms_rad": rms, "max_torque": float(np.abs(result.u).max())})
    return out


def delay_table(rows: list[dict]) -> None:
    print("\nComputational delay: the answer to state k applies from step k + d (paper reference, 3.5 s)")
    print(f"{'plan':<8}{'d':>3}  {'design':<14}{'for d':>6}{'worst RMS [rad]':>17}{'|T|max [N*m]':>14}")
    for r in rows:
        print(f"{r['plan']:<8}{r['delay_steps']:>3}  {r['design']:<14}{r['designed_for']:>6}"
              f"{r['worst_rms_rad']:17.3e}{r['max_torque']:14.2f}")


def targets(rows: list[dict], delays: list[dict]) -> list[tuple[str, bool | None]]:
    def worst(kind: str, reference: str, plan: str) -> float:
        r = next(x for x in rows if (x["controller"], x["reference"], x["plan"], x["underactuated"])
                 == (kind, reference, plan, False))
        return max(r["rms_deg"])

    mpc = [r for r in rows if r["controller"] == "mpc"]
    checks = [(f"MPC worst-axis RMS on paper-{p} {worst('mpc', 'paper', p):.2e} deg <= 1e-5 deg (CTC "
               f"{worst('ctc', 'paper', p):.1e}, LQR {worst('lqr', 'paper', p):.2g})", worst("mpc", "paper", p) <= 1e-5)
              for p in PLANS]
    checks.append((f"MPC never beyond 35 N*m: peak {max(max(r['max_torque']) for r in mpc):.3f} N*m",
                   max(max(r["max_torque"]) for r in mpc) <= ActuatorParams().torque_limit))
    sat_mpc, sat_ctc = worst("mpc", "saturation", "bits7"), worst("ctc", "saturation", "bits7")
    checks.append((f"saturation-bits7: MPC worst-axis RMS {sat_mpc:.3g} deg < CTC {sat_ctc:.3g} deg "
                   f"(LQR {worst('lqr', 'saturation', 'bits7'):.3g})", sat_mpc < sat_ctc))
    paper_mpc = [r for r in mpc if r["reference"] == "paper" and not r["underactuated"]]
    p99 = max(r["update_ms"]["wall_p99"] for r in paper_mpc)
    cpu99 = max(r["update_ms"]["cpu_p99"] for r in paper_mpc)
    load, cores = os.getloadavg()[0], os.cpu_count() or 1
    # Wall time is the target; on a host busier than its cores it measures the others' preemption,
    # so there the verdict is 'LOADED' (not judged) and the CPU time shows what the step costs.
    verdict: bool | None = True if p99 <= 0.2 else (None if load > cores else False)
    checks.append((f"MPC update + solve p99 on paper-*: wall {p99:.3f} ms <= 0.2 ms (CPU {cpu99:.3f} ms; "
                   f"load average {load:.1f} on {cores} cores)", verdict))
    for plan in PLANS:
        for design, ds in (("lqr-aware", (1, 2)), ("lqr-realtime", (0, 1, 2, 3))):
            got = [r for r in delays if r["plan"] == plan and r["design"] == design and r["delay_steps"] in ds]
            checks.append((f"{design} LQR, {plan}, actual d = {', '.join(map(str, ds))}: worst RMS "
                           + ", ".join(f"{r['worst_rms_rad']:.2e}" for r in got) + " rad <= 2e-3 rad",
                           all(r["worst_rms_rad"] <= 2e-3 for r in got)))
    print("\nTargets (issues 14, 15)")
    for text, ok in checks:
        print(f"  {'LOADED' if ok is None else 'PASS' if ok else 'FAIL':<6}  {text}")
    return checks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="also write the paper/deflection rows to this file (a list, "
                        "as bench/run_all.py reads it)")
    parser.add_argument("--json-extra", type=Path, help="also write the saturation rows, the delay table and the "
                        "targets to this file")
    args = parser.parse_args(argv)
    rows = []
    for underactuated in (False, True):
        for reference in REFERENCES:
            for kind in KINDS:
                for plan in PLANS:
                    rows.append(run(kind, reference, plan, underactuated))
    saturation = [run(kind, "saturation", "bits7", False) for kind in KINDS]
    table([r for r in rows if not r["underactuated"]], "Fully actuated (T_in and T_ext), no-ROS simulation, 3 s")
    table([r for r in rows if r["underactuated"]],
          "Underactuated (T_in only, T_ext = 0; tracks theta_L, theta_m leads it by the spring's deflection)")
    table(saturation, "Saturating family (saturation-*: both joints 0 -> 90 deg in 65 ms, 1 s; CTC would need "
          "47.7 N*m, limit 35)")
    timing([r for r in rows + saturation if r["controller"] == "mpc"])
    delays = delay_rows()
    delay_table(delays)
    checks = targets(rows + saturation, delays)
    print(f"\n{len(rows) + len(saturation) + len(delays)} runs, {sum(r['seconds'] for r in rows + saturation):.1f} s "
          "(+ the delay table)")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    if args.json_extra:
        args.json_extra.write_text(json.dumps({"saturation": saturation, "delay": delays,
                                               "targets": [{"check": c, "pass": ok} for c, ok in checks]}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
