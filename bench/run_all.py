"""Run every benchmark, print their tables, and collect the JSON under bench/results/.

    .venv/bin/python bench/run_all.py [--quick]

Benchmarks print figures with their targets beside them; they are not tests (the host is shared
and stalls), so nothing here fails on a missed target.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"


def run(name: str, args: list[str]) -> dict:
    out = RESULTS / f"{name}.json"
    print(f"\n=== {name} ===", flush=True)
    start = time.monotonic()
    code = subprocess.call([sys.executable, str(HERE / f"{name}.py"), *args, "--json", str(out)])
    wall = time.monotonic() - start
    data = json.loads(out.read_text()) if out.exists() and code == 0 else None
    return {"exit_code": code, "wall_s": wall, "result": data}


def paper_wall_time() -> dict:
    print("\n=== dvsa paper (wall time) ===", flush=True)
    runs = RESULTS / "paper-runs"
    start = time.monotonic()
    code = subprocess.call([str(Path(sys.executable).parent / "dvsa"), "--runs", str(runs), "paper"])
    wall = time.monotonic() - start
    print(f"dvsa paper: {wall:.0f} s (target < 120 s), exit {code}")
    return {"exit_code": code, "wall_s": wall, "target_s": 120}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="shorter realtime run, no dvsa paper")
    a = ap.parse_args()
    RESULTS.mkdir(exist_ok=True)
    summary = {
        "when": datetime.now(timezone.utc).isoformat(),
        "plant": run("bench_plant", ["--seconds", "10" if a.quick else "30"]),
        "estimator": run("bench_estimator", ["--seeds", "5" if a.quick else "20"]),
        "identification": run("bench_identification", ["--no-sweep"] if a.quick else []),
        "control": run("bench_control", []),
    }
    if not a.quick:
        summary["paper"] = paper_wall_time()
    (RESULTS / "all.json").write_text(json.dumps(summary, indent=1))
    print(f"\nwrote {RESULTS / 'all.json'}")


if __name__ == "__main__":
    main()
