"""dvsa study --verify: a sampled run replayed on the ROS graph in lockstep equals the study's run."""
from __future__ import annotations

import json

from dvsa_bringup.study import verify
from dvsa_bringup.study.cli import main

# Mismatched model, white angle noise (no quantization: it would hide differences below a count),
# a clutch switch mid-move, the cubic from rest to the one waypoint: every input --verify maps.
STUDY = """\
name: verified
seed: 11
scenario:
  duration: 0.3
  stiffness: {bits: 2, schedule: [[0.15, 7]]}
  trajectory: [{time: 0.25, motor_deg: 2.0, load_deg: 1.0}]
controllers: [lqr]
parameters:
  K0: {dist: uniform, low: 0.9, high: 1.1}
  I_m: {dist: lognormal, median: 1.0, sigma: 0.2}
  B_L: {dist: uniform, low: 0.5, high: 1.5}
  angle_noise: {dist: uniform, low: 5.0e-5, high: 1.0e-4}
design: {type: montecarlo, samples: 4}
chunk_size: 4
"""


def test_a_replayed_run_on_the_graph_equals_the_batched_run(tmp_path, capfd):
    path = tmp_path / "verified.yaml"
    path.write_text(STUDY)
    code = main(["--runs", str(tmp_path / "runs"), str(path), "--workers", "0", "--no-progress", "--verify", "1"])
    out = capfd.readouterr()
    assert code == 0, out.out[-2000:] + out.err[-2000:]
    [run_dir] = (tmp_path / "runs").glob("*_study_verified")
    v = json.loads((run_dir / "summary.json").read_text())["verify"]
    [r] = v["runs"]
    assert v["replayed"] == 1 and r["path"] == "batch" and r["stamps"] == 301 and r["missing_stamps"] == 0
    # The target; the graph steps the same float operations, so rounding is all that may differ.
    assert v["max_angle_diff_rad"] <= verify.TARGET and v["ok"]
    assert "largest angle difference" in out.out and "## The ROS graph replays the runs" in (run_dir / "report.md").read_text()
