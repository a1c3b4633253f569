"""Soak: the full graph in realtime for 10 minutes, a stiffness switch every second, recorder on.

Targets: 0 messages lost, no drift, RSS growth under 5 MB per process, bag size as expected
(bytes per second steady). Prints the same table as bench_graph plus the bag rate.

    .venv/bin/python bench/bench_soak.py [--minutes 10] [--json bench/results/soak.json]
"""
from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(20 + os.getpid() % 80))

from _common import print_rows, write_json  # noqa: E402
from bench_graph import rows_of  # noqa: E402
from dvsa_harness.longrun import run_realtime_graph  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()
    seconds = a.minutes * 60
    with tempfile.TemporaryDirectory(prefix="dvsa-soak-") as tmp:
        r = run_realtime_graph(Path(tmp), seconds, switch_period=1.0, say=print)
    r.pop("bag")
    total_s = r["joint_states"]["recorded"] / 1000.0
    r["bag_mb_per_min"] = r["bag_mb"] / total_s * 60
    rows = rows_of(r, None)
    rows.append(("bag rate [MB/min]", f"{r['bag_mb_per_min']:.2f}", "steady"))
    print_rows(rows)
    write_json(a.json, r)


if __name__ == "__main__":
    main()
