"""Realtime, full graph: plant, clutch_manager, a controller (LQR by default) and recorder as 4 processes, 60 s.

Prints each figure with its target and writes JSON. A bare deadline loop runs beside the graph
(same run, same host load) so the jitter figures can be read against the host's own floor.

    .venv/bin/python bench/bench_graph.py [--seconds 60] [--controller lqr] [--switch-period 0] [--json FILE]
"""
from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(20 + os.getpid() % 80))

from _common import bare_loop_gaps, print_rows, start_bare_loop, write_json  # noqa: E402
from dvsa_harness.longrun import run_realtime_graph  # noqa: E402


def rows_of(r: dict, bare: dict[str, float] | None) -> list[tuple[str, str, str]]:
    js, c, lat = r["joint_states"], r["controller"], r["latency_ms"]
    rows = [
        ("joint_states mean rate at the recorder [Hz]", f"{js['rate_hz']:.2f}", ">= 999"),
        (f"drift over {r['drift_over_s']:.0f} s [steps]", f"{r['drift_steps']:+.1f}", "within 1"),
        ("late / skipped steps", f"{r['late_steps']} / {r['skipped_steps']}", "(counted, host stalls)"),
        ("lost plant -> recorder", str(js["lost_plant_to_recorder"]), "0"),
        ("lost controller -> plant (recorded - at plant)", f"{c['lost_controller_to_plant']:.0f}", "0"),
        ("states answered by the controller", f"{100 * c['answered_fraction']:.3f} %", ">= 99.9 %"),
        ("inter-arrival p50 / p99 / max [ms]", "{p50:.2f} / {p99:.2f} / {max:.1f}".format(**js["inter_arrival_ms"]), ""),
    ]
    if bare is not None:
        rows += [
            ("bare deadline loop p50 / p99 / max [ms]", "{p50:.2f} / {p99:.2f} / {max:.1f}".format(**bare), "(host floor)"),
            ("p99 ratio graph / bare loop", f"{js['inter_arrival_ms']['p99'] / bare['p99']:.2f}", "<= 1.2")]
    win = r["latency_1s_windows_ms"]
    rows.append(("closed-loop latency p50 / p99, per-second median [ms]", f"{win['p50']:.2f} / {win['p99']:.2f}",
                 "p50 <= 0.6"))
    rows.append(("  worst second's p99; whole run incl. start p50 / p99 [ms]",
                 f"{win['p99_worst']:.1f}; {lat['p50']:.2f} / {lat['p99']:.1f}", ""))
    for name, p in r["processes"].items():
        rows.append((f"{name}: CPU, RSS start -> end", f"{p['cpu_percent']:.0f} %, {p['rss_start_mb']:.1f} -> "
                     f"{p['rss_end_mb']:.1f} MB", "growth < 5 MB"))
    rows.append(("bag size [MB]", f"{r['bag_mb']:.1f}", ""))
    if r["switches"]["requested"]:
        rows.append(("stiffness switches requested / seen", f"{r['switches']['requested']} / {r['switches']['observed']}",
                     "equal"))
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--controller", default="lqr", help="a registered controller (lqr, ctc, mpc, a plugin)")
    p.add_argument("--switch-period", type=float, default=0.0, help="switch the stiffness this often [s] (0: never)")
    p.add_argument("--params-file", type=Path, action="append", default=[], help="extra ROS parameter file(s)")
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="dvsa-bench-graph-") as tmp:
        bare_proc = None

        def during(graph, sup, elapsed: float) -> bool:
            nonlocal bare_proc
            if bare_proc is None:  # beside the measured window, under the same load
                bare_proc = start_bare_loop(a.seconds)
            return False

        r = run_realtime_graph(Path(tmp), a.seconds, controller=a.controller, switch_period=a.switch_period, during=during, say=print,
                               params_files=[f.resolve() for f in a.params_file])
        bare = bare_loop_gaps(bare_proc, 60)
    r["bare_loop_gap_ms"] = bare
    r["p99_ratio_to_bare_loop"] = r["joint_states"]["inter_arrival_ms"]["p99"] / bare["p99"]
    r.pop("bag")
    print_rows(rows_of(r, bare))
    write_json(a.json, r)


if __name__ == "__main__":
    main()
