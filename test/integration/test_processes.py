"""The installed executables, started as a user would, and the colcon build of src/."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import spin_until
from dvsa_interfaces.msg import ActuatorState
from dvsa_interfaces.srv import SetStiffness
from rclpy.node import Node
from sensor_msgs.msg import JointState

from dvsa_common import names, qos
from dvsa_common.config import default_parameter_file
from dvsa_common.rosutil import make_executor

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
WAIT = 30.0


def start(exe: str, *ros_args: str) -> subprocess.Popen:
    cmd = [str(BIN / exe), "--ros-args", "--params-file", str(default_parameter_file()), *ros_args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> tuple[int, str]:
    """SIGINT like Ctrl-C, then SIGKILL if it does not end in ``timeout``; returns (code, output)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate(timeout=5)
    return proc.returncode, out


def test_plant_and_clutch_manager_executables_serve_a_subscriber(ros_context):
    plant = start("plant")
    manager = start("clutch_manager")
    node = Node("probe", namespace=names.NAMESPACE, context=ros_context)
    executor = make_executor(ros_context)
    executor.add_node(node)
    joints: list[JointState] = []
    states: list[ActuatorState] = []
    node.create_subscription(JointState, names.JOINT_STATES, joints.append, qos.STREAM)
    node.create_subscription(ActuatorState, names.ACTUATOR_STATE, states.append, qos.STREAM)
    try:
        assert spin_until(executor, lambda: len(joints) >= 200, WAIT), "no joint_states from the plant process"
        assert joints[-1].name == ["motor", "load"]
        client = node.create_client(SetStiffness, names.SET_STIFFNESS)
        assert spin_until(executor, client.service_is_ready, WAIT), "set_stiffness not offered"
        future = client.call_async(SetStiffness.Request(bits=5))
        assert spin_until(executor, future.done, WAIT)
        assert future.result().success, future.result().message
        assert spin_until(executor, lambda: states and states[-1].bits == 5, WAIT)
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        codes = [stop(p) for p in (manager, plant)]
    for code, out in codes:
        assert code == 0, out[-2000:]


def test_a_plant_with_a_bad_parameter_exits_non_zero_and_says_why():
    proc = start("plant", "-p", "mode:=sideways")
    try:
        out, _ = proc.communicate(timeout=WAIT)
    finally:
        stop(proc)
    assert proc.returncode != 0
    assert "mode" in out and "realtime" in out


@pytest.mark.skipif(shutil.which("colcon", path=str(BIN)) is None, reason="colcon is not installed in the venv")
def test_colcon_build_installs_ros2_run_executables(tmp_path):
    # The ament_python packages must build the ROS way; dvsa_interfaces is already in the venv.
    ws = tmp_path / "ws"
    (ws / "src").mkdir(parents=True)
    for pkg in ("dvsa_common", "dvsa_sim", "dvsa_control", "dvsa_ident", "dvsa_bringup"):
        if (ROOT / "src" / pkg / "setup.py").exists():
            shutil.copytree(ROOT / "src" / pkg, ws / "src" / pkg,
                            ignore=shutil.ignore_patterns("*.egg-info", "__pycache__", "build"))
    env = dict(os.environ, PATH=f"{BIN}:{os.environ['PATH']}")
    result = subprocess.run([str(BIN / "colcon"), "build", "--base-paths", "src"], cwd=ws, env=env,
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    plant = ws / "install" / "dvsa_sim" / "lib" / "dvsa_sim" / "plant"
    assert plant.is_file() and os.access(plant, os.X_OK)
    assert (ws / "install" / "dvsa_sim" / "lib" / "dvsa_sim" / "clutch_manager").is_file()
    # It starts: the colcon-installed plant publishes until Ctrl-C and exits cleanly.
    site = next((ws / "install" / "dvsa_sim" / "lib").glob("python3*/site-packages"))
    env["PYTHONPATH"] = str(site)
    proc = subprocess.Popen([str(BIN / "python"), str(plant), "--ros-args", "-p", "mode:=realtime"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                            start_new_session=True)
    time.sleep(2.0)
    assert proc.poll() is None, proc.stdout.read()
    code, out = stop(proc)
    assert code == 0 and "realtime plant" in out, out[-2000:]
