"""Reading bags and analysing runs, on synthetic bags written with rosbags (no ROS graph).

The synthetic run is the paper's case 5.2.2: 3 s, both joints on a 0 -> 10 deg cubic, bits 2 on
[0, 1) s, 5 on [1, 2) s, 7 on [2, 3] s, at 1 kHz. The response is the reference plus known
offsets, the torques known constants, the latencies known delays, so every metric has a closed form.
"""
from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import re
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

if importlib.util.find_spec("dvsa_bringup") is None:  # not pip-installed yet: use the source tree
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "src" / "dvsa_bringup"))

from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402

from dvsa_bringup import bag  # noqa: E402
from dvsa_bringup.analysis import analyze  # noqa: E402
from dvsa_bringup.bag.readers import SUFFIXES  # noqa: E402
from dvsa_bringup.bag.writer import INFINITE, BagWriter, ThreadedBagWriter  # noqa: E402
from dvsa_bringup.errors import NotABagError, RunFolderError, UnsafeNameError, WriterOptionError  # noqa: E402
from dvsa_bringup.runs import new_run_dir  # noqa: E402

T0_NS = 1_750_000_000_000_000_000          # wall-clock stamps, as in realtime mode
N = 3001                                   # 0..3 s at 1 kHz
DT_NS = 1_000_000
THETA = math.radians(10.0)
OFFSET = np.array([0.001, -0.002])         # response - reference [rad]
T_IN = 10.0                                # constant motor torque [N*m]
STATE_DELAY_NS, COMMAND_DELAY_NS = 200_000, 300_000   # arrival after stamp; command after state


def cubic(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.clip(t / 3.0, 0.0, 1.0)
    return THETA * (3 * s**2 - 2 * s**3), THETA * (6 * s - 6 * s**2) / 3.0, THETA * (6 - 12 * s) / 9.0


def bits_at(t: float) -> int:
    return 2 if t < 1.0 else 5 if t < 2.0 else 7


class Synth:
    """Serializes dvsa messages with the library's typestore."""

    def __init__(self) -> None:
        self.lib = bag.TypeLibrary.for_graph()
        self.ts = self.lib.typestore

    def _t(self, ns: int) -> Any:
        return self.ts.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def _h(self, ns: int) -> Any:
        return self.ts.types["std_msgs/msg/Header"](stamp=self._t(ns), frame_id="")

    def joint(self, ns: int, pos: Any, vel: Any, eff: Any) -> bytes:
        msg = self.ts.types["sensor_msgs/msg/JointState"](
            header=self._h(ns), name=["motor", "load"], position=np.asarray(pos, float),
            velocity=np.asarray(vel, float), effort=np.asarray(eff, float))
        return self.ts.serialize_cdr(msg, "sensor_msgs/msg/JointState")

    def actuator(self, ns: int, bits: int, step: int) -> bytes:
        msg = self.ts.types["dvsa_interfaces/msg/ActuatorState"](
            header=self._h(ns), bits=bits, k_eq=7.16 * bits, deflection=0.0, spring_torque=0.0,
            engage_deflection=np.zeros(3), motor_clamped=False, load_clamped=False, watchdog_tripped=False,
            step=step, late_steps=0, skipped_steps=0, rejected_commands=0)
        return self.ts.serialize_cdr(msg, "dvsa_interfaces/msg/ActuatorState")

    def reference(self, ns: int) -> bytes:
        ts = self.ts.types
        point = ts["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=np.array([THETA, THETA]), velocities=np.zeros(2), accelerations=np.zeros(2), effort=np.zeros(0),
            time_from_start=ts["builtin_interfaces/msg/Duration"](sec=3, nanosec=0))
        msg = ts["trajectory_msgs/msg/JointTrajectory"](header=self._h(ns), joint_names=["motor", "load"], points=[point])
        return self.ts.serialize_cdr(msg, "trajectory_msgs/msg/JointTrajectory")

    def identification(self, ns: int) -> bytes:
        msg = self.ts.types["dvsa_interfaces/msg/IdentificationResult"](
            header=self._h(ns), side="motor", bits=7, k_eq=50.12, method="log_decrement", initial_condition=0.1,
            damped_period=0.04, damped_frequency=25.0, natural_frequency=25.1, damping_ratio=0.03,
            log_decrement=0.19, cycles=10, inertia=0.005, damping=0.05, inertia_error=0.001,
            damping_error=float("nan"), success=True, message="ok",
            **{k: float("nan") for k in ("coulomb_friction", "coulomb_friction_error", "inertia_ci", "damping_ci",
                                         "coulomb_friction_ci")})
        return self.ts.serialize_cdr(msg, "dvsa_interfaces/msg/IdentificationResult")

    def clock(self, ns: int) -> bytes:
        return self.ts.serialize_cdr(self.ts.types["rosgraph_msgs/msg/Clock"](clock=self._t(ns)), "rosgraph_msgs/msg/Clock")

    def clutch(self, ns: int, bits: int) -> bytes:
        msg = self.ts.types["dvsa_interfaces/msg/ClutchState"](
            stamp=self._t(ns), bits=bits, engaged=np.array([bool(bits >> n & 1) for n in range(3)]),
            k_eq=7.16 * bits, schedule_stamps=[self._t(ns + 1_000_000_000)], schedule_bits=np.array([5], np.uint8))
        return self.ts.serialize_cdr(msg, "dvsa_interfaces/msg/ClutchState")


def synthetic_messages(synth: Synth) -> list[tuple[str, int, bytes]]:
    """(topic, log time, CDR) of the synthetic run, in arrival order."""
    out: list[tuple[str, int, bytes]] = [(bag.CLUTCH_STATE, T0_NS - 1_000_000, synth.clutch(T0_NS, 2)),
                                         (bag.REFERENCE, T0_NS - 500_000, synth.reference(0)),
                                         (bag.IDENTIFICATION, T0_NS - 400_000, synth.identification(T0_NS - 400_000)),
                                         (bag.CLOCK, T0_NS - 300_000, synth.clock(0))]
    t = np.arange(N) * 1e-3
    q, w, _ = cubic(t)
    for k in range(N):
        ns = T0_NS + k * DT_NS
        pos = q[k] + OFFSET
        t_ext = 35.0 if 0.5 <= t[k] < 0.6 else 0.0  # saturated for 100 ms
        out.append((bag.JOINT_STATES, ns + STATE_DELAY_NS, synth.joint(ns, pos, [w[k], w[k]], [T_IN, t_ext])))
        out.append((bag.ACTUATOR_STATE, ns + STATE_DELAY_NS, synth.actuator(ns, bits_at(t[k]), k)))
        if k == 1500:  # the plant republishes the waiting state (lockstep): same stamp, newer values
            out.append((bag.JOINT_STATES, ns + STATE_DELAY_NS + 10, synth.joint(ns, pos, [w[k], w[k]], [T_IN, t_ext])))
        out.append((bag.DESIRED, ns + STATE_DELAY_NS + COMMAND_DELAY_NS, synth.joint(ns, [q[k], q[k]], [w[k], w[k]], [0, 0])))
        out.append((bag.TORQUE_COMMAND, ns + STATE_DELAY_NS + COMMAND_DELAY_NS, synth.joint(ns, [], [], [T_IN, t_ext])))
    return out


TYPES = {bag.JOINT_STATES: "sensor_msgs/msg/JointState", bag.TORQUE_COMMAND: "sensor_msgs/msg/JointState",
         bag.DESIRED: "sensor_msgs/msg/JointState", bag.ACTUATOR_STATE: "dvsa_interfaces/msg/ActuatorState",
         bag.CLUTCH_STATE: "dvsa_interfaces/msg/ClutchState", bag.REFERENCE: "trajectory_msgs/msg/JointTrajectory",
         bag.IDENTIFICATION: "dvsa_interfaces/msg/IdentificationResult", bag.CLOCK: "rosgraph_msgs/msg/Clock"}


def write_bag(path: Path, storage: str = "mcap", flush_every: int = 0, snapshot_after: int = 0) -> bytes | None:
    """Write the synthetic run to ``path``; optionally flush (close a chunk / commit) every
    ``flush_every`` messages and return the storage file's bytes after flush ``snapshot_after``."""
    synth = Synth()
    writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3)
    writer.open()
    conns = {name: writer.add_connection(name, msgtype, msgdef=synth.lib.msgdef(msgtype), rihs01=synth.lib.rihs01(msgtype))
             for name, msgtype in TYPES.items()}
    snapshot, flushes = None, 0
    for i, (name, log_ns, data) in enumerate(synthetic_messages(synth), 1):
        writer.write(conns[name], log_ns, data)
        if flush_every and i % flush_every == 0:
            storage_ = writer.storage
            if storage == "mcap":
                storage_.close_chunk()
                storage_.bio.flush()
            else:
                storage_.conn.commit()
            flushes += 1
            if flushes == snapshot_after:
                snapshot = next(p for p in path.iterdir() if p.suffix in (".mcap", ".db3")).read_bytes()
    writer.close()
    return snapshot


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("run") / "bag"
    write_bag(path)
    return path


# -- reading ----------------------------------------------------------------------------------------
def test_read_run_gives_arrays_ordered_motor_load_and_deduplicated(synthetic_bag: Path) -> None:
    run = bag.read_run(synthetic_bag)
    assert not run.truncated and run.storage == "mcap"
    assert run.counts[bag.JOINT_STATES] == N + 1       # one republished state ...
    assert run.duplicates[bag.JOINT_STATES] == 1       # ... dropped, keeping the last copy
    assert len(run.joint_states) == N and run.t0_ns == T0_NS
    np.testing.assert_allclose(run.joint_states.t, np.arange(N) * 1e-3, atol=1e-12)
    assert run.joint_states.log_ns[1500] == T0_NS + 1500 * DT_NS + STATE_DELAY_NS + 10
    assert run.raw_joint_states[0].size == N + 1
    q, _, _ = cubic(np.arange(N) * 1e-3)
    np.testing.assert_allclose(run.joint_states.position, q[:, None] + OFFSET, atol=1e-15)
    assert np.isnan(run.torque_command.position).all() and (run.torque_command.effort[:, 0] == T_IN).all()
    assert [int(b) for b in np.unique(run.actuator_state.bits)] == [2, 5, 7]
    (clutch,) = run.clutch_state
    assert (clutch.bits, clutch.schedule) == (2, ((T0_NS + 1_000_000_000, 5),))
    (ref,) = run.references
    assert ref["joint_names"] == ["motor", "load"] and ref["points"][0]["time_from_start"] == 3.0
    (ident,) = run.identification
    assert (ident["side"], ident["cycles"], ident["success"]) == ("motor", 10, True) and math.isnan(ident["damping_error"])
    assert run.counts[bag.CLOCK] == 1  # counted, not decoded


def test_read_run_accepts_the_run_folder_and_the_storage_file(synthetic_bag: Path) -> None:
    assert bag.read_run(synthetic_bag.parent).counts == bag.read_run(next(synthetic_bag.glob("*.mcap"))).counts


@pytest.mark.parametrize("make", ["missing", "empty_dir", "text_file"])
def test_not_a_bag_says_what_was_expected(tmp_path: Path, make: str) -> None:
    path = tmp_path / "x"
    if make == "empty_dir":
        path.mkdir()
    elif make == "text_file":
        path.write_text("hello")
    with pytest.raises(NotABagError, match="expected a rosbag2 folder"):
        bag.read_run(path)


def test_mcap_cut_inside_a_chunk_reads_every_complete_chunk(tmp_path: Path) -> None:
    full = tmp_path / "full"
    # Flush every 1000 messages (~190 ms of this run); keep the file as it was after 4 flushes.
    after4 = write_bag(full, "mcap", flush_every=1000, snapshot_after=4)
    after5 = write_bag(tmp_path / "again", "mcap", flush_every=1000, snapshot_after=5)
    assert after4 is not None and after5 is not None and after5.startswith(after4)
    killed = tmp_path / "killed"
    killed.mkdir()
    # What SIGKILL leaves: 4 complete chunks and half of the fifth; no summary, footer, metadata.yaml.
    (killed / "killed.mcap").write_bytes(after5[: len(after4) + (len(after5) - len(after4)) // 2])
    run = bag.read_run(killed)
    assert run.truncated
    assert any("metadata.yaml missing" in r for r in run.truncation_reasons)
    assert sum(run.counts.values()) == 4000, "exactly the messages of the 4 complete chunks"
    assert run.counts[bag.CLOCK] == 1
    complete = bag.read_run(full)
    n = len(run.joint_states)
    np.testing.assert_array_equal(run.joint_states.stamp_ns, complete.joint_states.stamp_ns[:n])


def test_sqlite3_bag_without_metadata_reads_its_committed_rows(tmp_path: Path) -> None:
    snap = write_bag(tmp_path / "full", "sqlite3", flush_every=2000, snapshot_after=2)
    assert snap is not None
    killed = tmp_path / "killed"
    killed.mkdir()
    (killed / "killed.db3").write_bytes(snap)
    run = bag.read_run(killed)
    assert run.truncated and run.storage == "sqlite3"
    assert sum(run.counts.values()) == 4000


def test_embedded_definitions_keep_our_comments_and_rosidl_hashes() -> None:
    lib = bag.TypeLibrary.for_graph()
    text = lib.msgdef("dvsa_interfaces/msg/ActuatorState")
    assert text.startswith("# Internal state of the emulated actuator")
    assert "\nMSG: std_msgs/Header\n" in text and "\nMSG: builtin_interfaces/Time\n" in text
    share = next((d for d in bag.interface_msg_dirs() if (d / "ActuatorState.json").is_file()), None)
    if share is None:
        pytest.skip("no rosidl type description JSON installed to compare hashes with")
    for name in bag.OWN_MESSAGES:
        rosidl = json.loads((share / f"{name}.json").read_text())["type_hashes"][0]["hash_string"]
        assert lib.rihs01(f"dvsa_interfaces/msg/{name}") == rosidl


# -- writing ----------------------------------------------------------------------------------------
def storage_bytes(path: Path) -> bytes:
    return next(p for p in path.iterdir() if p.suffix in SUFFIXES).read_bytes()


@pytest.mark.parametrize("storage, compression", [("mcap", "none"), ("mcap", "zstd_fast"), ("sqlite3", "none")])
def test_a_bag_killed_after_a_flush_keeps_every_message_written_before_it(tmp_path: Path, storage: str,
                                                                          compression: str) -> None:
    synth = Synth()
    messages = synthetic_messages(synth)
    writer = BagWriter(tmp_path / "full", storage, compression)
    writer.open()
    conns = {name: writer.add_connection(name, msgtype, msgdef=synth.lib.msgdef(msgtype),
                                         rihs01=synth.lib.rihs01(msgtype)) for name, msgtype in TYPES.items()}
    for name, log_ns, data in messages[:4000]:
        writer.write(conns[name], log_ns, data)
    assert writer.flush() and not writer.flush(), "a flush with nothing new since the last one does nothing"
    for name, log_ns, data in messages[4000:5000]:  # written, not flushed: lost to a SIGKILL now
        writer.write(conns[name], log_ns, data)
    killed = tmp_path / "killed"
    killed.mkdir()
    (killed / ("killed" + {"mcap": ".mcap", "sqlite3": ".db3"}[storage])).write_bytes(storage_bytes(tmp_path / "full"))
    writer.close()
    run = bag.read_run(killed)
    assert run.truncated and run.storage == storage
    assert sum(run.counts.values()) == 4000, "exactly the messages before the flush"
    whole = bag.read_run(tmp_path / "full")
    assert not whole.truncated and sum(whole.counts.values()) == 5000
    np.testing.assert_array_equal(run.joint_states.stamp_ns, whole.joint_states.stamp_ns[:len(run.joint_states)])


def test_our_mcap_is_read_by_rosbags_and_by_the_mcap_library_alike(tmp_path: Path) -> None:
    synth = Synth()
    with BagWriter(tmp_path / "bag", "mcap") as writer:
        msgtype = TYPES[bag.ACTUATOR_STATE]
        conn = writer.add_connection(bag.ACTUATOR_STATE, msgtype, msgdef=synth.lib.msgdef(msgtype),
                                     rihs01=synth.lib.rihs01(msgtype))
        for k in range(10):
            writer.write(conn, T0_NS + k * DT_NS, synth.actuator(T0_NS + k * DT_NS, 5, k))
    from mcap.reader import make_reader

    with next((tmp_path / "bag").glob("*.mcap")).open("rb") as f:
        reader = make_reader(f)
        header, summary = reader.get_header(), reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == "ros2" and summary.statistics.message_count == 10
    assert "rosbag2" in metadata and "serialized_metadata" in metadata["rosbag2"]
    run = bag.read_run(tmp_path / "bag")
    assert not run.truncated and run.actuator_state.step.tolist() == list(range(10))
    assert "offered_qos_profiles" in dict(summary.channels[1].metadata)


def offered_qos() -> Any:
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability

    return Qos(QosHistory.KEEP_LAST, 10, QosReliability.RELIABLE, QosDurability.VOLATILE, INFINITE, INFINITE,
               QosLiveliness.AUTOMATIC, INFINITE, False)


def test_the_threaded_writer_is_a_context_manager_and_refuses_bad_options(tmp_path: Path) -> None:
    lib = bag.TypeLibrary.for_graph()
    topics = [(bag.JOINT_STATES, TYPES[bag.JOINT_STATES], offered_qos())]
    with pytest.raises(WriterOptionError, match="storage must be one of mcap, sqlite3"):
        ThreadedBagWriter(tmp_path / "a", topics, lib, storage="zip")
    with pytest.raises(WriterOptionError, match="flush_period must be > 0"):
        ThreadedBagWriter(tmp_path / "b", topics, lib, flush_period=0.0)
    with pytest.raises(WriterOptionError, match="compression must be one of none, zstd_fast, zstd_small, got 'lz4'"):
        ThreadedBagWriter(tmp_path / "d", topics, lib, compression="lz4")
    with pytest.raises(WriterOptionError, match="compression zstd_fast compresses MCAP chunks: storage sqlite3"):
        ThreadedBagWriter(tmp_path / "e", topics, lib, storage="sqlite3", compression="zstd_fast")
    assert not any((tmp_path / name).exists() for name in "abde")
    synth = Synth()
    with ThreadedBagWriter(tmp_path / "c", topics, lib, flush_period=0.01) as writer:
        for k in range(50):
            writer.put(0, T0_NS + k * DT_NS, synth.joint(T0_NS + k * DT_NS, [0, 0], [0, 0], [0, 0]))
    writer.put(0, T0_NS, b"late")  # after close: dropped and counted, never written
    assert (tmp_path / "c" / "metadata.yaml").is_file() and writer.written_counts() == {bag.JOINT_STATES: 50}
    assert writer.dropped == 1 and len(bag.read_run(tmp_path / "c").joint_states) == 50


def record(path: Path, messages: list[tuple[str, int, bytes]], compression: str) -> bag.Run:
    """``messages`` through the recorder's writer (a flush every 10 ms), read back."""
    index = {name: i for i, name in enumerate(TYPES)}
    topics = [(name, msgtype, offered_qos()) for name, msgtype in TYPES.items()]
    with ThreadedBagWriter(path, topics, bag.TypeLibrary.for_graph(), flush_period=0.01,
                           compression=compression) as writer:
        for name, log_ns, data in messages:
            writer.put(index[name], log_ns, data)
    return bag.read_run(path)


def as_data(value: Any) -> Any:
    """Dataclasses (and tuples of them) as dicts, which ``np.testing.assert_equal`` compares field by field."""
    if dataclasses.is_dataclass(value):
        return dataclasses.asdict(value)  # type: ignore[arg-type]
    return [as_data(v) for v in value] if isinstance(value, tuple) else value


def mcap_chunks(path: Path) -> list[Any]:
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with next(path.glob("*.mcap")).open("rb") as f:
        return [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]


@pytest.mark.parametrize("compression", ["zstd_fast", "zstd_small"])
def test_a_compressed_bag_holds_every_message_and_reads_back_equal(tmp_path: Path, compression: str) -> None:
    messages = synthetic_messages(Synth())[:4004]  # the latched ones, then ~0.8 s of the 1 kHz streams
    plain, packed = record(tmp_path / "none", messages, "none"), record(tmp_path / compression, messages, compression)
    assert {c.compression for c in mcap_chunks(tmp_path / compression)} == {"zstd"}
    assert {c.compression for c in mcap_chunks(tmp_path / "none")} == {""}
    assert not packed.truncated and packed.custom_data["dvsa.recorder.compression"] == compression
    assert packed.counts == plain.counts and sum(packed.counts.values()) == len(messages)
    for name in ("joint_states", "torque_command", "desired", "actuator_state", "clutch_state", "identification",
                 "references", "duplicates", "log_range", "topic_types", "raw_joint_states"):
        np.testing.assert_equal(as_data(getattr(packed, name)), as_data(getattr(plain, name)), err_msg=name)


def test_the_presets_compress_chunks_at_their_own_zstd_levels(tmp_path: Path) -> None:
    import zstandard
    from mcap.writer import zstandard as mcap_zstandard

    synth = Synth()
    sizes = {}
    for compression in ("none", "zstd_fast", "zstd_small"):
        with BagWriter(tmp_path / compression, "mcap", compression) as writer:
            conns = {name: writer.add_connection(name, msgtype, msgdef=synth.lib.msgdef(msgtype),
                                                 rihs01=synth.lib.rihs01(msgtype)) for name, msgtype in TYPES.items()}
            for name, log_ns, data in synthetic_messages(synth)[:2000]:
                writer.write(conns[name], log_ns, data)
        (chunk,) = mcap_chunks(tmp_path / compression)  # 2000 messages fill less than any preset's chunk
        sizes[compression] = len(chunk.data)
    assert sizes["zstd_small"] < 0.8 * sizes["zstd_fast"] < 0.8 * sizes["none"], sizes
    data = bytes(synthetic_messages(synth)[5][2]) * 100
    assert mcap_zstandard.compress(data) == zstandard.compress(data), "other mcap writers keep mcap's own level"


def test_analyze_reads_a_compressed_bag(tmp_path: Path) -> None:
    synth = Synth()
    messages = [(bag.JOINT_STATES, T0_NS + k * DT_NS, synth.joint(T0_NS + k * DT_NS, [0, 0], [1, 1], [2, 2]))
                for k in range(100)]
    record(tmp_path / "bag", messages, "zstd_fast")
    result = analyze(tmp_path / "bag", tmp_path / "out")
    assert result["truncated"] is False and result["power"]["total"]["energy_J"] == pytest.approx(2 * 2 * 0.099)
    assert result["bag"]["recorder"]["dvsa.recorder.compression"] == "zstd_fast"


def test_salvage_readers_are_registered_by_storage_kind() -> None:
    assert set(bag.SALVAGE_READERS) == {"mcap", "sqlite3"} and SUFFIXES == {".mcap": "mcap", ".db3": "sqlite3"}
    for kind, reader in bag.SALVAGE_READERS.items():
        assert reader.kind == kind and reader.complete is False


# -- run folders ------------------------------------------------------------------------------------
def test_run_folders_are_created_fresh_and_numbered_on_a_clash(tmp_path: Path) -> None:
    import datetime as dt

    now = dt.datetime(2026, 1, 2, 3, 4, 5, tzinfo=dt.timezone.utc)
    first, second = (new_run_dir(tmp_path / "runs", "paper", now) for _ in range(2))
    assert (first.name, second.name) == ("20260102T030405Z_paper", "20260102T030405Z_paper-2")
    assert first.is_dir() and second.is_dir()
    with pytest.raises(UnsafeNameError, match="plain name"):
        new_run_dir(tmp_path / "runs", "../paper", now)
    (tmp_path / "file").write_text("")
    with pytest.raises(RunFolderError, match="output folder"):
        new_run_dir(tmp_path / "file" / "runs", "paper", now)


# -- analysis ---------------------------------------------------------------------------------------
def test_analyze_writes_metrics_and_figures_with_the_known_numbers(synthetic_bag: Path, tmp_path: Path) -> None:
    result = analyze(synthetic_bag, tmp_path / "out")
    for key in ("response", "inputs", "error", "metrics_json", "metrics_md"):
        assert Path(result["files"][key]).stat().st_size > 1000 or key == "metrics_md"
    saved = json.loads(Path(result["files"]["metrics_json"]).read_text())
    assert saved["truncated"] is False
    tr = saved["tracking"]
    # Constant offsets of 1 and 2 mrad: RMS = max = offset.
    assert tr["motor"]["rms_error_rad"] == pytest.approx(0.001, rel=1e-9)
    assert tr["load"]["max_error_rad"] == pytest.approx(0.002, rel=1e-9)
    # Motor: constant 10 N*m on a monotone 10 deg move: E = 10 * 0.1745 rad (trapezoid error ~1e-7).
    power = saved["power"]
    assert power["motor"]["energy_J"] == pytest.approx(T_IN * THETA, rel=1e-6)
    assert power["motor"]["mean_power_W"] == pytest.approx(T_IN * THETA / 3.0, rel=1e-6)
    q, _, _ = cubic(np.array([0.5, 0.6]))
    assert power["load"]["energy_J"] == pytest.approx(35.0 * (q[1] - q[0]), rel=2e-2)  # edges: one step each
    assert saved["torque"]["applied_saturated_s"]["T_ext"] == pytest.approx(0.1, abs=1.5e-3)
    assert saved["torque"]["applied_peak_Nm"] == {"T_in": T_IN, "T_ext": 35.0}
    assert [(s["from"], s["to"]) for s in saved["stiffness"]["switches"]] == [(2, 5), (5, 7)]
    assert [s["t_s"] for s in saved["stiffness"]["switches"]] == pytest.approx([1.0, 2.0])
    lat = saved["timing"]["command_latency"]
    assert lat["from_state_stamp"]["p50_ms"] == pytest.approx(0.5)
    # The republished state 1500 arrived 10 ns later, so that command's latency is 10 ns shorter.
    assert lat["from_state_arrival"]["p50_ms"] == pytest.approx(0.3)
    assert lat["unanswered"] == 0
    js = saved["timing"]["joint_states"]
    assert js["stamp"]["rate_hz"] == pytest.approx(1000.0) and js["missing_steps"] == 0
    # The paper's "settling": the motor ends 1 mrad off a 174.5 mrad move, inside a 2 % band.
    assert tr["motor"]["settling"]["band_rad"] == pytest.approx(0.02 * THETA)
    assert "| energy [J] |" in Path(result["files"]["metrics_md"]).read_text()


def test_analyze_says_when_the_bag_was_truncated(synthetic_bag: Path, tmp_path: Path) -> None:
    cut = tmp_path / "run" / "bag"
    cut.mkdir(parents=True)
    mcap = next(synthetic_bag.glob("*.mcap")).read_bytes()
    (cut / "bag.mcap").write_bytes(mcap[: len(mcap) // 2])
    result = analyze(cut)
    assert result["truncated"] is True and "truncated" in result["warning"]
    assert Path(result["files"]["metrics_json"]).parent == tmp_path / "run"  # the run folder, not the bag
    assert "Bag truncated" in Path(result["files"]["metrics_md"]).read_text()


def test_analyze_copes_with_a_bag_of_joint_states_only(tmp_path: Path) -> None:
    synth = Synth()
    path = tmp_path / "only"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        msgtype = "sensor_msgs/msg/JointState"
        conn = writer.add_connection(bag.JOINT_STATES, msgtype, msgdef=synth.lib.msgdef(msgtype),
                                     rihs01=synth.lib.rihs01(msgtype))
        for k in range(100):
            writer.write(conn, T0_NS + k * DT_NS, synth.joint(T0_NS + k * DT_NS, [0, 0], [1, 1], [2, 2]))
    result = analyze(path)
    assert "error" not in result["files"] and result["power"]["total"]["energy_J"] == pytest.approx(2 * 2 * 0.099)
    shutil.rmtree(path.with_name("only-analysis"))


def test_analyze_a_window_and_the_span_of_a_reference(synthetic_bag: Path, tmp_path: Path) -> None:
    from dvsa_bringup.analysis import WindowError, reference_span

    run = bag.read_run(synthetic_bag)
    # The reference has stamp 0 (start at the next joint state: t = 0) and its last point at 3 s.
    assert reference_span(run) == pytest.approx((0.0, 3.0))
    result = analyze(synthetic_bag, tmp_path / "w", t_from=1.0, t_to=2.0)
    saved = json.loads(Path(result["files"]["metrics_json"]).read_text())
    assert saved["window_s"] == {"from": 1.0, "to": 2.0, "span": None}
    assert saved["tracking"]["samples"] == 1001  # stamps 1.000 .. 2.000 s at 1 kHz
    assert saved["stiffness"]["initial_bits"] == 5 and saved["stiffness"]["final_bits"] == 7
    assert saved["torque"]["applied_saturated_s"]["T_ext"] == 0.0  # the saturation was at 0.5 s
    spanned = analyze(synthetic_bag, tmp_path / "s", span="reference", t_to=0.55)
    assert spanned["window_s"] == {"from": 0.0, "to": 0.55, "span": "reference"}
    assert spanned["torque"]["applied_saturated_s"]["T_ext"] == pytest.approx(0.05, abs=1.5e-3)
    # The synthetic plant counted no watchdog, late or skipped step: trustworthy, in metrics.json.
    assert saved["trust"]["trustworthy"] is True and saved["trust"]["counts"]["steps"] == 1001
    for kwargs, words in ((dict(t_from=5.0), "no joint states in [5, inf] s: the bag spans 0 to 3 s"),
                          (dict(t_from=2.0, t_to=1.0), "--from 2.0 s is after --to 1.0 s"),
                          (dict(span="reference:3"), "reference 3: the bag holds 1"),
                          (dict(span="settling"), "give 'reference' (the last one) or 'reference:N'"),
                          (dict(tolerance=0.0), "--tolerance must be a positive number of rad")):
        with pytest.raises(WindowError, match=re.escape(words)):
            analyze(synthetic_bag, tmp_path / "bad", **kwargs)


def test_figure_titles_name_what_is_drawn_and_the_error_panel_is_logarithmic(synthetic_bag: Path,
                                                                             tmp_path: Path,
                                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.figure import Figure

    from dvsa_bringup import analysis

    drawn: dict[str, Figure] = {}
    monkeypatch.setattr(Figure, "savefig", lambda self, path, **_: drawn.__setitem__(Path(path).stem, self))
    run = bag.read_run(synthetic_bag)
    analysis.plot_response(run, tmp_path / "response.png")
    analysis.plot_inputs(run, tmp_path / "inputs.png", 35.0)
    analysis.plot_error(run, tmp_path / "error.png", tolerance=2e-3)
    titles = {k: f.axes[0].get_title() for k, f in drawn.items()}
    assert titles["response"].startswith("Response: motor θm (top), load θL (bottom)")
    assert titles["inputs"].startswith("Inputs: motor torque T_in (top), load torque T_ext (bottom)")
    assert titles["error"].startswith("Tracking error of motor θm and load θL")
    log_axis = drawn["error"].axes[1]
    assert log_axis.get_yscale() == "log"
    # The band's upper edge is the tolerance; the load's 2 mrad offset sits on it, the motor's 1 mrad inside.
    band = [p for p in log_axis.patches][0].get_extents()
    assert band is not None and log_axis.get_legend_handles_labels()[1][-1] == "within 0.002 rad"
