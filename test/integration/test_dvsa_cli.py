"""The ``dvsa`` command as a user runs it: scenario, paper, analyze and their bad input."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from dvsa_control import registry

from dvsa_bringup.bag import read_run

DVSA = [sys.executable, "-m", "dvsa_bringup"]
WALL = 240  # s: a bound for a whole short run on a loaded 2-core host


def dvsa(*args: str, cwd: Path, timeout: float = WALL) -> subprocess.CompletedProcess:
    return subprocess.run([*DVSA, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ), stdin=subprocess.DEVNULL)


def leftover_processes(marker: str) -> list[str]:
    """Processes whose command line mentions ``marker`` (our tmp folder): there must be none."""
    out = subprocess.run(["pgrep", "-af", marker], capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if "pgrep" not in line]


def only_run(runs: Path) -> Path:
    found = [p for p in runs.iterdir() if p.is_dir()]
    assert len(found) == 1, found
    return found[0]


def check_smoke_run(run_dir: Path) -> None:
    """What a ``dvsa scenario smoke`` run folder holds: every lockstep step once, tracking, figures."""
    run = read_run(run_dir / "bag")
    assert not run.truncated
    # Lockstep, 0.6 s at 1 kHz: every stamp 0..600 ms is in the bag exactly once after de-duplication.
    steps = np.round(run.joint_states.stamp_ns / 1e6).astype(int)
    assert steps[0] == 0 and steps[-1] >= 600 and np.all(np.diff(steps) == 1)
    # The controller answered every state but the last one recorded before it stopped.
    assert len(run.torque_command) >= 600
    # A 2 deg cubic in 0.5 s: LQR (integral servo) keeps both joints within 0.1 deg RMS of it.
    summary = (run_dir / "metrics.json").read_text()
    import json

    tracking = json.loads(summary)["tracking"]
    for axis in ("motor", "load"):
        assert tracking[axis]["rms_error_deg"] < 0.1, tracking
    assert any(run_dir.glob("*.png")), "figures missing"


def test_scenario_records_every_step_tracks_and_leaves_nothing_running(tmp_path):
    result = dvsa("--runs", str(tmp_path / "runs"), "scenario", "smoke", cwd=tmp_path)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    check_smoke_run(only_run(tmp_path / "runs"))
    assert leftover_processes(str(tmp_path)) == []


def test_unknown_scenario_lists_the_valid_ones(tmp_path):
    result = dvsa("--runs", str(tmp_path / "runs"), "scenario", "no-such", cwd=tmp_path, timeout=60)
    assert result.returncode == 2
    assert "unknown scenario 'no-such'" in result.stderr and "paper-lqr-bits7" in result.stderr


def test_malformed_scenario_file_names_the_key_and_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenarios:\n  x:\n    controller: pid\n    stiffness: {bits: 7}\n    duration: 1\n"
                   "    trajectory: [{time: 0, motor_deg: 0, load_deg: 0}, {time: 1, motor_deg: 1, load_deg: 1}]\n")
    result = dvsa("--runs", str(tmp_path / "runs"), "scenario", "x", "--scenarios", str(bad), cwd=tmp_path, timeout=60)
    assert result.returncode == 2
    assert "'controller' (line 3)" in result.stderr and f"registered: {', '.join(registry.names())}" in result.stderr


def test_analyze_refuses_a_path_that_is_not_a_bag(tmp_path):
    (tmp_path / "notabag").mkdir()
    result = dvsa("analyze", str(tmp_path / "notabag"), cwd=tmp_path, timeout=60)
    assert result.returncode != 0 and "bag" in result.stderr.lower()


def test_unwritable_output_folder_is_an_error(tmp_path):
    if os.geteuid() == 0:
        target = "/proc/dvsa-runs"  # not creatable even for root
    else:
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        target = str(ro / "runs")
    result = dvsa("--runs", target, "scenario", "smoke", cwd=tmp_path, timeout=60)
    assert result.returncode == 2 and "output folder" in result.stderr


@pytest.mark.slow
def test_paper_with_a_short_configuration_writes_every_table_and_figure(tmp_path):
    result = dvsa("--runs", str(tmp_path / "runs"), "paper", "--only", "paper-lqr-bits7", "paper-ctc-bits7",
                  "--bits", "7", "--record-duration", "1.0", cwd=tmp_path, timeout=2 * WALL)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    run_dir = only_run(tmp_path / "runs")
    report = (run_dir / "report.md").read_text()
    for heading in ("Table 2", "Table 3", "Table 4", "Tracking", "Figures", "What differs"):
        assert heading in report, heading
    assert (run_dir / "identified_params.yaml").is_file()
    for name in ("paper-lqr-bits7", "paper-ctc-bits7"):
        assert list((run_dir / name).glob("*.png")), f"no figures for {name}"
        assert f"]({name}/" in report
    assert leftover_processes(str(tmp_path)) == []


def test_up_runs_until_sigint_then_stops_every_node_with_the_bag_closed(tmp_path, ros_context):
    import signal
    import time

    from rclpy.node import Node
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    runs = tmp_path / "runs"
    # --compression must reach the recorder: its bag says which it wrote.
    proc = subprocess.Popen([*DVSA, "--runs", str(runs), "up", "--controller", "ctc", "--compression", "zstd_fast"],
                            cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = []
        deadline = time.monotonic() + WALL
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if "graph up" in line or not line:
                break
        assert any("graph up" in line for line in lines), "".join(lines)
        # A user's mistake while it runs: a reference for an unknown joint. Its WARN must reach this console.
        user = Node("user", namespace="/dvsa", context=ros_context)
        pub = user.create_publisher(JointTrajectory, "reference", 10)
        bad = JointTrajectory(joint_names=["motor", "elbow"], points=[JointTrajectoryPoint(positions=[0.1, 0.1])])
        deadline = time.monotonic() + 20.0
        while pub.get_subscription_count() < 2 and time.monotonic() < deadline:  # the recorder and the controller
            time.sleep(0.05)
        pub.publish(bad)
        time.sleep(2.0)  # two seconds of realtime at 1 kHz
        user.destroy_node()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
    assert proc.returncode == 0, "".join(lines) + out
    assert "bag closed" in out
    assert "[ctc_controller] WARN: reference refused" in out, out
    run = read_run(only_run(runs) / "bag")
    assert not run.truncated and len(run.joint_states) > 1000 and len(run.torque_command) > 1000
    assert run.custom_data["dvsa.recorder.compression"] == "zstd_fast"
    assert leftover_processes(str(tmp_path)) == []


def test_a_node_that_fails_to_start_is_named_and_nothing_is_left_running(tmp_path):
    bad = tmp_path / "bad_params.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    dt: -1.0\n")
    result = dvsa("--runs", str(tmp_path / "runs"), "up", "--params-file", str(bad), cwd=tmp_path, timeout=WALL)
    assert result.returncode == 1
    assert "exited with code 1" in result.stderr and "dt" in result.stderr
    assert leftover_processes(str(tmp_path)) == []


@pytest.mark.parametrize("args, message", [
    (("scenario", "smoke", "--external", "planet"),
     "--external 'planet' is not a node dvsa starts; valid: plant, clutch_manager, recorder, "
     + ", ".join(registry.node_name(k) for k in registry.names())),
    (("scenario", "smoke", "--external", "recorder"), "--external recorder is for `dvsa up` only"),
    (("scenario", "smoke", "--compose", "nodes"), "--compose nodes is for realtime runs"),
    (("paper", "--compose", "nodes"), "--compose nodes is for realtime runs"),
    (("up", "--controller", "lqr", "--external", "ctc_controller"),
     "--external ctc_controller but this run's controller is lqr"),
    (("up", "--external", "recorder", "--compression", "zstd_fast"),
     "--compression sets the recorder dvsa starts; with --external recorder start that recorder with "
     "-p compression:=zstd_fast"),
])
def test_bad_external_nodes_are_refused_before_anything_starts(tmp_path, args, message):
    result = dvsa("--runs", str(tmp_path / "runs"), *args, cwd=tmp_path, timeout=60)
    assert result.returncode == 2 and message in result.stderr, result.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


# -- --profile ------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", [["scenario", "smoke"], ["up"], ["paper", "--bits", "7"]])
def test_an_unknown_profile_is_refused_with_the_known_ones(tmp_path, command):
    result = dvsa("--runs", str(tmp_path / "runs"), *command, "--profile", "no-such", cwd=tmp_path, timeout=60)
    assert result.returncode == 2, result.stderr
    assert "unknown profile 'no-such'" in result.stderr and "realistic" in result.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_scenario_with_the_realistic_profile_runs_the_non_ideal_plant(tmp_path):
    result = dvsa("--runs", str(tmp_path / "runs"), "scenario", "smoke", "--profile", "realistic", cwd=tmp_path)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    run_dir = only_run(tmp_path / "runs")
    assert "profile realistic" in result.stdout
    run = read_run(run_dir / "bag")
    # The profile took effect: the plant runs the non-ideal effects and the controller is designed for
    # the drive's delay; the LQR still follows the 2 deg move (0.09 deg RMS measured; below the move's size).
    import json

    plant_log = (run_dir / "logs" / "plant.log").read_text()
    assert "non-ideal: PlantEffects(coulomb_friction=(0.2, 0.1), gear_efficiency=0.95" in plant_log
    tracking = json.loads((run_dir / "metrics.json").read_text())["tracking"]
    assert tracking["motor"]["rms_error_deg"] < 2.0, tracking
    assert len(run.joint_states) >= 600
    assert leftover_processes(str(tmp_path)) == []
