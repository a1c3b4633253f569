"""Fidelity: the plant against closed forms, and the ROS graph (processes, lockstep) against the
no-ROS simulation of the same scenario.

    .venv/bin/python bench/bench_fidelity.py [--scenarios paper-lqr-bits7 ...] [--json FILE]
"""
from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(20 + os.getpid() % 80))

from _common import print_rows, write_json  # noqa: E402
from dvsa_bringup import scenarios as scenario_file  # noqa: E402
from dvsa_bringup.bag import read_run  # noqa: E402
from dvsa_bringup.runner import run_scenario  # noqa: E402
from dvsa_control.registry import make_controller  # noqa: E402
from dvsa_control.simulate import simulate  # noqa: E402
from dvsa_control.trajectory import CubicTrajectory  # noqa: E402
from dvsa_sim.actuator import Actuator  # noqa: E402
from dvsa_sim.clutch import ClutchPlan  # noqa: E402
from dvsa_sim.model import ActuatorParams  # noqa: E402

P = ActuatorParams()


def clamped_ringdown_error(bits: int, side: str, x0: float = 0.1, n: int = 3000) -> float:
    """Max |plant - closed form| [rad] of a free ringdown with the other joint clamped."""
    act = Actuator(P, bits=bits)
    act.clamp("load" if side == "motor" else "motor")
    act.reset([x0, 0.0] if side == "motor" else [0.0, x0])
    i = 0 if side == "motor" else 1
    inertia, damping = (P.motor_inertia, P.motor_damping) if side == "motor" else (P.load_inertia, P.load_damping)
    wn = math.sqrt(P.gear_ratio * bits * P.k0 / inertia)
    zeta = damping / (2 * math.sqrt(P.gear_ratio * bits * P.k0 * inertia))
    wd = wn * math.sqrt(1 - zeta**2)
    t = np.arange(1, n + 1) * act.dt
    expected = x0 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    xs = np.empty(n)
    for k in range(n):
        act.step([0.0, 0.0])
        xs[k] = act.snapshot().position[i]
    return float(np.max(np.abs(xs - expected)))


def graph_vs_simulation(name: str, tmp: Path) -> dict:
    """RMS tracking error of the recorded graph run over that of simulate() [per joint]."""
    sc = scenario_file.get(name)
    run = read_run(run_scenario(sc, tmp / name).bag)
    js, ref = run.joint_states, run.desired
    common, i_js, i_ref = np.intersect1d(js.stamp_ns, ref.stamp_ns, return_indices=True)
    keep = common <= int(round(sc.duration * 1e9))
    err_graph = (js.position[i_js] - ref.position[i_ref])[keep]
    traj = CubicTrajectory([w.time for w in sc.trajectory], [w.position for w in sc.trajectory],
                           [w.velocity for w in sc.trajectory])
    base = simulate(make_controller(sc.controller, P, 1e-3), traj, ClutchPlan(sc.bits, 0.0, sc.schedule), sc.duration)
    rms_graph = np.sqrt(np.mean(err_graph**2, axis=0))
    rms_sim = np.sqrt(np.mean(base.error**2, axis=0))
    return {"rms_graph_deg": np.degrees(rms_graph).tolist(), "rms_sim_deg": np.degrees(rms_sim).tolist(),
            "ratio": (rms_graph / rms_sim).tolist(), "states": int(keep.sum())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--scenarios", nargs="*", default=["paper-lqr-bits7", "paper-ctc-bits7", "paper-ctc-switching"])
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()
    closed = {f"{side} bits {b}": clamped_ringdown_error(b, side) for side in ("motor", "load") for b in range(1, 8)}
    with tempfile.TemporaryDirectory(prefix="dvsa-fidelity-") as tmp:
        graph = {name: graph_vs_simulation(name, Path(tmp)) for name in a.scenarios}
    rows = [("plant vs closed form, worst of 14 ringdowns [rad]", f"{max(closed.values()):.1e}", "< 1e-9")]
    for name, g in graph.items():
        rows.append((f"{name}: RMS graph / no-ROS (motor, load)", f"{g['ratio'][0]:.4f}, {g['ratio'][1]:.4f}", "<= 1.05"))
    print_rows(rows)
    write_json(a.json, {"closed_form_max_error_rad": closed, "graph_vs_simulation": graph, "rows": rows})


if __name__ == "__main__":
    main()
