"""Accuracy of the ringdown estimators on the 14 default identification experiments.

For each side (motor, load) and stiffness bits 1..7 (k = N * bits * K0) the exact free
ringdown released from rest at ``--x0`` is sampled at ``--fs`` for ``--duration`` seconds,
once noise-free and ``--seeds`` times through a 4096 counts/rev encoder plus 1e-4 rad white
noise. Prints the relative errors [%] of I and B for the log-decrement and the sine-fit
estimators (worst over the seeds), and the worst case of each column.

    PYTHONPATH=src/dvsa_ident python bench/bench_estimator.py [--seeds 20]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

try:
    from dvsa_ident.estimator import estimate_log_decrement, estimate_sine_fit
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "dvsa_ident"))
    from dvsa_ident.estimator import estimate_log_decrement, estimate_sine_fit

N, K0 = 4, 7.16
SIDES = {"motor": (0.005, 0.05), "load": (0.02, 0.1)}
COUNT = 2 * math.pi / 4096
KEYS = ("log_decrement_inertia", "log_decrement_damping", "sine_fit_inertia", "sine_fit_damping")


def ringdown(inertia, damping, k, x0, fs, duration, offset):
    t = np.arange(int(round(duration * fs)) + 1) / fs
    sigma = damping / (2 * inertia)
    omega_d = math.sqrt(k / inertia - sigma**2)
    x = x0 * np.exp(-sigma * t) * (np.cos(omega_d * t) + sigma / omega_d * np.sin(omega_d * t))
    return t, offset + x


def errors(t, x, k, inertia, damping):
    """[log-dec I, log-dec B, sine-fit I, sine-fit B] relative errors [%], cycles, seconds."""
    start = time.perf_counter()
    ld = estimate_log_decrement(t, x, k)
    sf = estimate_sine_fit(t, x, k, initial=ld)
    elapsed = time.perf_counter() - start
    err = [[abs(e.inertia / inertia - 1), abs(e.damping / damping - 1)] for e in (ld, sf)]
    return 100 * np.ravel(err), ld.cycles, elapsed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--x0", type=float, default=0.1, help="initial deflection [rad]")
    ap.add_argument("--fs", type=float, default=1000.0, help="sampling rate [Hz]")
    ap.add_argument("--duration", type=float, default=3.0, help="record length [s]")
    ap.add_argument("--offset", type=float, default=0.37, help="equilibrium angle [rad]")
    ap.add_argument("--seeds", type=int, default=20, help="noisy runs per configuration")
    ap.add_argument("--json", type=Path, help="also write the table as JSON to this file")
    args = ap.parse_args()

    head = (f"{'side':>5} {'bits':>4} {'k':>7} | {'cyc':>3} {'LD I%':>9} {'LD B%':>9} "
            f"{'SF I%':>9} {'SF B%':>9} | {'cyc':>3} {'LD I%':>7} {'LD B%':>7} "
            f"{'SF I%':>7} {'SF B%':>7}")
    print(f"x0 = {args.x0} rad, fs = {args.fs:g} Hz, {args.duration:g} s, offset "
          f"{args.offset} rad; noisy: 4096 counts/rev + 1e-4 rad rms, worst of "
          f"{args.seeds} seeds")
    print(f"{'':>18} | {'noise-free':^43} | {'encoder + noise':^35}")
    print(head)
    print("-" * len(head))
    worst_clean, worst_noisy, total, runs = np.zeros(4), np.zeros(4), 0.0, 0
    rows = []
    for side, (inertia, damping) in SIDES.items():
        for bits in range(1, 8):
            k = N * bits * K0
            t, x = ringdown(inertia, damping, k, args.x0, args.fs, args.duration, args.offset)
            clean, cyc, dt = errors(t, x, k, inertia, damping)
            total, runs = total + dt, runs + 1
            noisy, ncyc = np.zeros(4), 0
            for seed in range(args.seeds):
                rng = np.random.default_rng(1000 * bits + 100 * (side == "load") + seed)
                xq = np.round(x / COUNT) * COUNT + rng.normal(0.0, 1e-4, x.size)
                e, ncyc, dt = errors(t, xq, k, inertia, damping)
                noisy = np.maximum(noisy, e)
                total, runs = total + dt, runs + 1
            worst_clean = np.maximum(worst_clean, clean)
            worst_noisy = np.maximum(worst_noisy, noisy)
            rows.append({"side": side, "bits": bits, "stiffness": k, "cycles": cyc,
                         "noise_free_pct": dict(zip(KEYS, clean.tolist())),
                         "encoder_noise_pct": dict(zip(KEYS, noisy.tolist()))})
            print(f"{side:>5} {bits:>4} {k:7.2f} | {cyc:>3} "
                  + " ".join(f"{v:9.2e}" for v in clean)
                  + f" | {ncyc:>3} " + " ".join(f"{v:7.4f}" for v in noisy))
    print("-" * len(head))
    print(f"{'worst':>18} |     " + " ".join(f"{v:9.2e}" for v in worst_clean)
          + " |     " + " ".join(f"{v:7.4f}" for v in worst_noisy))
    print(f"targets: noise-free < 0.05 %, encoder + noise < 1 %; "
          f"{1e3 * total / runs:.1f} ms per trace (both estimators)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            "bench": "estimator", "settings": vars(args) | {"json": str(args.json)},
            "worst_noise_free_pct": dict(zip(KEYS, worst_clean.tolist())),
            "worst_encoder_noise_pct": dict(zip(KEYS, worst_noisy.tolist())),
            "ms_per_trace": 1e3 * total / runs, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
