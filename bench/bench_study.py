"""Speed of robustness studies: batched runs per second, a Sobol' study, Dask scaling (no ROS).

    .venv/bin/python bench/bench_study.py [--base-samples 1024] [--json out.json]

1. runs/s of one worker (one process, one thread) for LQR and CTC: closed-loop 3.5 s runs
   (3500 steps of 1 ms) of config/studies/mismatch-sobol.yaml's samples, one chunk of the
   study, gain design per sample and level included; and where a chunk's time goes;
2. that Sobol' study (5 parameters, N base samples: 7 N runs per controller, LQR and CTC) in
   this process, on Dask with 1 worker, and with 2 workers (wall time from submission to the
   last row written; cluster start-up printed apart);
3. the ratios: 2 workers / 1 worker, and Dask 1 worker / in-process.

Every figure is wall time, and beside it the CPU seconds the work took (this process's, or
the workers' own): on a host shared with other jobs the wall figures only hold when the load
average (printed) is below the number of cores, while runs per CPU second show the code's rate.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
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


def load() -> float:
    return os.getloadavg()[0]


class Clock:
    """Wall and CPU seconds of a block: this process's CPU, or (with ``client``) its workers' summed."""

    def __init__(self, client=None) -> None:
        self.client = client

    def _cpu(self) -> float:
        if self.client is None:
            return time.process_time()
        return sum(self.client.run(time.process_time).values())

    def __enter__(self) -> "Clock":
        self.load_before, self.cpu0, self.t0 = load(), self._cpu(), time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.wall = time.perf_counter() - self.t0
        self.cpu = self._cpu() - self.cpu0
        self.load = max(self.load_before, load())


def timed_study(study, client) -> Clock:
    with tempfile.TemporaryDirectory() as tmp:
        store = execute.ChunkStore(Path(tmp), study)
        with Clock(client) as clock:
            execute.execute(study, store, client)
    return clock


def breakdown(study, size: int) -> dict[str, float]:
    """CPU seconds of one LQR chunk's parts: the designs (Riccati per sample and level), the closed
    loops' spectral radius, and the 3500-step loop with its metrics (the rest)."""
    import numpy as np
    from dvsa_control import batch
    from threadpoolctl import threadpool_limits

    vals = sampling.values(study, 0, size)
    truth, est = runs.models(study, vals)
    sched = runs._schedule(study)
    with threadpool_limits(1):
        c = time.process_time()
        law = batch._LqrLaw(est, sched.levels, sched, batch.DEFAULT_Q, batch.DEFAULT_R)
        design = time.process_time() - c
        c = time.process_time()
        for lvl in sched.levels:
            np.linalg.eigvals(law.closed_loop(lvl, *batch.discretize(truth, lvl, sched.dt)))
        radius = time.process_time() - c
        c = time.process_time()
        batch.simulate_batch("lqr", truth, est, sched)
        total = time.process_time() - c
    return {"design": design, "radius": radius, "loop": total - design - radius, "total": total}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--base-samples", type=int, default=1024)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    study = spec.load(ROOT / "config" / "studies" / "mismatch-sobol.yaml")
    study = dataclasses.replace(study, size=a.base_samples)
    n = sampling.count(study)
    total = n * len(study.controllers)
    size = min(study.chunk_size, n)
    out: dict = {"runs_per_controller": n, "controllers": [c.name for c in study.controllers],
                 "chunk_size": study.chunk_size, "cores": os.cpu_count(), "load_start": load()}

    runs.run_chunk(study, 0, 0, 8)  # warm the per-process caches (reference table, Sobol' matrix)
    per_worker = {}
    for ci, c in enumerate(study.controllers):
        with Clock() as clock:
            runs.run_chunk(study, ci, 0, size)
        per_worker[c.name] = {"runs_per_s": size / clock.wall, "runs_per_cpu_s": size / clock.cpu, "load": clock.load}
    out["one_worker"] = per_worker
    out["lqr_chunk_cpu_s"] = breakdown(study, size)

    stages = {"in_process": timed_study(study, None)}
    for workers in (1, 2):
        start = time.perf_counter()
        client = execute.connect(None, workers)
        try:
            client.wait_for_workers(workers, timeout=120)
            out[f"dask_{workers}_startup_s"] = time.perf_counter() - start
            client.run(runs.run_chunk, study, 0, 0, 8)  # warm each worker's caches, as above
            stages[f"dask_{workers}"] = timed_study(study, client)
        finally:
            cluster = client.cluster
            client.close()
            cluster.close()
    for k, c in stages.items():
        out[k] = {"wall_s": c.wall, "cpu_s": c.cpu, "load": c.load}
    d1, d2, local = stages["dask_1"], stages["dask_2"], stages["in_process"]
    out["speedup_2_vs_1"] = d1.wall / d2.wall
    out["dask_1_vs_in_process"] = d1.wall / local.wall
    out["dask_1_vs_in_process_cpu"] = d1.cpu / local.cpu
    out["load_end"] = load()

    full = a.base_samples == 1024

    def cell(c: Clock) -> str:
        return f"{c.wall:.1f} s ({c.cpu:.1f} CPU s, load {c.load:.1f})"

    rows = [(f"load average at start (1 min; {os.cpu_count()} cores)", f"{out['load_start']:.1f}", "")]
    rows += [(f"{k} runs/s per worker (3.5 s runs, design incl., {size}/chunk)",
              f"{v['runs_per_s']:,.0f} ({v['runs_per_cpu_s']:,.0f}/CPU s, load {v['load']:.1f})", ">= 2000")
             for k, v in per_worker.items()]
    b = out["lqr_chunk_cpu_s"]
    rows += [(f"  lqr chunk CPU: design / radius / loop [s]",
              f"{b['design']:.2f} / {b['radius']:.2f} / {b['loop']:.2f}", "")]
    rows += [(f"Sobol' 5 params x {a.base_samples} ({total} runs), in process", cell(local), "<= 30 s" if full else ""),
             ("  on Dask, 1 worker", cell(d1), ""),
             ("  on Dask, 2 workers", cell(d2), "<= 30 s" if full else ""),
             ("  local cluster start-up, 1 / 2 workers [s]",
              f"{out['dask_1_startup_s']:.1f} / {out['dask_2_startup_s']:.1f}", ""),
             ("2 workers / 1 worker speed-up (wall)", f"{out['speedup_2_vs_1']:.2f}x", ">= 1.7x"),
             ("Dask 1 worker / in-process (wall; CPU)",
              f"{out['dask_1_vs_in_process']:.2f}; {out['dask_1_vs_in_process_cpu']:.2f}", "<= 1.15"),
             ("load average at end", f"{out['load_end']:.1f}", "")]
    print_rows(rows)
    out["rows"] = rows
    write_json(a.json, out)


if __name__ == "__main__":
    main()
