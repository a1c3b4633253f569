"""Shared by the benchmarks: the host's own timing floor, and printing figures beside targets."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

# The harness shared with the tests lives under test/ (not in the installed product).
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from dvsa_harness.longrun import gap_stats_ms  # noqa: E402

# A bare Python loop sleeping to absolute 1 ms deadlines, no ROS: what this host allows at best.
BARE_LOOP = """
import time, sys, json
n = int(sys.argv[1]); dt = 1e-3; t0 = time.monotonic(); ticks = []
for k in range(1, n + 1):
    d = t0 + k * dt - time.monotonic()
    if d > 0: time.sleep(d)
    ticks.append(time.monotonic())
print(json.dumps(ticks))
"""


def start_bare_loop(seconds: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", BARE_LOOP, str(int(seconds * 1000))], stdout=subprocess.PIPE, text=True)


def bare_loop_gaps(proc: subprocess.Popen, timeout: float) -> dict[str, float]:
    return gaps_ms(np.array(json.loads(proc.communicate(timeout=timeout)[0])))


def gaps_ms(t: np.ndarray) -> dict[str, float]:
    """Inter-arrival p50 / p99 / max [ms] of times ``t`` [s]."""
    return gap_stats_ms(np.asarray(t) * 1e9)


def write_json(path: Path | None, data: object) -> None:
    """Write a benchmark's figures to ``path`` (if given), creating its folder."""
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=1, default=str))


def print_rows(rows: list[tuple[str, str, str]]) -> None:
    w = max(len(r[0]) for r in rows)
    for name, value, target in rows:
        print(f"{name:<{w}}  {value:>24}  {'target ' + target if target else ''}")
