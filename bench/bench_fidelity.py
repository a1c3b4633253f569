"""Fidelity: the plant against closed forms, and the ROS graph (processes, lockstep) against the
no-ROS simulation of the same scenario.

    .venv/bin/python bench/bench_fidelity.py [--scenarios paper-lqr-bits7 ...] [--reps N] [--json FILE]

Each scenario runs ``--reps`` times on a fresh graph; lockstep must give the same bits every time.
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
    """One lockstep run of ``name`` against simulate(): RMS tracking error ratio [per joint], max |difference|.

    Both errors are taken against the scenario's reference from t = 0 (simulate()'s), at the stamps
    0..n the plant recorded (it holds at lockstep_end), so a trajectory started a step late, or a
    step taken with another torque, shows in the ratio instead of hiding in the graph's own desired.
    """
    sc = scenario_file.get(name)
    run = read_run(run_scenario(sc, tmp / name).bag)
    traj = CubicTrajectory([w.time for w in sc.trajectory], [w.position for w in sc.trajectory],
                           [w.velocity for w in sc.trajectory])
    base = simulate(make_controller(sc.controller, P, 1e-3), traj, ClutchPlan(sc.bits, 0.0, sc.schedule), sc.duration)
    stamps = np.round(base.t * 1e9).astype(np.int64)
    js, cmd = run.joint_states, run.torque_command
    _, i_js, i_sim = np.intersect1d(js.stamp_ns, stamps, return_indices=True)
    _, i_cmd, i_usim = np.intersect1d(cmd.stamp_ns, stamps, return_indices=True)  # first answer per stamp
    err_graph = js.position[i_js] - base.reference[i_sim]
    rms_graph = np.sqrt(np.mean(err_graph**2, axis=0))
    rms_sim = np.sqrt(np.mean(base.error**2, axis=0))
    return {"rms_graph_deg": np.degrees(rms_graph).tolist(), "rms_sim_deg": np.degrees(rms_sim).tolist(),
            "ratio": (rms_graph / rms_sim).tolist(), "states": int(i_js.size), "expected_states": int(stamps.size),
            "recorded_states": len(js),
            "max_position_difference_rad": float(np.max(np.abs(js.position[i_js] - base.q[i_sim][:, [0, 2]]))),
            "max_torque_difference_nm": float(np.max(np.abs(cmd.effort[i_cmd] - base.u[i_usim]))),
            # kept to compare the repetitions with each other bit for bit (not written to JSON)
            "_bits": (js.stamp_ns.tobytes() + js.position.tobytes() + js.velocity.tobytes()
                      + cmd.stamp_ns[i_cmd].tobytes() + cmd.effort[i_cmd].tobytes())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--scenarios", nargs="*", default=["paper-lqr-bits7", "paper-lqr-switching", "paper-ctc-bits7",
                                                       "paper-ctc-switching"])
    p.add_argument("--reps", type=int, default=3, help="fresh-graph runs of each scenario (default 3)")
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()
    closed = {f"{side} bits {b}": clamped_ringdown_error(b, side) for side in ("motor", "load") for b in range(1, 8)}
    graph: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory(prefix="dvsa-fidelity-") as tmp:
        for rep in range(a.reps):  # interleaved, as the runs were: a scenario is not always first
            for name in a.scenarios:
                g = graph_vs_simulation(name, Path(tmp) / f"rep{rep}")
                graph.setdefault(name, []).append(g)
                print(f"rep {rep + 1}/{a.reps} {name}: RMS graph / no-ROS {g['ratio'][0]:.4f}, {g['ratio'][1]:.4f}; "
                      f"max |graph - no-ROS| {g['max_position_difference_rad']:.1e} rad; "
                      f"{g['recorded_states']} states (expected {g['expected_states']})", flush=True)
    rows = [("plant vs closed form, worst of 14 ringdowns [rad]", f"{max(closed.values()):.1e}", "< 1e-9")]
    for name, reps in graph.items():
        ratio = np.array([g["ratio"] for g in reps])
        rows.append((f"{name}: RMS graph / no-ROS (motor, load), min-max of {len(reps)}",
                     f"{ratio[:, 0].min():.4f}-{ratio[:, 0].max():.4f}, {ratio[:, 1].min():.4f}-{ratio[:, 1].max():.4f}",
                     "<= 1.05"))
        rows.append((f"{name}: max |theta graph - no-ROS| over {len(reps)} [rad]",
                     f"{max(g['max_position_difference_rad'] for g in reps):.1e}", "<= 1e-9"))
        same = sum(g["_bits"] == reps[0]["_bits"] for g in reps)
        rows.append((f"{name}: runs bit-identical to the first", f"{same}/{len(reps)}", f"{len(reps)}/{len(reps)}"))
    print_rows(rows)
    graph_json = {name: [{k: v for k, v in g.items() if not k.startswith("_")} for g in reps] for name, reps in graph.items()}
    write_json(a.json, {"closed_form_max_error_rad": closed, "graph_vs_simulation": graph_json, "rows": rows})


if __name__ == "__main__":
    main()
