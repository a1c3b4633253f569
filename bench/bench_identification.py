"""The whole identification over ROS (14 experiments) on a lockstep plant, in one process.

Plant (lockstep), clutch manager and identifier run on one EventsExecutor, exactly as nodes
(the identifier talks to the plant only through services and topics). The run is done once
noise-free and once through realistic sensors (``--counts`` counts/rev encoder plus
``--noise`` rad white noise, ``--seeds`` plant noise seeds). Prints the paper's Tables 2 and 3
for both estimators with the paper's values beside ours, how the worst errors grow with the
sensors, the worst case against the targets (noise-free < 0.05 %, sensors < 1 %) and the wall
time of the 14 experiments.

    .venv/bin/python bench/bench_identification.py [--seeds 3] [--json bench/results/identification.json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(30 + os.getpid() % 60))

import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from dvsa_ident.experiment import METHODS, SIDES  # noqa: E402
from dvsa_ident.identifier_node import IdentifierNode  # noqa: E402
from dvsa_ident.report import error_growth_table, identification_tables, worst_errors  # noqa: E402
from dvsa_sim.clutch_manager_node import ClutchManagerNode  # noqa: E402
from dvsa_sim.plant_node import PlantNode  # noqa: E402
from dvsa_common.rosutil import make_executor  # noqa: E402

TARGETS = {"noise-free": 0.0005, "sensors": 0.01}  # fractions: 0.05 % and 1 %
# Issue 13, under the realistic profile (coulomb_fit): I within 1 %, B and F_c within 5 %, every bits level.
REALISTIC_TARGETS = {"inertia": 0.01, "damping": 0.05, "coulomb_friction": 0.05}


def realistic_profile() -> dict[str, Any]:
    """config/profiles/realistic.yaml's parameters (all nodes), as plant/identifier overrides."""
    from dvsa_common.config import config_dir, node_parameters

    values = node_parameters(config_dir() / "profiles" / "realistic.yaml", "plant")
    return {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in values.items()}


def realistic_section(outcomes: list) -> tuple[bool, dict[str, Any]]:
    """Print coulomb_fit's worst |error| per side beside the log decrement's bias; True if the targets hold."""
    from dvsa_ident.report import worst_errors

    print("## Realistic profile (config/profiles/realistic.yaml): coulomb_fit vs the plain log decrement\n")
    print("| side | bits | log dec. I (%) | log dec. B (%) | coulomb_fit I (%) | B (%) | F_c (%) | I ± CI | pass |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|:---:|")
    ok, out = True, {}
    rec = [o.as_dict() for o in outcomes]
    for side in SIDES:
        for bits in range(1, 8):
            get = lambda m: next((r for r in rec if r["side"] == side and r["bits"] == bits and r["method"] == m), None)  # noqa: E731
            ld, cf = get("log_decrement"), get("coulomb_fit")
            if cf is None:
                continue
            errs = {k: abs(cf[f"{k}_error"]) for k in REALISTIC_TARGETS} if cf["success"] else {}
            passed = bool(errs) and all(errs[k] < REALISTIC_TARGETS[k] for k in REALISTIC_TARGETS)
            ok &= passed
            pct = lambda r, k: f"{100 * abs(r[k]):.3g}" if r and r["success"] else "failed"  # noqa: E731
            print(f"| {side} | {bits} | {pct(ld, 'inertia_error')} | {pct(ld, 'damping_error')} | "
                  f"{pct(cf, 'inertia_error')} | {pct(cf, 'damping_error')} | {pct(cf, 'coulomb_friction_error')} | "
                  f"{cf['inertia']:.5g} ± {cf['inertia_ci']:.2g} | {'yes' if passed else 'NO'} |")
            out[f"{side}-{bits}"] = {"log_decrement": ld, "coulomb_fit": cf, "pass": passed}
    print(f"\nTargets: I < {100 * REALISTIC_TARGETS['inertia']:g} %, B < {100 * REALISTIC_TARGETS['damping']:g} %, "
          f"F_c < {100 * REALISTIC_TARGETS['coulomb_friction']:g} % at every bits level: {'met' if ok else 'NOT met'}.\n")
    return ok, out


def run_once(output: Path, wall_limit: float, record: float, ics: list[float], ident_extra: dict | None = None,
             **plant: Any) -> tuple[list, float, float]:
    """One identification run; returns (outcomes, wall time of the experiments, total wall time)."""
    start = time.monotonic()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    nodes: list[Any] = []
    executor = make_executor(context)
    try:
        nodes.append(PlantNode(context=context, parameter_overrides=[
            Parameter("mode", value="lockstep"), *(Parameter(k, value=v) for k, v in plant.items())]))
        nodes.append(ClutchManagerNode(context=context, parameter_overrides=[
            Parameter("use_sim_time", value=True), Parameter("learn_timeout", value=0.5)]))
        ident = IdentifierNode(context=context, parameter_overrides=[
            Parameter("output", value=str(output)), Parameter("record_duration", value=record),
            Parameter("initial_conditions", value=ics),
            *(Parameter(k, value=v) for k, v in (ident_extra or {}).items())])
        nodes.append(ident)
        for n in nodes:
            executor.add_node(n)
        deadline = time.monotonic() + wall_limit
        while time.monotonic() < deadline and not (ident.runs and ident.runs[-1].done):
            executor.spin_once(timeout_sec=0.05)
        report = ident.runs[-1] if ident.runs else None
        if report is None or not report.done:
            raise SystemExit(f"identification did not finish within {wall_limit:g} s wall")
        if report.error:
            print(f"run error: {report.error}", file=sys.stderr)
        return report.outcomes, report.wall_time, time.monotonic() - start
    finally:
        for n in reversed(nodes):
            if hasattr(n, "close"):
                n.close()
            executor.remove_node(n)
            n.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.shutdown(context=context)


def worst_of(outcomes: list, methods=METHODS) -> tuple[float, float, int, int]:
    """Worst |I error|, worst |B error| (fractions), successes and experiments over both sides."""
    w = worst_errors(outcomes)
    keys = [(m, s) for m in methods for s in SIDES if (m, s) in w]
    return (max(w[k][0] for k in keys), max(w[k][1] for k in keys),
            sum(w[k][2] for k in keys), sum(w[k][3] for k in keys))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", type=float, default=3.0, help="record_duration per ringdown [s graph time]")
    ap.add_argument("--ics", type=float, nargs="+", default=[0.1, 0.2], help="initial conditions [rad], cycled")
    ap.add_argument("--counts", type=int, default=4096, help="encoder counts per revolution (sensor runs)")
    ap.add_argument("--noise", type=float, default=1e-4, help="angle noise std [rad] (sensor runs)")
    ap.add_argument("--seeds", type=int, default=1, help="noisy runs per setting with noise_seed 1..seeds")
    ap.add_argument("--no-sweep", action="store_true", help="skip the encoder-only and noise-only runs")
    ap.add_argument("--wall-limit", type=float, default=300.0, help="wall seconds allowed per run")
    ap.add_argument("--json", type=Path, help="also write the numbers as JSON to this file")
    ap.add_argument("--no-realistic", action="store_true", help="skip the realistic-profile run")
    args = ap.parse_args()

    both = f"{args.counts} counts + {args.noise:g} rad"
    settings: dict[str, dict[str, Any]] = {"noise-free": {}}
    if not args.no_sweep:
        settings[f"{args.counts} counts"] = {"encoder_counts": args.counts}
        settings[f"{args.noise:g} rad noise"] = {"angle_noise": args.noise}
    settings[both] = {"encoder_counts": args.counts, "angle_noise": args.noise}
    outcomes: dict[str, list] = {}
    walls: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, plant in settings.items():
            seeds = [1] if "angle_noise" not in plant else list(range(1, args.seeds + 1))
            outcomes[label], walls[label] = [], []
            for seed in seeds:
                res, wall, _ = run_once(Path(tmp) / "p.yaml", args.wall_limit, args.record, args.ics,
                                        noise_seed=seed, **plant)
                outcomes[label] += res  # several seeds: the tables show the worst per row
                walls[label].append(wall)
        real_ok, real_out = True, None
        if not args.no_realistic:
            # The identifier learns eta, the encoder and (as the truth for F_c errors) the friction from
            # the same profile; its parameter file takes the coulomb_fit estimates, as on hardware.
            prof = realistic_profile()
            ident_extra = {k: prof[k] for k in ("gear_efficiency", "encoder_counts", "coulomb_friction")}
            real, wall, _ = run_once(Path(tmp) / "r.yaml", args.wall_limit * 3, args.record, args.ics,
                                     ident_extra={**ident_extra, "method": "coulomb_fit"}, noise_seed=1, **prof)
            walls["realistic"] = [wall]
    n_exp = len(outcomes["noise-free"]) // len(METHODS)
    print(f"# Identification over ROS, lockstep plant, {n_exp} experiments, record {args.record:g} s, "
          f"IC {', '.join(f'{v:g}' for v in args.ics)} rad (cycled)\n")
    print("## Noise-free\n")
    print(identification_tables(outcomes["noise-free"], conditions="Exact angles (no encoder, no noise)."))
    print(f"## Sensors: {args.counts}-count encoder + {args.noise:g} rad white noise\n")
    print(identification_tables(outcomes[both], conditions=f"{both}; worst of {args.seeds} noise seed(s) per row."))
    print("## How the errors grow with the sensors (worst |error| over the 7 bits levels"
          + (f" and {args.seeds} seeds" if args.seeds > 1 else "") + ")\n")
    print(error_growth_table(outcomes))
    print("\n## Worst case against the targets\n")
    ok = True
    out: dict[str, Any] = {"record_duration": args.record, "initial_conditions": args.ics, "worst": {},
                           "wall_time": {k: v for k, v in walls.items()}}
    print("| setting | estimator | worst I (%) | worst B (%) | target (%) | identified | pass |")
    print("|---|---|---:|---:|---:|---:|:---:|")
    for label in settings:
        target = TARGETS["noise-free"] if label == "noise-free" else TARGETS["sensors"]
        for method in METHODS:
            wi, wb, n_ok, n_all = worst_of(outcomes[label], (method,))
            passed = n_ok == n_all and max(wi, wb) < target
            if label in ("noise-free", both):
                ok &= passed
            print(f"| {label} | {method} | {100 * wi:.3g} | {100 * wb:.3g} | {100 * target:g} | "
                  f"{n_ok}/{n_all} | {'yes' if passed else 'NO'} |")
            out["worst"].setdefault(label, {})[method] = {"inertia": wi, "damping": wb, "identified": n_ok,
                                                          "experiments": n_all}
    if not args.no_realistic:
        real_ok, real_out = realistic_section(real)
        ok &= real_ok
        out["realistic"] = real_out
    clean_wall = walls["noise-free"][0]
    runs = ", ".join(f"{label} {' / '.join(f'{w:.1f}' for w in ws)} s" for label, ws in walls.items())
    print(f"\n## Wall time\n\n{n_exp} experiments, noise-free: {clean_wall:.2f} s wall for "
          f"{n_exp * args.record:g} s of graph time ({n_exp * args.record / clean_wall:.1f}x real time, "
          f"{n_exp * args.record * 1000 / clean_wall:.0f} plant steps/s). Every run: {runs}.")
    out["results"] = {label: [o.as_dict() for o in res] for label, res in outcomes.items()}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1, default=float))
        print(f"\nJSON: {args.json}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
