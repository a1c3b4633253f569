"""The recorder writes complete, decodable bags, and bags cut short still read back.

(a) in one process, 1 kHz for 3 s: every message published is in the bag (zero lost), also with
    zstd-compressed chunks, and the independent ``mcap`` + ``mcap_ros2`` reader decodes our own
    message types from the embedded definitions;
(b) the recorder as its own process, stopped by SIGINT mid-run: the bag is closed properly and
    holds every joint state published before the signal except at most IN_FLIGHT_BOUND in flight;
(c) the same, killed by SIGKILL: the bag reads back up to its last complete chunk, ``truncated``.

Every process and node started here is ended in ``finally``; every wait is bounded.
"""
from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
if importlib.util.find_spec("dvsa_bringup") is None:  # not pip-installed yet: use the source tree
    sys.path.insert(0, str(REPO / "src" / "dvsa_bringup"))

rclpy = pytest.importorskip("rclpy")
from dvsa_interfaces.msg import ActuatorState, ClutchState  # noqa: E402
from rclpy.experimental.events_executor import EventsExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from dvsa_bringup import bag  # noqa: E402
from dvsa_bringup.recorder_node import RecorderNode  # noqa: E402
from dvsa_common import qos  # noqa: E402

RATE = 1000.0          # joint states per second, as the plant publishes them
DT_NS = 1_000_000      # their stamps: k * 1 ms
# Joint states published before a SIGINT but not yet taken by the recorder when rclpy's context
# shuts down are lost. They are those in transit: delivery takes ~0.6 ms median here, and this
# host stalls up to 66 ms (notes/ros-on-pip.md), so 100 ms worth (100 messages) bounds them with
# margin; the hard limit is the subscription depth (1000).
IN_FLIGHT_BOUND = 100
FLUSH_PERIOD = 0.25    # s, the recorder's chunk period in (c): a SIGKILL loses at most this much


def domain_id(request: pytest.FixtureRequest) -> int:
    """A ROS_DOMAIN_ID of this test and process (150..229), so parallel runs never cross-talk."""
    return 150 + (zlib.crc32(request.node.nodeid.encode()) + os.getpid()) % 80


@pytest.fixture
def ros(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[rclpy.context.Context]:
    domain = domain_id(request)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        yield context
    finally:
        context.try_shutdown()


def subprocess_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO / "src" / "dvsa_bringup"), env.get("PYTHONPATH")) if p)
    return env


def joint_state(k: int, msg: JointState) -> JointState:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * DT_NS, 1_000_000_000)
    msg.position = [k * 1e-3, -k * 1e-3]
    msg.velocity = [1.0, -1.0]
    msg.effort = [0.5, 0.0]
    return msg


class Publisher:
    """Joint states at 1 kHz on absolute deadlines (k-th at start + k ms), stamped k * 1 ms."""

    def __init__(self, context: rclpy.context.Context) -> None:
        self.node = rclpy.create_node("test_publisher", namespace="/dvsa", context=context)
        self.joints = self.node.create_publisher(JointState, "joint_states", qos.STREAM)
        self.actuator = self.node.create_publisher(ActuatorState, "actuator_state", qos.STREAM)
        self.clutch = self.node.create_publisher(ClutchState, "clutch_state", qos.LATCHED)
        self.sent = 0
        self.sent_actuator = 0

    def wait_for_recorder(self, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while self.joints.get_subscription_count() < 1 or self.actuator.get_subscription_count() < 1:
            assert time.monotonic() < deadline, f"the recorder did not subscribe within {timeout:g} s"
            time.sleep(0.01)

    def run(self, seconds: float, stop: threading.Event | None = None) -> None:
        msg, state = JointState(name=["motor", "load"]), ActuatorState()
        start = time.monotonic()
        for k in range(int(seconds * RATE)):
            if stop is not None and stop.is_set():
                break
            wait = start + k / RATE - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            self.joints.publish(joint_state(k, msg))
            self.sent = k + 1
            if k % 100 == 0:  # an actuator state every 100 ms; the bits change at 1 s
                state.header.stamp = msg.header.stamp
                state.bits = 2 if k < 1000 else 5
                state.k_eq = 7.16 * state.bits
                self.actuator.publish(state)
                self.sent_actuator += 1

    def close(self) -> None:
        self.node.destroy_node()


def assert_contiguous_from_zero(run: bag.Run) -> int:
    """The joint states in the bag are stamps 0, 1 ms, 2 ms, ... with none missing; their number."""
    stamps = run.joint_states.stamp_ns
    np.testing.assert_array_equal(stamps, np.arange(stamps.size, dtype=np.int64) * DT_NS)
    return int(stamps.size)


# zstd_small: the dearest compression (zstd level 19) must lose nothing at 1 kHz either.
@pytest.mark.parametrize("storage, compression", [("mcap", "none"), ("mcap", "zstd_small"), ("sqlite3", "none")])
def test_recorder_in_one_process_loses_nothing_at_1khz(ros: rclpy.context.Context, tmp_path: Path,
                                                       storage: str, compression: str) -> None:
    out = tmp_path / "bag"
    recorder = RecorderNode(context=ros, parameter_overrides=[Parameter("output", value=str(out)),
                                                              Parameter("storage", value=storage),
                                                              Parameter("compression", value=compression)])
    publisher = Publisher(ros)
    executor = EventsExecutor(context=ros)
    executor.add_node(recorder)
    executor.add_node(publisher.node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        publisher.wait_for_recorder()
        publisher.clutch.publish(ClutchState(bits=2, engaged=[False, True, False], k_eq=2 * 7.16))
        publisher.run(3.0)
        deadline = time.monotonic() + 10.0
        while recorder.counts()[bag.JOINT_STATES] < publisher.sent and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        stop.set()
        spinner.join(5.0)
        recorder.close()
        executor.shutdown(timeout_sec=1.0)
        recorder.destroy_node()
        publisher.close()
    assert not spinner.is_alive()
    assert publisher.sent == 3000

    run = bag.read_run(out)
    assert not run.truncated and run.storage == storage
    assert run.counts[bag.JOINT_STATES] == 3000, "every published joint state is in the bag"
    assert run.counts[bag.ACTUATOR_STATE] == publisher.sent_actuator == 30
    assert run.counts[bag.CLUTCH_STATE] == 1
    assert assert_contiguous_from_zero(run) == 3000
    np.testing.assert_allclose(run.joint_states.position[:, 0], np.arange(3000) * 1e-3)
    np.testing.assert_array_equal(run.actuator_state.bits, [2] * 10 + [5] * 20)
    assert recorder.written_counts() == recorder.counts(), "the writer wrote what the callbacks got"
    assert run.custom_data["dvsa.recorder.compression"] == compression
    print(f"\n1 kHz, one process, {storage} {compression}: max queue depth {recorder.max_queue_depth}")
    if storage != "mcap":
        return

    # The independent reader decodes our own type from the definition embedded in the MCAP.
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    mcap_file = next(out.glob("*.mcap"))
    with mcap_file.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [(schema.name, m) for schema, _, _, m in reader.iter_decoded_messages(topics=[bag.ACTUATOR_STATE])]
    assert len(decoded) == 30
    name, first = decoded[0]
    assert name == "dvsa_interfaces/msg/ActuatorState"
    assert (first.bits, first.k_eq) == (2, pytest.approx(2 * 7.16))
    assert decoded[-1][1].header.stamp.sec == 2 and decoded[-1][1].header.stamp.nanosec == 900_000_000


def start_recorder(out: Path, *extra: str) -> subprocess.Popen[str]:
    cmd = [sys.executable, "-m", "dvsa_bringup.recorder_node", "--ros-args", "-p", f"output:={out}", *extra]
    return subprocess.Popen(cmd, env=subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def end(proc: subprocess.Popen[str], timeout: float = 20.0) -> str:
    """Wait for ``proc`` (kill it if it overstays); its output."""
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate(timeout=5.0)
        pytest.fail(f"the recorder did not exit within {timeout:g} s:\n{out}")
    return out


def signal_mid_run(ros: rclpy.context.Context, out: Path, sig: signal.Signals, *extra: str) -> tuple[int, int, str, int]:
    """Record from a subprocess, send ``sig`` 2 s into a 3 s run; (sent at signal, sent in all, output, rc)."""
    proc = start_recorder(out, *extra)
    publisher = Publisher(ros)
    stop = threading.Event()
    try:
        publisher.wait_for_recorder()
        worker = threading.Thread(target=publisher.run, args=(3.0, stop), daemon=True)
        worker.start()
        deadline = time.monotonic() + 10.0
        while publisher.sent < 2000 and time.monotonic() < deadline:
            time.sleep(0.001)
        at_signal = publisher.sent
        proc.send_signal(sig)
        worker.join(10.0)
        output = end(proc)
        return at_signal, publisher.sent, output, proc.returncode
    finally:
        stop.set()
        if proc.poll() is None:
            proc.kill()
            proc.wait(5.0)
        publisher.close()


def test_sigint_closes_a_complete_bag_holding_all_but_those_in_flight(ros: rclpy.context.Context,
                                                                      tmp_path: Path) -> None:
    out = tmp_path / "bag"
    at_signal, sent, output, rc = signal_mid_run(ros, out, signal.SIGINT)
    assert rc == 0, output
    assert "closed" in output, output
    run = bag.read_run(out)
    assert not run.truncated, run.truncation_reasons
    n = assert_contiguous_from_zero(run)
    print(f"\nSIGINT after {at_signal} joint states: {n} in the bag ({at_signal - n} in flight), {sent} sent")
    assert at_signal - IN_FLIGHT_BOUND <= n <= sent
    assert f"/dvsa/joint_states {n}" in output, "the recorder logs what it wrote"
    assert run.counts[bag.ACTUATOR_STATE] >= 20 - 1


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sigkill_leaves_a_truncated_bag_readable_up_to_the_last_chunk(ros: rclpy.context.Context,
                                                                      tmp_path: Path, storage: str) -> None:
    out = tmp_path / "bag"
    at_signal, _, output, rc = signal_mid_run(ros, out, signal.SIGKILL, "-p", f"flush_period:={FLUSH_PERIOD}",
                                              "-p", f"storage:={storage}")
    assert rc == -signal.SIGKILL
    assert not (out / "metadata.yaml").exists()
    run = bag.read_run(out)
    assert run.truncated
    assert run.truncation_reasons
    n = assert_contiguous_from_zero(run)
    lost = at_signal - n
    print(f"\nSIGKILL ({storage}) after {at_signal} joint states: {n} in the bag ({lost} lost)")
    # Lost: the open chunk (at most one flush period) plus what was in flight (see IN_FLIGHT_BOUND).
    assert lost <= FLUSH_PERIOD * RATE + IN_FLIGHT_BOUND
    assert run.counts[bag.ACTUATOR_STATE] >= n // 100


def test_recorder_refuses_an_existing_output(ros: rclpy.context.Context, tmp_path: Path) -> None:
    out = tmp_path / "bag"
    out.mkdir()
    proc = start_recorder(out)
    try:
        output = end(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5.0)
    assert proc.returncode == 1
    assert "exists already" in output and "never overwritten" in output
    assert list(out.iterdir()) == []


def test_default_output_is_a_fresh_run_folder_and_names_cannot_escape_it(tmp_path: Path) -> None:
    import datetime as dt

    from dvsa_bringup.errors import UnsafeNameError
    from dvsa_bringup.runs import resolve_output

    now = dt.datetime(2026, 1, 2, 3, 4, 5, tzinfo=dt.timezone.utc)
    first = resolve_output("", str(tmp_path / "runs"), "lqr", now)
    assert first == tmp_path / "runs" / "20260102T030405Z_lqr" / "bag"
    first.mkdir(parents=True)
    assert resolve_output("", str(tmp_path / "runs"), "lqr", now).parent.name == "20260102T030405Z_lqr-2"
    for bad in ("../up", "a/b", ".hidden", ""):
        with pytest.raises(UnsafeNameError, match="plain name"):
            resolve_output("", str(tmp_path / "runs"), bad, now)


def test_reference_is_recorded_whatever_durability_its_publisher_offers(ros: rclpy.context.Context,
                                                                        tmp_path: Path) -> None:
    """A default-QoS (volatile) reference and a latched one sent before the recorder started are
    both in the bag, each once: a latched message live reaches both of the recorder's
    subscriptions and is written once (the twins are paired)."""
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    def reference(position: float) -> JointTrajectory:
        point = JointTrajectoryPoint(positions=[position, position])
        point.time_from_start.sec = 1
        return JointTrajectory(joint_names=["motor", "load"], points=[point])

    user = rclpy.create_node("test_user", namespace="/dvsa", context=ros)
    latched = user.create_publisher(JointTrajectory, "reference", qos.LATCHED)
    volatile = user.create_publisher(JointTrajectory, "reference", 10)  # rclpy's default: reliable, volatile
    latched.publish(reference(0.1))  # before the recorder exists: only its latched subscription gets it
    out = tmp_path / "bag"
    recorder = RecorderNode(context=ros, parameter_overrides=[Parameter("output", value=str(out))])
    executor = EventsExecutor(context=ros)
    executor.add_node(recorder)
    executor.add_node(user)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + 20.0
        # The volatile publisher matches the recorder's volatile subscription only, the latched one both;
        # matched on both sides (a writer may see the reader before the reader sees the writer).
        subs = [s for s in recorder.subscriptions if s.topic_name == "/dvsa/reference"]
        while (volatile.get_subscription_count() < 1 or latched.get_subscription_count() < 2
               or [s.get_publisher_count() for s in subs] != [2, 1]):
            assert time.monotonic() < deadline, "the recorder's two reference subscriptions did not match"
            time.sleep(0.01)
        while recorder.counts()[bag.REFERENCE] < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        volatile.publish(reference(0.2))
        latched.publish(reference(0.3))  # at once (a burst: depth 1 lost 0.2); reaches both subscriptions, written once
        while recorder.counts()[bag.REFERENCE] < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.5)  # any wrongly kept twin would arrive within this (delivery takes ms)
    finally:
        stop.set()
        spinner.join(5.0)
        recorder.close()
        executor.shutdown(timeout_sec=1.0)
        recorder.destroy_node()
        user.destroy_node()
    run = bag.read_run(out)
    got = [r["points"][0]["positions"][0] for r in run.references]
    assert got == [pytest.approx(0.1), pytest.approx(0.2), pytest.approx(0.3)], got
    assert run.references[0]["points"][0]["time_from_start"] == pytest.approx(1.0)
