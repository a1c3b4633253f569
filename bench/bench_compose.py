"""Composition (issue 17): the same graph as one process per node and composed, in one run.

Realtime (``--seconds`` each, the layouts taking turns ``--reps`` times, a bare 1 ms deadline loop
beside every run): closed-loop latency p50 (per-second medians), joint_states inter-arrival p99
against the bare loop's p99 of the same run, lost messages, drift, states answered, CPU.
Lockstep: ``paper-lqr-bits7`` held to ``--lockstep-seconds`` of graph time, the full graph
(plant, clutch manager, LQR, recorder): steps per second at the recorder, and whether the bag
has every state and command once.

    .venv/bin/python bench/bench_compose.py [--seconds 20] [--reps 2] [--json bench/results/compose.json]
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(20 + os.getpid() % 80))

import numpy as np  # noqa: E402

from _common import bare_loop_gaps, print_rows, start_bare_loop, write_json  # noqa: E402
from dvsa_bringup import scenarios  # noqa: E402
from dvsa_bringup.bag import read_run  # noqa: E402
from dvsa_bringup.runner import composed_nodes, run_scenario  # noqa: E402
from dvsa_harness.longrun import run_realtime_graph  # noqa: E402

LAYOUTS = {"separate": None, "composed": "nodes", "composed+recorder": "all"}


def realtime_once(tmp: Path, seconds: float, layout: str) -> dict[str, Any]:
    bare_proc = None

    def during(graph, sup, elapsed: float) -> bool:
        nonlocal bare_proc
        if bare_proc is None:  # beside the measured window, under the same load
            bare_proc = start_bare_loop(seconds)
        return False

    r = run_realtime_graph(tmp, seconds, during=during, compose=composed_nodes(LAYOUTS[layout]))
    bare = bare_loop_gaps(bare_proc, 60)
    js = r["joint_states"]
    return {"latency_p50_ms": r["latency_1s_windows_ms"]["p50"], "latency_p99_ms": r["latency_1s_windows_ms"]["p99"],
            "p99_ms": js["inter_arrival_ms"]["p99"], "bare_p99_ms": bare["p99"],
            "p99_ratio": js["inter_arrival_ms"]["p99"] / bare["p99"], "lost": js["lost_plant_to_recorder"],
            "lost_commands": r["controller"]["lost_controller_to_plant"], "drift_steps": r["drift_steps"],
            "answered": r["controller"]["answered_fraction"],
            "cpu_percent": {n: p["cpu_percent"] for n, p in r["processes"].items()}}


def lockstep_once(tmp: Path, seconds: float, layout: str) -> dict[str, Any]:
    sc = dataclasses.replace(scenarios.get("paper-lqr-bits7"), duration=seconds)
    run = read_run(run_scenario(sc, tmp, compose=composed_nodes(LAYOUTS[layout])).bag)
    js, cmd = run.joint_states, run.torque_command
    steps = int(round(seconds / 1e-3)) + 1
    wall = (js.log_ns[-1] - js.log_ns[0]) * 1e-9
    return {"steps_per_s": (len(js) - 1) / wall, "states": int(np.unique(js.stamp_ns).size),
            "commands": int(np.unique(cmd.stamp_ns).size), "expected": steps,
            "lossless": bool(np.unique(js.stamp_ns).size == steps == np.unique(cmd.stamp_ns).size)}


def median(rows: list[dict[str, Any]], key: str) -> float:
    return statistics.median(float(r[key]) for r in rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=20.0, help="realtime run length per layout and repetition")
    p.add_argument("--reps", type=int, default=2, help="realtime repetitions per layout (taking turns)")
    p.add_argument("--lockstep-seconds", type=float, default=10.0, help="graph time of the lockstep runs")
    p.add_argument("--layouts", nargs="*", default=list(LAYOUTS), choices=list(LAYOUTS))
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()
    load = os.getloadavg()[0]
    realtime: dict[str, list[dict[str, Any]]] = {k: [] for k in a.layouts}
    lockstep: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="dvsa-bench-compose-") as tmp:
        for rep in range(a.reps):
            for layout in a.layouts:
                print(f"realtime {layout} ({rep + 1}/{a.reps}), {a.seconds:g} s", flush=True)
                realtime[layout].append(realtime_once(Path(tmp) / f"rt-{layout}-{rep}", a.seconds, layout))
        for layout in [x for x in ("separate", "composed+recorder") if x in a.layouts]:
            print(f"lockstep {layout}, {a.lockstep_seconds:g} s of graph time", flush=True)
            started = time.monotonic()
            lockstep[layout] = lockstep_once(Path(tmp) / f"ls-{layout}", a.lockstep_seconds, layout)
            lockstep[layout]["wall_s"] = time.monotonic() - started
    rows = []
    for layout, runs in realtime.items():
        target = {"separate": "<= 0.6", "composed": "<= 0.3", "composed+recorder": "<= 0.3"}[layout]
        rows += [(f"realtime {layout}: closed-loop latency p50 [ms]", f"{median(runs, 'latency_p50_ms'):.3f}", target),
                 (f"  inter-arrival p99 / bare-loop p99 (same run)",
                  f"{median(runs, 'p99_ratio'):.2f} ({median(runs, 'p99_ms'):.2f} / {median(runs, 'bare_p99_ms'):.2f} ms)",
                  "<= 1.2"),
                 ("  lost states, lost commands, drift [steps]",
                  f"{max(r['lost'] for r in runs)}, {max(r['lost_commands'] for r in runs):.0f}, "
                  f"{max(abs(r['drift_steps']) for r in runs):.1f}", "0, 0, within 1"),
                 ("  states answered", f"{100 * median(runs, 'answered'):.2f} %", ">= 99.9 %"),
                 ("  CPU % per process", ", ".join(f"{n} {c:.0f}" for n, c in runs[-1]["cpu_percent"].items()), "")]
    for layout, r in lockstep.items():
        target = ">= 12000" if layout != "separate" else ">= 2500"
        rows += [(f"lockstep {layout}: steps/s (full graph, recorder)", f"{r['steps_per_s']:.0f}", target),
                 ("  lossless (states, commands of expected)", f"{r['lossless']} ({r['states']}, {r['commands']} of "
                  f"{r['expected']})", "True")]
    rows.append(("load average (1 min) at the start, 2 cores", f"{load:.2f}", ""))
    print_rows(rows)
    write_json(a.json, {"realtime": realtime, "lockstep": lockstep, "load_average": load,
                        "medians": {k: {m: median(v, m) for m in ("latency_p50_ms", "p99_ratio", "answered")}
                                    for k, v in realtime.items()}})


if __name__ == "__main__":
    main()
