"""Realtime control under load: the paper reference with a CPU hog and random SIGSTOPs of the controller.

Per controller, ``--trials`` runs (default 20) of plant, clutch manager, controller and recorder as
separate processes in realtime, a busy-loop process beside them and the controller stopped for a
random 50-300 ms ``--stops`` times during the move. A trial fails when its peak torque exceeds the
move's own by more than 1 N*m (wind-up), it diverges, or it ends more than 1e-3 rad from the target
(thresholds and why: test/dvsa_harness/load.py). Target: 0 failures for every controller.

    .venv/bin/python bench/bench_load.py [--trials 20] [--controllers lqr ctc mpc] [--json PATH]
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import tempfile
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(30 + os.getpid() % 60))

import numpy as np  # noqa: E402
from _common import write_json  # noqa: E402
from dvsa_harness.load import run_trial  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--stops", type=int, default=3)
    ap.add_argument("--controllers", nargs="+", default=["lqr", "ctc", "mpc"])
    ap.add_argument("--no-hog", action="store_true", help="without the CPU hog (SIGSTOPs only)")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    rng = np.random.default_rng(2026)
    out: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for kind in a.controllers:
            rows = out.setdefault(kind, [])
            for i in range(a.trials):
                trial = run_trial(kind, Path(tmp) / f"{kind}-{i}", rng, a.stops, hog=not a.no_hog)
                rows.append({**dataclasses.asdict(trial), "failures": trial.failures})
                print(f"{kind} trial {i + 1:2d}: RMS {trial.rms:.3g} rad, peak {trial.peak_torque:.3g} N*m "
                      f"(move needs {trial.needed:.3g}), end error {trial.end_error:.2g} rad, watchdog "
                      f"{trial.watchdog_s:.3f} s  {'FAIL: ' + '; '.join(trial.failures) if trial.failures else 'ok'}",
                      flush=True)
    print()
    for kind, rows in out.items():
        failed = sum(bool(r["failures"]) for r in rows)
        print(f"{kind}: {failed} of {len(rows)} trials failed (target 0); worst RMS "
              f"{max(r['rms'] for r in rows):.3g} rad, worst peak {max(r['peak_torque'] for r in rows):.3g} N*m")
    if a.json:
        write_json(a.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
