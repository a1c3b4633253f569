"""``dvsa study --verify K``: K of the study's runs replayed through the ROS graph in lockstep.

Each replay is one scenario on the real processes (:func:`dvsa_bringup.runner.run_scenario`:
plant, clutch manager, recorder and the controller's node). A ROS parameter file written for
the sample, loaded after config/dvsa.yaml as ``--params-file`` is, gives the plant the sample's
truth and sensors (``/**/plant``: ActuatorParams, ``encoder_counts``, ``angle_noise`` and the
sample's ``noise_seed``, whose stream is the one the study drew) and the controller its
mismatched model (``/**/<kind>_controller``: the sample's estimate); the controller's study
options are its node parameters. The reference is the one the study runs (from rest at 0), the
stiffness plan the scenario's.

The recorded ``joint_states`` are compared, every message at its stamp, with the sample replayed
alone from its seed (:func:`runs.trace`, the batched or the scalar path, as in the table): the
largest difference of the angles [rad] against :data:`TARGET`, the velocities' [rad/s] beside it.

Which runs: for each controller in turn, its stable runs in an order drawn from the study's seed.
A linearly unstable run (spectral radius >= 1) is left out on purpose: it grows any rounding
difference by |z|^k, so graph and batch part ways for a reason that is neither's fault.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Callable

import numpy as np
import yaml
from dvsa_control import registry

from .. import scenarios
from . import sampling
from .runs import inputs, trace, trajectory
from .spec import MODEL_PARAMETERS, SENSOR_PARAMETERS, Study, StudyError

TARGET = 1e-6
"""[rad] Largest angle difference between the graph's joint_states and the study's run."""


def unsupported(study: Study) -> list[str]:
    """Why the graph cannot replay this study's runs, one reason per input (empty: it can).

    Model ratios become the controller node's ActuatorParams, the sensor inputs the plant node's
    ``encoder_counts``, ``angle_noise`` and ``noise_seed``; anything else has no node parameter
    that --verify sets (today spec.py accepts nothing else).
    """
    return [f"{name}: no node parameter replays it (--verify sets the controller's model "
            f"{', '.join(MODEL_PARAMETERS)} and the plant's {', '.join(SENSOR_PARAMETERS)})"
            for name in study.parameters if name not in MODEL_PARAMETERS and name not in SENSOR_PARAMETERS]


def check(study: Study, count: int) -> None:
    """Refuse ``--verify count`` before any work when it cannot be done."""
    if count < 0:
        raise StudyError(f"--verify must be >= 0 (runs replayed on the ROS graph), got {count}")
    reasons = unsupported(study)
    if count and reasons:
        raise StudyError("--verify: this study's inputs cannot all be expressed on the ROS graph: "
                         + "; ".join(reasons) + ". Run it without --verify.")


def pick(study: Study, df, count: int) -> list[tuple[int, int]]:
    """``count`` (controller index, sample) pairs: the controllers in turn, each its stable runs
    in an order drawn from the study's seed (the same pairs every time)."""
    order = {}
    g = np.random.default_rng([study.seed, 0x76657269])  # "veri": a stream of its own
    for ci, c in enumerate(study.controllers):
        part = df[df["controller"] == c.name]
        order[ci] = list(g.permutation(part.loc[part["stable"].astype(bool), "sample"].to_numpy(int)))
    out: list[tuple[int, int]] = []
    ci = 0
    while len(out) < count and any(order.values()):
        if order[ci]:
            out.append((ci, int(order[ci].pop(0))))
        ci = (ci + 1) % len(study.controllers)
    return out


def scenario(study: Study, controller: int, index: int):
    """The lockstep scenario of one sample: the study's reference and plan, its controller and options."""
    spec = study.controllers[controller]
    traj = trajectory(study)
    waypoints = tuple(scenarios.Waypoint(float(t), tuple(map(float, p)), tuple(map(float, v)))
                      for t, p, v in zip(traj.times, traj.positions, traj.velocities))
    return scenarios.Scenario(f"verify-{spec.name}-{index}", spec.kind, "lockstep", study.scenario.duration,
                              study.scenario.bits, study.scenario.schedule, waypoints,
                              extra_parameters=_ros_values(spec.options))


def _ros_values(options: dict) -> dict:
    """Controller options as node parameter values (numbers and lists of numbers as floats)."""
    def one(v):
        if isinstance(v, bool) or isinstance(v, str):
            return v
        if isinstance(v, (list, tuple, np.ndarray)):
            return [float(x) for x in np.asarray(v, float).reshape(-1)]
        return float(v) if isinstance(v, (int, float)) else v
    return {k: one(v) for k, v in options.items()}


def parameter_file(study: Study, controller: int, index: int, path: Path) -> Path:
    """The sample's ROS parameter file: the plant's truth and sensors, the controller's model."""
    inp = inputs(study, controller, index, index + 1)
    plant = {k: float(v) for k, v in dataclasses.asdict(inp.truth[0]).items()}
    plant["encoder_counts"] = int(inp.counts[0])
    plant["angle_noise"] = float(inp.vals.get("angle_noise", np.zeros(1))[0])
    plant["noise_seed"] = sampling.noise_seed(study, index)
    model = {k: float(v) for k, v in dataclasses.asdict(inp.est[0]).items()}
    node = registry.node_name(study.controllers[controller].kind)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"# dvsa study --verify: sample {index} of {study.name} (controller "
                    f"{study.controllers[controller].name}); load after config/dvsa.yaml\n"
                    + yaml.safe_dump({"/**/plant": {"ros__parameters": plant},
                                      f"/**/{node}": {"ros__parameters": model}}, sort_keys=False))
    return path


def compare(study: Study, controller: int, index: int, joint_states) -> dict:
    """The graph's ``joint_states`` against the sample's run, every message at its stamp."""
    tr = trace(study, controller, index)
    n = tr.q.shape[0] - 1
    k = np.rint(joint_states.stamp_ns / (study.dt * 1e9)).astype(int)
    inside = (k >= 0) & (k <= n)
    k, pos, vel = k[inside], joint_states.position[inside], joint_states.velocity[inside]
    missing = n + 1 - np.unique(k).size
    angle = float(np.max(np.abs(pos - tr.measured[k]))) if k.size else math.inf
    rate = float(np.max(np.abs(vel - tr.q[k][:, 1::2]))) if k.size else math.inf
    spec = study.controllers[controller]
    ok = missing == 0 and angle <= TARGET
    return {"controller": spec.name, "kind": spec.kind, "sample": index, "path": tr.path,
            "stamps": int(np.unique(k).size), "missing_stamps": int(missing), "max_angle_diff_rad": angle,
            "max_velocity_diff_rad_s": rate, "ok": bool(ok)}


def run(study: Study, df, count: int, run_dir: Path, say: Callable[[str], None] = print) -> dict:
    """Replay ``count`` runs on the graph; the verdict for summary.json (``verify``)."""
    from ..bag import read_run
    from ..runner import run_scenario  # rclpy: only when replaying

    pairs = pick(study, df, count)
    results = []
    for j, (ci, index) in enumerate(pairs, start=1):
        name = study.controllers[ci].name
        folder = run_dir / "verify" / f"{name}-{index:06d}"
        params = parameter_file(study, ci, index, folder / "params.yaml")
        say(f"verify {j}/{len(pairs)}: {name} sample {index} on the ROS graph (lockstep) ...")
        bag = run_scenario(scenario(study, ci, index), folder, params_files=[params]).bag
        got = compare(study, ci, index, read_run(bag).joint_states)
        got["folder"] = str(folder.relative_to(run_dir))
        results.append(got)
        say(f"  max |angle graph - {got['path']}| = {got['max_angle_diff_rad']:.3g} rad, velocity "
            f"{got['max_velocity_diff_rad_s']:.3g} rad/s over {got['stamps']} stamps"
            + (f", {got['missing_stamps']} stamps missing" if got["missing_stamps"] else "")
            + (" (ok)" if got["ok"] else f" (FAILS: target <= {TARGET:g} rad)"))
    worst = max((r["max_angle_diff_rad"] for r in results), default=math.nan)
    out = {"requested": count, "replayed": len(results), "target_rad": TARGET, "max_angle_diff_rad": worst,
           "ok": bool(results) and all(r["ok"] for r in results), "runs": results}
    if len(results) < count:
        out["note"] = f"only {len(results)} stable runs to replay (unstable runs are not compared)"
    return out
