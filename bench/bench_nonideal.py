"""The non-ideal plant (issue 13), pure (no ROS): each effect against its closed form, the step
rate with the effects off and on, and the identification under the realistic profile.

    .venv/bin/python bench/bench_nonideal.py [--seeds 1] [--steps 20000] [--json bench/results/nonideal.json]

(a) max |plant - closed form| of: a Coulomb-plus-viscous clamped ringdown (half cycle by half
    cycle about +-F_c/k), a lossy-mesh ringdown (quarter cycles at eta k and k/eta), the torque
    lag's step response (exact exponential) and the delay (a shift of exactly d steps);
(b) Actuator steps/s, effects off (exact ZOH) vs the realistic effects (event-located steps);
(c) the 14 experiments of the identifier's default plan (sides x bits 1..7, ICs 0.1/0.2 rad),
    2 s at 1 kHz, on the realistic plant through its encoder and noise: truth, the log
    decrement's estimate and error, the Coulomb fit's estimate, error and 95 % interval, and
    the worst errors against the targets (I 1 %, B 5 %, F_c 5 %).
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from _common import print_rows, write_json
from dvsa_ident.errors import IdentificationError
from dvsa_ident.estimator import estimate_log_decrement
from dvsa_ident.experiment import plan_experiments
from dvsa_ident.friction_fit import estimate_coulomb_ringdown
from dvsa_sim.actuator import Actuator
from dvsa_common.config import config_dir, node_parameters
from dvsa_sim.model import ActuatorParams, PlantEffects

P = ActuatorParams()
PROFILE = node_parameters(config_dir() / "profiles" / "realistic.yaml", "plant")
REALISTIC = PlantEffects.from_parameters(PROFILE)
TARGETS = {"inertia": 0.01, "damping": 0.05, "coulomb_friction": 0.05}


def free_trace(act: Actuator, side: str, n: int, torque=(0.0, 0.0)) -> np.ndarray:
    i = 0 if side == "motor" else 2
    out = np.empty(n + 1)
    out[0] = act.q[i]
    for k in range(1, n + 1):
        act.step(torque)
        out[k] = act.q[i]
    return out


def clamped(effects: PlantEffects, bits: int, side: str, x0: float, params: ActuatorParams = P) -> Actuator:
    act = Actuator(params, 1e-3, bits=bits, effects=effects)
    act.clamp("load" if side == "motor" else "motor")
    act.reset([x0, 0.0] if side == "motor" else [0.0, x0])
    return act


# -- (a) closed forms --------------------------------------------------------------------------
def coulomb_error(side: str, bits: int, fc: float, x0: float = 0.2, n: int = 3000) -> float:
    inertia, damping = (P.motor_inertia, P.motor_damping) if side == "motor" else (P.load_inertia, P.load_damping)
    k = P.gear_ratio * bits * P.k0
    x = free_trace(clamped(PlantEffects(coulomb_friction=(fc, fc)), bits, side, x0), side, n)
    t = np.arange(n + 1) * 1e-3
    sigma, wd = damping / (2 * inertia), math.sqrt(k / inertia - (damping / (2 * inertia)) ** 2)
    expected, start, rest = np.empty_like(t), 0.0, x0
    while abs(k * rest) > fc:  # each half cycle from rest at X, about sign(X) F_c / k, lasts pi / wd
        x_eq, end = math.copysign(fc / k, rest), start + math.pi / wd
        sel = (t >= start) & (t < end)
        tau = t[sel] - start
        expected[sel] = x_eq + (rest - x_eq) * np.exp(-sigma * tau) * (np.cos(wd * tau) + sigma / wd * np.sin(wd * tau))
        start, rest = end, x_eq - (rest - x_eq) * math.exp(-sigma * math.pi / wd)
    expected[t >= start] = rest
    return float(np.max(np.abs(x - expected)))


def efficiency_error(side: str, eta: float, bits: int = 3, n: int = 1500) -> float:
    p = ActuatorParams(motor_damping=0.0, load_damping=0.0)
    inertia = p.motor_inertia if side == "motor" else p.load_inertia
    k = p.gear_ratio * bits * p.k0
    x = free_trace(clamped(PlantEffects(gear_efficiency=eta), bits, side, 0.1, p), side, n)
    t = np.arange(n + 1) * 1e-3
    w1, w2 = math.sqrt(eta * k / inertia), math.sqrt(k / (eta * inertia))
    expected, start, rest = np.empty_like(t), 0.0, 0.1
    while start <= t[-1]:  # returning quarter at eta k, then winding quarter at k / eta, to -eta X
        a = (t >= start) & (t < start + math.pi / (2 * w1))
        b = (t >= start + math.pi / (2 * w1)) & (t < start + math.pi / (2 * w1) + math.pi / (2 * w2))
        expected[a] = rest * np.cos(w1 * (t[a] - start))
        expected[b] = -rest * w1 / w2 * np.sin(w2 * (t[b] - start - math.pi / (2 * w1)))
        start, rest = start + math.pi / (2 * w1) + math.pi / (2 * w2), -eta * rest
    return float(np.max(np.abs(x - expected)))


def lag_error(tau: float = 0.015, u: float = 2.0, n: int = 200) -> float:
    p = ActuatorParams(motor_damping=0.0, load_damping=0.0)
    act = Actuator(p, 1e-3, bits=0, effects=PlantEffects(torque_lag=tau))
    worst = 0.0
    for k in range(1, n + 1):
        act.step([u, 0.0])
        t = k * 1e-3
        omega = u / p.motor_inertia * (t - tau * (1 - math.exp(-t / tau)))
        worst = max(worst, abs(act.q[1] - omega) / abs(omega))
    return worst


def delay_error(d: int = 5, n: int = 500) -> float:
    rng = np.random.default_rng(d)
    cmd = rng.normal(0.0, 3.0, (n, 2))
    act = Actuator(P, bits=5, effects=PlantEffects(torque_delay_steps=d))
    applied = np.array([act.step(c) for c in cmd])
    return float(np.max(np.abs(applied - np.vstack([np.zeros((d, 2)), cmd[:-d]]))))


# -- (b) speed ---------------------------------------------------------------------------------
def steps_per_s(effects: PlantEffects, steps: int) -> tuple[float, int]:
    act = Actuator(P, bits=7, effects=effects)
    act.reset([0.05, 0.0])
    torque = [np.array([2.0 * math.sin(6.0 * k * 1e-3), 0.5]) for k in range(steps)]
    start = time.perf_counter()
    for u in torque:
        act.step(u)
    rate = steps / (time.perf_counter() - start)
    return rate, (act._effects.events if act._effects is not None else 0)


# -- (c) identification ------------------------------------------------------------------------
def identification(seeds: int) -> list[dict]:
    count = 2 * math.pi / PROFILE["encoder_counts"]
    rows = []
    for exp in plan_experiments():
        j = 0 if exp.side == "motor" else 1
        inertia, damping = (P.motor_inertia, P.motor_damping) if j == 0 else (P.load_inertia, P.load_damping)
        friction, k = REALISTIC.coulomb_friction[j], P.gear_ratio * exp.bits * P.k0
        clean = free_trace(clamped(REALISTIC, exp.bits, exp.side, exp.initial_condition), exp.side, 2000)
        t = np.arange(clean.size) * 1e-3
        for seed in range(seeds):
            rng = np.random.default_rng(1000 * exp.index + seed)
            x = np.round(clean / count) * count + rng.normal(0.0, PROFILE["angle_noise"], clean.size)
            row = {"side": exp.side, "bits": exp.bits, "ic": exp.initial_condition, "seed": seed,
                   "truth": {"inertia": inertia, "damping": damping, "coulomb_friction": friction}}
            try:
                ld = estimate_log_decrement(t, x, k)
                row["log_decrement"] = {"inertia": ld.inertia, "damping": ld.damping,
                                        "inertia_error": ld.inertia / inertia - 1, "damping_error": ld.damping / damping - 1}
            except IdentificationError as exc:
                row["log_decrement"] = {"failed": str(exc)}
            start = time.perf_counter()
            est = estimate_coulomb_ringdown(t, x, k, efficiency=REALISTIC.gear_efficiency, resolution=count)
            row["coulomb_fit"] = {
                "seconds": time.perf_counter() - start, "half_cycles": est.half_cycles, "stuck_at": est.stuck_at,
                **{name: getattr(est, name) for name in TARGETS},
                **{f"{name}_ci": getattr(est, f"{name}_ci") for name in TARGETS},
                **{f"{name}_error": getattr(est, name) / row["truth"][name] - 1 for name in TARGETS}}
            rows.append(row)
    return rows


def print_identification(rows: list[dict]) -> None:
    print(f"\n{'side':5} {'bits':>4} {'IC':>4}  {'log decrement: I err, B err':>28}   "
          f"{'Coulomb fit: I err +-CI, B err +-CI, F_c err +-CI [%]':>60}")
    for r in rows:
        ld, cf, tr = r["log_decrement"], r["coulomb_fit"], r["truth"]
        ld_text = ("failed: " + ld["failed"][:20]) if "failed" in ld else \
            f"{100 * ld['inertia_error']:+7.2f} %, {100 * ld['damping_error']:+7.1f} %"
        cf_text = ", ".join(f"{100 * cf[f'{n}_error']:+6.2f} +-{100 * cf[f'{n}_ci'] / tr[n]:4.2f}" for n in TARGETS)
        print(f"{r['side']:5} {r['bits']:>4} {r['ic']:>4}  {ld_text:>28}   {cf_text:>60}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=1, help="noise seeds per experiment (worst is reported)")
    p.add_argument("--steps", type=int, default=20000, help="steps timed for (b)")
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()
    closed = {
        "coulomb_viscous_ringdown_rad": max(coulomb_error(s, b, fc) for s in ("motor", "load")
                                            for b, fc in ((1, 0.3), (4, 0.2), (7, 0.5))),
        "lossy_mesh_ringdown_rad": max(efficiency_error(s, eta) for s in ("motor", "load") for eta in (0.95, 0.8)),
        "torque_lag_velocity_relative": lag_error(),
        "torque_delay_Nm": delay_error(),
    }
    off, _ = steps_per_s(PlantEffects(), a.steps)
    on, events = steps_per_s(REALISTIC, a.steps)
    rows = identification(a.seeds)
    print_identification(rows)
    worst = {n: max(abs(r["coulomb_fit"][f"{n}_error"]) for r in rows) for n in TARGETS}
    ld_b = [r["log_decrement"]["damping_error"] for r in rows if "damping_error" in r["log_decrement"]]
    fit_s = float(np.mean([r["coulomb_fit"]["seconds"] for r in rows]))
    print()
    print_rows([
        ("Coulomb + viscous ringdown vs half-cycle closed form [rad]", f"{closed['coulomb_viscous_ringdown_rad']:.1e}", "< 1e-9"),
        ("lossy-mesh ringdown vs quarter-cycle closed form [rad]", f"{closed['lossy_mesh_ringdown_rad']:.1e}", "< 1e-9"),
        ("torque lag: velocity vs exact exponential [relative]", f"{closed['torque_lag_velocity_relative']:.1e}", "< 1e-12"),
        ("torque delay: applied vs command shifted by d [N*m]", f"{closed['torque_delay_Nm']:.1e}", "0"),
        ("Actuator steps/s, effects off (exact ZOH)", f"{off:,.0f}", ""),
        (f"Actuator steps/s, realistic effects ({events} events)", f"{on:,.0f}", ">= 1,000 (1 kHz)"),
        (f"Coulomb fit, worst |I error| over {len(rows)} [%]", f"{100 * worst['inertia']:.3f}", "< 1"),
        (f"Coulomb fit, worst |B error| over {len(rows)} [%]", f"{100 * worst['damping']:.2f}", "< 5"),
        (f"Coulomb fit, worst |F_c error| over {len(rows)} [%]", f"{100 * worst['coulomb_friction']:.2f}", "< 5"),
        (f"log decrement B error, {len(ld_b)} of {len(rows)} succeeded [%]",
         f"{100 * min(ld_b):+.0f} .. {100 * max(ld_b):+.0f}" if ld_b else "none", "(the bias)"),
        ("Coulomb fit wall time per ringdown [s]", f"{fit_s:.2f}", ""),
    ])
    write_json(a.json, {"closed_form": closed, "steps_per_s": {"effects_off": off, "effects_on": on, "events": events},
                        "identification": rows, "worst_error": worst, "targets": TARGETS,
                        "profile": {k: PROFILE[k] for k in sorted(PROFILE)}})


if __name__ == "__main__":
    main()
