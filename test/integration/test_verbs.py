"""The shell verbs against a running graph, each as a separate ``dvsa`` process, as a user types them.

The graph is started by hand for the module (plant, clutch_manager, lqr_controller in realtime:
no recorder or orchestrator beside them, which would only cost CPU here). Verbs that do not depend
on each other run side by side (each waits mostly for discovery). Bad arguments, which need no
graph, are tested in-process (test/unit/test_verbs.py).
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import pytest

from conftest import DOMAIN_ID
from dvsa_common.config import default_parameter_file

DVSA = [sys.executable, "-m", "dvsa_bringup"]
WAIT = "60"  # --timeout of the verbs that must find the graph (bounded; the first ones wait for it to start)
# Another domain with nothing on it: only verbs that read, or ask what every graph refuses, go there.
EMPTY_DOMAIN = next(d for d in (64, 63, 62, 61) if d != DOMAIN_ID)


def start(*args: str, domain: int = DOMAIN_ID) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    return subprocess.Popen([*DVSA, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, env=env)


def finish(proc: subprocess.Popen, timeout: float = 90.0) -> subprocess.CompletedProcess:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate(timeout=10)
        raise AssertionError(f"{proc.args} hung: {out[-2000:]}{err[-2000:]}") from None
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def dvsa(*commands: tuple[str, ...]) -> list[subprocess.CompletedProcess]:
    """Run ``commands`` side by side; their results in order."""
    return [finish(p) for p in [start(*c) for c in commands]]


def ok(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 0, f"{result.args}: {result.returncode}\n{result.stdout}\n{result.stderr}"
    return result.stdout


@pytest.fixture(scope="module")
def graph(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """plant, clutch_manager and lqr_controller, as a user starts them by hand, until the module ends.

    Yields a work folder; the first verbs wait (--timeout) for the graph to come up."""
    root = tmp_path_factory.mktemp("verbs")
    procs = []
    for exe in ("plant", "clutch_manager", "lqr_controller"):
        with open(root / f"{exe}.log", "w") as log:
            procs.append(subprocess.Popen(
                [str(Path(sys.executable).parent / exe), "--ros-args", "--params-file", str(default_parameter_file())],
                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True))
    try:
        yield root
    finally:
        for proc in reversed(procs):
            proc.send_signal(signal.SIGINT)  # Ctrl-C
        for proc in procs:
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)


def test_changes_show_in_the_state(graph: Path) -> None:
    bits, clamp, ref = dvsa(("stiffness", "set", "3", "--timeout", WAIT), ("clamp", "load", "--timeout", WAIT),
                            ("reference", "--to", "3", "-2", "--over", "0.3", "--timeout", WAIT))
    assert "/dvsa/clutch_manager/set_stiffness: bits 3 (K_eq 21.48 N*m/rad)" in ok(bits)
    assert "/dvsa/plant/clamp: clamped: load" in ok(clamp)
    assert "reference sent to /dvsa/lqr_controller: motor 3.000 deg, load -2.000 deg in 0.3 s" in ok(ref)
    shown = ok(dvsa(("state", "--timeout", WAIT))[0])
    assert "bits 3 (011, K_eq 21.48 N*m/rad)" in shown and "clamped: load" in shown, shown
    # The desired values are the reference's end, whatever the tracking (the move ended before this state).
    motor, load = (re.search(rf"^{j} +(-?\d+\.\d+) +(-?\d+\.\d+) +(-?\d+\.\d+) T_\w+ +(-?\d+\.\d+)$", shown, re.M)
                   for j in ("motor", "load"))
    assert motor and load, shown
    assert (float(motor[4]), float(load[4])) == (3.0, -2.0), shown

    trajectory = graph / "back.yaml"
    trajectory.write_text("joint_names: [load, motor]\npoints:\n  - positions: [0.0, 0.0]\n"
                          "    time_from_start: {sec: 0, nanosec: 300000000}\n")
    release, switch, reset, back = dvsa(
        ("release", "--timeout", WAIT), ("stiffness", "schedule", "5@1.0", "--relative", "--timeout", WAIT),
        ("reset", "--to", "1", "1", "--timeout", WAIT), ("reference", str(trajectory), "--timeout", WAIT))
    assert "/dvsa/plant/clamp: clamped: none" in ok(release)
    assert re.search(r"scheduled 5 at \d+\.\d+ s \(graph time now", ok(switch)), switch.stdout
    assert "/dvsa/plant/reset: reset to position [0.01745" in ok(reset)
    assert "reference sent to /dvsa/lqr_controller: load 0.000 deg, motor 0.000 deg in 0.3 s" in ok(back)
    rows = ok(dvsa(("state", "--follow", "--count", "3", "--rate", "5", "--timeout", WAIT))[0]).splitlines()
    assert rows[0].startswith("graph time") and len(rows) == 5, rows
    # bits 5 is in force (the switch was due 1 s after it was asked), no joint clamped, desired back at 0.
    assert all(row.split()[2] == "5" and "clamped" not in row for row in rows[2:]), rows
    assert float(rows[-1].split()[4]) == float(rows[-1].split()[6]) == 0.0, rows


def test_a_refused_request_prints_the_nodes_reason_and_exits_1(graph: Path) -> None:
    refused = {
        ("stiffness", "set", "9"):
            "/dvsa/clutch_manager/set_stiffness: bits must be in 0..7 (3 springs), got 9; bits stay",
        ("stiffness", "schedule", "3@0.5", "7@0.2", "--relative"):
            "/dvsa/clutch_manager/schedule_stiffness: times must be strictly increasing",
        ("clamp", "elbow"): "/dvsa/plant/clamp: unknown joint 'elbow': expected one of motor, load, none",
        ("reset", "--to", "nan", "0"): "/dvsa/plant/reset: position must be finite",
    }
    for (command, reason), result in zip(refused.items(), dvsa(*[(*c, "--timeout", WAIT) for c in refused])):
        assert result.returncode == 1, (command, result.stdout, result.stderr)
        label = " ".join(command[:2] if command[0] == "stiffness" else command[:1])
        assert result.stderr.startswith(f"dvsa {label}: refused: {reason}"), (command, result.stderr)


def test_diagnostics_and_a_recording_with_its_info(graph: Path) -> None:
    bag = graph / "recorded" / "bag"
    diagnostics, record = dvsa(("diagnostics", "--timeout", WAIT),
                               ("record", "--output", str(bag), "--duration", "2", "--compression", "zstd_fast",
                                "--timeout", WAIT))
    shown = ok(diagnostics)
    assert re.search(r"^/dvsa/plant: (OK|WARN) ", shown, re.M) and re.search(r"^  commands_sent +\d+$", shown, re.M)
    assert "/dvsa/lqr_controller: OK (tracking)" in shown, shown
    assert f"recording to {bag} (mcap, compression zstd_fast); 2 s" in ok(record)
    assert "Topic information:" in record.stdout
    info = ok(dvsa(("bag", "info", str(bag)))[0])
    assert "Storage id:        mcap" in info and "Closed:" not in info, info
    counts = dict(re.findall(r"Topic: (\S+) +\| Type: \S+ \| Count: (\d+)", info))
    # 2 s of a 1 kHz graph (a loaded host skips steps: 831 seen here), diagnostics at 1 Hz.
    assert int(counts["/dvsa/joint_states"]) > 200 and int(counts["/dvsa/actuator_state"]) > 200, info
    assert int(counts["/dvsa/torque_command"]) > 0 and int(counts["/diagnostics"]) >= 1, info
    duration = float(re.search(r"Duration: +(\d+\.\d+)s", info)[1])
    assert 1.5 < duration < 3.0, info


def test_no_graph_on_the_domain_is_a_clear_error_within_the_wait() -> None:
    began = time.monotonic()
    procs = [start(*c, "--timeout", "2", domain=EMPTY_DOMAIN) for c in (("state",), ("stiffness", "set", "9"))]
    state, stiffness = (finish(p, timeout=60.0) for p in procs)
    elapsed = time.monotonic() - began
    for result, what in ((state, "topics /dvsa/joint_states and /dvsa/actuator_state (the plant)"),
                         (stiffness, "service /dvsa/clutch_manager/set_stiffness")):
        assert result.returncode == 3, (result.stdout, result.stderr)
        assert f"no graph on ROS_DOMAIN_ID {EMPTY_DOMAIN} (discovery LOCALHOST): {what} not seen within 2 s" \
            in result.stderr, result.stderr
    assert elapsed < 45.0, elapsed  # 2 s of waiting plus the start of two processes on a loaded host
