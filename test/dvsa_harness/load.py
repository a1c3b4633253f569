"""The realtime paper reference under load: a CPU hog and random SIGSTOPs of the controller.

One trial: plant, clutch manager, the controller and the recorder in realtime (separate
processes), a busy-loop process beside them, and the controller stopped (SIGSTOP) for a random
50-300 ms a few times during the move. Judged from the bag: the peak torque against what the
move needs, divergence, and the error at the end. ``bench/bench_load.py`` runs 20 trials per
controller; ``test/integration/test_load.py`` one.
"""
from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dvsa_bringup import scenarios
from dvsa_bringup.bag import read_run
from dvsa_bringup.graph import Graph
from dvsa_bringup.runner import run_scenario
from dvsa_control import registry
from dvsa_control.simulate import simulate
from dvsa_control.trajectory import CubicTrajectory
from dvsa_sim.model import ActuatorParams

NEEDED_MARGIN = 1.0  # [N*m] above the move's own peak torque. Why: a 300 ms stall at zero torque lets
# the 0 -> 10 deg cubic run ahead by at most 0.087 rad/s * 0.3 s = 0.026 rad; catching that up in the
# controllers' ~10 ms time constant on I_L = 0.02 kg*m^2 takes ~0.5 N*m. More means wind-up.
END_TOLERANCE = 1e-3  # [rad] from the target at the end of the run (0.5 s after the move)
DIVERGED_RMS = 0.1  # [rad] worst-axis RMS error: the actuator left the reference
HOG = "while True: pass"


@dataclass(frozen=True)
class Trial:
    controller: str
    rms: float          # worst-axis RMS error [rad]
    peak_torque: float  # [N*m]
    needed: float       # peak torque of the move itself [N*m] (the plant's own effort, unloaded run)
    end_error: float    # worst axis |theta - target| at the end [rad]
    watchdog_s: float   # graph time with the watchdog tripped [s]
    stops: int          # SIGSTOPs injected

    @property
    def failures(self) -> list[str]:
        out = []
        if self.rms > DIVERGED_RMS:
            out.append(f"diverged (RMS {self.rms:.3g} rad)")
        if self.peak_torque > self.needed + NEEDED_MARGIN:
            out.append(f"peak {self.peak_torque:.3g} N*m > needed {self.needed:.3g} + {NEEDED_MARGIN:g}")
        if self.end_error > END_TOLERANCE:
            out.append(f"ends {self.end_error:.3g} rad from the target")
        return out


def paper_realtime(controller: str) -> scenarios.Scenario:
    """The paper's reference (both joints 0 -> 10 deg in 3 s, bits 7), in realtime, for ``controller``."""
    return dataclasses.replace(scenarios.get("paper-ctc-bits7"), name=f"load-{controller}", controller=controller,
                               mode="realtime")


def run_trial(controller: str, run_dir: Path, rng: np.random.Generator, stops: int = 3,
              hog: bool = True) -> Trial:
    scenario = paper_realtime(controller)
    node = registry.node_name(controller)
    # Stop windows inside the move (0.3 .. 2.7 s), each 50-300 ms.
    windows = [(a, a + n) for a, n in zip(np.sort(rng.uniform(0.3, 2.7, stops)), rng.uniform(0.05, 0.3, stops))]
    stopped = {"pid": None}

    def during(graph: Graph, t: float) -> None:
        proc = graph.nodes.get(node)
        if proc is None or not proc.alive():
            return
        inside = any(a <= t < b for a, b in windows)
        if inside and stopped["pid"] is None:
            os.kill(proc.proc.pid, signal.SIGSTOP)
            stopped["pid"] = proc.proc.pid
        elif not inside and stopped["pid"] is not None:
            os.kill(stopped["pid"], signal.SIGCONT)
            stopped["pid"] = None

    hog_proc = subprocess.Popen([sys.executable, "-c", HOG]) if hog else None
    try:
        result = run_scenario(scenario, run_dir, during=during)
    finally:
        if stopped["pid"] is not None:
            try:
                os.kill(stopped["pid"], signal.SIGCONT)
            except ProcessLookupError:
                pass
        if hog_proc is not None:
            hog_proc.kill()
            hog_proc.wait(timeout=5)
    return judge(controller, scenario, read_run(result.bag), stops)


def judge(controller: str, scenario: scenarios.Scenario, run, stops: int) -> Trial:
    js, des, act = run.joint_states, run.desired, run.actuator_state
    # The reference the controller sampled, by stamp (controller/desired), against the measured angles.
    common, i, j = np.intersect1d(js.stamp_ns, des.stamp_ns, return_indices=True)
    err = js.position[i] - des.position[j]
    rms = float(np.sqrt(np.nanmean(err ** 2, axis=0)).max()) if common.size else float("inf")
    final = np.array(scenario.trajectory[-1].position)
    tripped = float(np.count_nonzero(act.watchdog_tripped) * 1e-3) if len(act.stamp_ns) else 0.0
    return Trial(controller, rms, float(np.nanmax(np.abs(js.effort))), move_torque(scenario),
                 float(np.abs(js.position[-1] - final).max()), tripped, stops)


def move_torque(scenario: scenarios.Scenario) -> float:
    """The peak torque of the move itself: CTC (inverse dynamics of the reference) in the no-ROS run."""
    traj = CubicTrajectory([w.time for w in scenario.trajectory], [w.position for w in scenario.trajectory],
                           [w.velocity for w in scenario.trajectory])
    r = simulate(registry.make_controller("ctc", ActuatorParams(), 1e-3), traj, scenario.bits, scenario.duration)
    return float(np.abs(r.u[:-1]).max())
