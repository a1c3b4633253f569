"""Speed of robustness studies: batched runs per second, a Sobol' study, Dask scaling (no ROS).

    .venv/bin/python bench/bench_study.py [--base-samples 1024] [--json out.json]

1. runs/s of one process for LQR and CTC: closed-loop 3.5 s runs (3500 steps of 1 ms) of
   config/studies/mismatch-sobol.yaml's samples, gain design per sample and level included;
2. that Sobol' study (5 parameters, N base samples: 7 N runs per controller, LQR and CTC) in
   this process, on Dask with 1 worker, and with 2 workers (wall time from submission to the
   last row written; cluster start-up printed apart);
3. the ratios: 2 workers / 1 worker, and Dask 1 worker / in-process.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

from _common import print_rows, write_json

ROOT = Path(__file__).resolve().parents[1]
try:
    from dvsa_bringup.study import execute, runs, sampling, spec
except ImportError:  # a checkout without the packages installed
    sys.path[:0] = [str(ROOT / "src" / p) for p in ("dvsa_sim", "dvsa_control", "dvsa_bringup")]
    from dvsa_bringup.study import execute, runs, sampling, spec


def timed_study(study, client) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        store = execute.ChunkStore(Path(tmp), study)
        start = time.perf_counter()
        execute.execute(study, store, client)
        return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--base-samples", type=int, default=1024)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    study = spec.load(ROOT / "config" / "studies" / "mismatch-sobol.yaml")
    study = dataclasses.replace(study, size=a.base_samples)
    n = sampling.count(study)
    out: dict = {"runs_per_controller": n, "controllers": [c.name for c in study.controllers]}

    per_worker = {}
    runs.run_chunk(study, 0, 0, 8)  # warm the per-process caches (reference table, Sobol' matrix)
    for ci, c in enumerate(study.controllers):
        size = min(1024, n)
        start = time.perf_counter()
        runs.run_chunk(study, ci, 0, size)
        per_worker[c.name] = size / (time.perf_counter() - start)
    out["runs_per_s_one_process"] = per_worker

    out["sobol_in_process_s"] = timed_study(study, None)
    for workers in (1, 2):
        start = time.perf_counter()
        client = execute.connect(None, workers)
        client.wait_for_workers(workers)
        startup = time.perf_counter() - start
        try:
            timed_study(dataclasses.replace(study, chunk_size=study.chunk_size), client)  # warm the workers
            wall = timed_study(study, client)
        finally:
            cluster = client.cluster
            client.close()
            cluster.close()
        out[f"dask_{workers}_workers_s"], out[f"dask_{workers}_workers_startup_s"] = wall, startup
    out["speedup_2_vs_1"] = out["dask_1_workers_s"] / out["dask_2_workers_s"]
    out["dask_1_vs_in_process"] = out["dask_1_workers_s"] / out["sobol_in_process_s"]

    total = n * len(study.controllers)
    rows = [(f"{k} runs/s, one process (3.5 s runs, design included)", f"{v:,.0f}", ">= 2000")
            for k, v in per_worker.items()]
    rows += [(f"Sobol' 5 params x {a.base_samples} ({total} runs), in process [s]",
              f"{out['sobol_in_process_s']:.1f}", "<= 30" if a.base_samples == 1024 else ""),
             ("  on Dask, 1 worker [s]", f"{out['dask_1_workers_s']:.1f}", ""),
             ("  on Dask, 2 workers [s]", f"{out['dask_2_workers_s']:.1f}", "<= 30" if a.base_samples == 1024 else ""),
             ("  local cluster start-up, 2 workers [s]", f"{out['dask_2_workers_startup_s']:.1f}", ""),
             ("2 workers / 1 worker speed-up", f"{out['speedup_2_vs_1']:.2f}x", ">= 1.7x"),
             ("Dask 1 worker / in-process time", f"{out['dask_1_vs_in_process']:.2f}", "<= 1.15")]
    print_rows(rows)
    out["rows"] = rows
    write_json(a.json, out)


if __name__ == "__main__":
    main()
