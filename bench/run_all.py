"""Run every benchmark, then print one table of their figures beside the targets (``make bench``).

    .venv/bin/python bench/run_all.py [--quick]

Each benchmark prints its own detail and writes JSON under bench/results/; this collects the
headline figures in one table and writes it to bench/results/all.json. Benchmarks are not tests
(the host is shared and stalls): nothing here fails on a missed target.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

from rich.console import Console
from rich.table import Table

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
Row = tuple[str, str, str]


def run(name: str, args: list[str]) -> dict[str, Any]:
    out = RESULTS / f"{name}.json"
    out.unlink(missing_ok=True)
    print(f"\n=== {name} {' '.join(args)} ===", flush=True)
    start = time.monotonic()
    code = subprocess.call([sys.executable, str(HERE / f"{name}.py"), *args, "--json", str(out)])
    data = json.loads(out.read_text()) if out.exists() and code == 0 else None
    return {"exit_code": code, "wall_s": time.monotonic() - start, "result": data}


def plant_rows(r: dict) -> list[Row]:
    rt, ls = r["realtime"], r["lockstep_steps_per_s"]
    return [("plant alone: rate [Hz], lost", f"{rt['rate_hz']:.2f}, {rt['lost']}", ">= 999, 0"),
            ("plant alone: p99 / bare-loop p99", f"{rt['p99_ratio_to_bare_loop']:.2f}", "<= 1.2"),
            ("lockstep steps/s, one process", f"{ls['in_process']:.0f}", ">= 12000"),
            ("lockstep steps/s, two processes", f"{ls['across_processes']:.0f}", ">= 2500"),
            ("lockstep steps/s, two processes on one CPU", f"{ls['across_processes_one_cpu']:.0f}", ">= 2500")]


def graph_rows(r: dict) -> list[Row]:
    js, c = r["joint_states"], r["controller"]
    growth = max(p["rss_growth_mb"] for p in r["processes"].values())
    cpu = ", ".join(f"{n} {p['cpu_percent']:.0f}" for n, p in r["processes"].items())
    return [(f"graph {r['seconds']:.0f} s: joint_states rate [Hz]", f"{js['rate_hz']:.2f}", ">= 999"),
            ("graph: drift [steps]", f"{r['drift_steps']:+.1f}", "within 1"),
            ("graph: lost plant->recorder, controller->plant", f"{js['lost_plant_to_recorder']}, "
             f"{c['lost_controller_to_plant']:.0f}", "0, 0"),
            ("graph: states answered", f"{100 * c['answered_fraction']:.3f} %", ">= 99.9 %"),
            ("graph: inter-arrival p99 / bare-loop p99", f"{r['p99_ratio_to_bare_loop']:.2f}", "<= 1.2"),
            ("graph: closed-loop latency p50 / p99 [ms] (per-second medians)",
             f"{r['latency_1s_windows_ms']['p50']:.2f} / {r['latency_1s_windows_ms']['p99']:.2f}", "p50 <= 0.6"),
            ("graph: CPU % per process", cpu, ""),
            ("graph: worst RSS growth [MB]", f"{growth:.2f}", "< 5")]


def fidelity_rows(r: dict) -> list[Row]:
    return [tuple(row) for row in r["rows"]]  # type: ignore[misc]


def estimator_rows(r: dict) -> list[Row]:
    clean, noisy = max(r["worst_noise_free_pct"].values()), max(r["worst_encoder_noise_pct"].values())
    return [("estimator on synthetic ringdowns, worst error [%]", f"{clean:.2g} / {noisy:.2g} (noisy)", "< 0.05 / < 1")]


def identification_rows(r: dict) -> list[Row]:
    rows = []
    for label, methods in r["worst"].items():
        worst = max(max(m["inertia"], m["damping"]) for m in methods.values())
        target = "< 0.05" if label == "noise-free" else "< 1"
        rows.append((f"identification over ROS, {label}: worst [%]", f"{100 * worst:.2g}", target))
    return rows


def control_rows(r: list[dict]) -> list[Row]:
    rows = []
    for kind in ("lqr", "ctc"):
        full = [x for x in r if x["controller"] == kind and not x["underactuated"]]
        worst = max(max(x["rms_deg"]) for x in full)
        rows.append((f"{kind} tracking, no-ROS, worst RMS [deg]", f"{worst:.2g}", "(paper: CTC tracks closer)"))
    return rows


def recording_rows(r: dict) -> list[Row]:
    return [(f"recording {r['seconds']:.0f} s, {name}: MB/min, recorder CPU %, lost",
             f"{c['mb_per_min']:.1f}, {c['recorder_cpu_percent']:.0f}, {c['lost_plant_to_recorder']}", "lost 0")
            for name, c in r["choices"].items()]


def study_rows(r: dict) -> list[Row]:
    return [tuple(row) for row in r["rows"]]  # bench_study prints its figures beside the targets itself


EXTRACT: dict[str, Callable[[Any], list[Row]]] = {
    "bench_plant": plant_rows, "bench_graph": graph_rows, "bench_fidelity": fidelity_rows,
    "bench_estimator": estimator_rows, "bench_identification": identification_rows, "bench_control": control_rows,
    "bench_recording": recording_rows, "bench_study": study_rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="shorter realtime runs, no dvsa paper")
    a = ap.parse_args()
    RESULTS.mkdir(exist_ok=True)
    plan = {
        "bench_plant": ["--seconds", "10" if a.quick else "30"],
        "bench_graph": ["--seconds", "15" if a.quick else "60"],
        "bench_fidelity": ["--reps", "1" if a.quick else "3"],
        "bench_estimator": ["--seeds", "5" if a.quick else "20"],
        "bench_identification": ["--no-sweep"] if a.quick else [],
        "bench_control": [],
        "bench_recording": ["--seconds", "10" if a.quick else "30"],
        "bench_study": ["--rounds", "1" if a.quick else "3"],
    }
    summary: dict[str, Any] = {"when": datetime.now(timezone.utc).isoformat()}
    rows: list[tuple[str, str, str, str]] = []
    for name, args in plan.items():
        summary[name] = res = run(name, args)
        if res["result"] is None:
            rows.append((name, "(failed)", f"exit {res['exit_code']}", ""))
            continue
        rows += [(name.removeprefix("bench_"), *row) for row in EXTRACT[name](res["result"])]
    if not a.quick:
        print("\n=== dvsa paper (wall time) ===", flush=True)
        start = time.monotonic()
        code = subprocess.call([str(Path(sys.executable).parent / "dvsa"), "--runs", str(RESULTS / "paper-runs"), "paper"])
        summary["paper"] = {"exit_code": code, "wall_s": time.monotonic() - start}
        rows.append(("paper", "dvsa paper wall time [s]", f"{summary['paper']['wall_s']:.0f} (exit {code})", "< 120"))
    table = Table(title="dvsa benchmarks")
    for col in ("bench", "figure", "value", "target"):
        table.add_column(col, overflow="fold")
    for row in rows:
        table.add_row(*row)
    Console(width=160).print(table)
    summary["table"] = rows
    (RESULTS / "all.json").write_text(json.dumps(summary, indent=1))
    print(f"wrote {RESULTS / 'all.json'}")


if __name__ == "__main__":
    main()
