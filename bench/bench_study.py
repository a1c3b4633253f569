"""Speed of robustness studies: batched runs per second, a Sobol' study, Dask scaling (no ROS).

    .venv/bin/python bench/bench_study.py [--base-samples 1024] [--json out.json]

1. runs/s of one worker (one process, one thread) for LQR and CTC: closed-loop 3.5 s runs
   (3500 steps of 1 ms) of config/studies/mismatch-sobol.yaml's samples, one chunk of the
   study, gain design per sample and level included; and where a chunk's time goes;
2. that Sobol' study (5 parameters, N base samples: 7 N runs per controller, LQR and CTC) in
   this process, on Dask with 1 worker, and with 2 workers (wall time from submission to the
   last row written; cluster start-up printed apart);
3. the ratios: 2 workers / 1 worker, and Dask 1 worker / in-process.

Every figure is wall time, and beside it the CPU seconds the work took (this process's, and on
Dask the workers' too): on a host shared with other jobs the wall figures only hold when the load
average (printed) is below the number of cores, while runs per CPU second show the code's rate
and 2 x CPU(1 worker) / CPU(2 workers) the speed-up two free cores would give.
The stages run ``--rounds`` times (3), interleaved, and the best round of each is shown (the
JSON keeps every round).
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
    """Wall and CPU seconds of a block: this process's CPU, plus (with ``client``) its workers'."""

    def __init__(self, client=None) -> None:
        self.client = client

    def _cpu(self) -> float:
        workers = sum(self.client.run(time.process_time).values()) if self.client is not None else 0.0
        return time.process_time() + workers  # this process: the scheduler and client too, on Dask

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


def best(clocks: list[Clock]) -> Clock:
    return min(clocks, key=lambda c: c.wall)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--base-samples", type=int, default=1024)
    ap.add_argument("--rounds", type=int, default=3, help="rounds of every stage, interleaved; the best is shown")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    study = spec.load(ROOT / "config" / "studies" / "mismatch-sobol.yaml")
    study = dataclasses.replace(study, size=a.base_samples)
    n = sampling.count(study)
    total = n * len(study.controllers)
    size = min(study.chunk_size, n)
    out: dict = {"runs_per_controller": n, "controllers": [c.name for c in study.controllers],
                 "chunk_size": study.chunk_size, "cores": os.cpu_count(), "rounds": a.rounds, "load_start": load()}

    runs.run_chunk(study, 0, 0, 8)  # warm the per-process caches (reference table, Sobol' matrix)
    clients = {}
    try:
        for workers in (1, 2):
            start = time.perf_counter()
            clients[workers] = client = execute.connect(None, workers)
            client.wait_for_workers(workers, timeout=120)
            out[f"dask_{workers}_startup_s"] = time.perf_counter() - start
            client.run(runs.run_chunk, study, 0, 0, 8)  # warm each worker's caches, as above
        # Interleaved rounds: a burst of the other jobs on this host hits one round, not one stage.
        chunk: dict[str, list[Clock]] = {c.name: [] for c in study.controllers}
        stages: dict[str, list[Clock]] = {"in_process": [], "dask_1": [], "dask_2": []}
        for _ in range(a.rounds):
            for ci, c in enumerate(study.controllers):
                with Clock() as clock:
                    runs.run_chunk(study, ci, 0, size)
                chunk[c.name].append(clock)
            stages["in_process"].append(timed_study(study, None))
            for workers, client in clients.items():
                stages[f"dask_{workers}"].append(timed_study(study, client))
    finally:
        for client in reversed(list(clients.values())):  # newest first: each restores the log levels it silenced
            cluster = client.cluster
            client.close()
            cluster.close()
    per_worker = {}
    for name, clocks in chunk.items():
        c = best(clocks)
        per_worker[name] = {"runs_per_s": size / c.wall, "runs_per_cpu_s": size / c.cpu, "load": c.load,
                            "all_runs_per_s": [size / x.wall for x in clocks]}
    out["one_worker"] = per_worker
    out["lqr_chunk_cpu_s"] = breakdown(study, size)
    for k, clocks in stages.items():
        c = best(clocks)
        out[k] = {"wall_s": c.wall, "cpu_s": c.cpu, "load": c.load, "all_wall_s": [x.wall for x in clocks]}
    d1, d2, local = (best(stages[k]) for k in ("dask_1", "dask_2", "in_process"))
    out["speedup_2_vs_1"] = d1.wall / d2.wall
    # What 2 free cores would give: the work of 1 worker spread over 2, after the CPU the second adds.
    out["speedup_2_vs_1_cpu_bound"] = 2 * d1.cpu / d2.cpu
    out["dask_1_vs_in_process"] = d1.wall / local.wall
    out["dask_1_vs_in_process_cpu"] = d1.cpu / local.cpu
    out["load_end"] = load()

    full = a.base_samples == 1024

    def cell(c: Clock) -> str:
        return f"{c.wall:.1f} s ({c.cpu:.1f} CPU s, load {c.load:.1f})"

    rows = [(f"load average at start (1 min; {os.cpu_count()} cores); best of {a.rounds} rounds",
             f"{out['load_start']:.1f}", "")]
    rows += [(f"{k} runs/s per worker (3.5 s runs, design incl., {size}/chunk)",
              f"{v['runs_per_s']:,.0f} ({v['runs_per_cpu_s']:,.0f}/CPU s, load {v['load']:.1f})", ">= 2000")
             for k, v in per_worker.items()]
    b = out["lqr_chunk_cpu_s"]
    rows += [("  lqr chunk CPU: design / radius / loop [s]",
              f"{b['design']:.2f} / {b['radius']:.2f} / {b['loop']:.2f}", "")]
    rows += [(f"Sobol' 5 params x {a.base_samples} ({total} runs), in process", cell(local), "<= 30 s" if full else ""),
             ("  on Dask, 1 worker", cell(d1), ""),
             ("  on Dask, 2 workers", cell(d2), "<= 30 s" if full else ""),
             ("  local cluster start-up, 1 / 2 workers [s]",
              f"{out['dask_1_startup_s']:.1f} / {out['dask_2_startup_s']:.1f}", ""),
             ("2 workers / 1 worker speed-up (wall)", f"{out['speedup_2_vs_1']:.2f}x", ">= 1.7x"),
             ("  on 2 free cores (2 x CPU s of 1 worker / CPU s of 2)", f"{out['speedup_2_vs_1_cpu_bound']:.2f}x", ""),
             ("Dask 1 worker / in-process (wall; CPU)",
              f"{out['dask_1_vs_in_process']:.2f}; {out['dask_1_vs_in_process_cpu']:.2f}", "<= 1.15"),
             ("load average at end", f"{out['load_end']:.1f}", "")]
    print_rows(rows)
    out["rows"] = rows
    write_json(a.json, out)


if __name__ == "__main__":
    main()
