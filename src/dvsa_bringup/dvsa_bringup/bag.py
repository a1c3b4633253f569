"""Reading a dvsa rosbag2 into NumPy arrays (pure: no rclpy), and the message definitions it embeds.

:func:`read_run` accepts a bag folder, a run folder holding ``bag/``, or the ``.mcap``/``.db3`` file.
A complete bag is read with ``rosbags``' AnyReader, its types built from the bag's own message
definitions. A bag cut short (recorder killed: ``metadata.yaml`` missing, MCAP without summary and
footer) is still read up to its last complete chunk (MCAP, with the independent ``mcap`` stream
reader) or its last commit (sqlite3), and flagged ``truncated``.

Time: ``stamp_ns`` are header stamps and ``log_ns`` receive times [ns since the epoch, int64];
``t`` is ``(stamp_ns - run.t0_ns) / 1e9`` [s], with ``t0_ns`` the first joint state's stamp.
"""
from __future__ import annotations

import importlib.util
import os
import sqlite3
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np

from dvsa_common import names

from .errors import BagReadError, MessageDefinitionError, NotABagError

INTERFACES = "dvsa_interfaces"
OWN_MESSAGES = ("ActuatorState", "ClutchState", "IdentificationResult")
JOINTS = ("motor", "load")
SEPARATOR = "=" * 80 + "\n"


def topic(name: str) -> str:
    """The full name of a graph topic (``names`` are relative to ``/dvsa``)."""
    return name if name.startswith("/") else f"{names.NAMESPACE}/{name}"


JOINT_STATES = topic(names.JOINT_STATES)
TORQUE_COMMAND = topic(names.TORQUE_COMMAND)
ACTUATOR_STATE = topic(names.ACTUATOR_STATE)
CLUTCH_STATE = topic(names.CLUTCH_STATE)
DESIRED = topic(names.DESIRED)
REFERENCE = topic(names.REFERENCE)
IDENTIFICATION = topic(names.IDENTIFICATION)
CLOCK = topic(names.CLOCK)
DIAGNOSTICS = topic(names.DIAGNOSTICS)
# Topics whose messages are decoded; the others (``/clock``, unknown ones) are only counted.
DECODED = frozenset({JOINT_STATES, TORQUE_COMMAND, ACTUATOR_STATE, CLUTCH_STATE, DESIRED, REFERENCE, IDENTIFICATION,
                     DIAGNOSTICS})


# -- message definitions ---------------------------------------------------------------------------
def interface_msg_dirs() -> list[Path]:
    """Candidate folders of dvsa_interfaces' ``.msg`` files, best first.

    1. the ament index (``AMENT_PREFIX_PATH``: a sourced ROS install or colcon workspace);
    2. ``share/dvsa_interfaces/msg`` of this interpreter's prefix (the pip-installed wheel);
    3. ``share/`` of the prefix the Python package is installed in (found without importing it);
    4. the source tree, ``src/dvsa_interfaces/msg`` next to this package.
    """
    dirs: list[Path] = []
    if os.environ.get("AMENT_PREFIX_PATH"):
        try:
            from ament_index_python.packages import get_package_share_directory

            dirs.append(Path(get_package_share_directory(INTERFACES)) / "msg")
        except Exception:  # noqa: BLE001 - not in the index: try the next place
            pass
    dirs.append(Path(sys.prefix) / "share" / INTERFACES / "msg")
    spec = importlib.util.find_spec(INTERFACES)
    if spec is not None and spec.origin:
        # <prefix>/lib/pythonX.Y/site-packages/dvsa_interfaces/__init__.py
        dirs.append(Path(spec.origin).resolve().parents[4] / "share" / INTERFACES / "msg")
    dirs.append(Path(__file__).resolve().parents[2] / INTERFACES / "msg")
    return dirs


def find_interface_msgs() -> dict[str, str]:
    """``{"dvsa_interfaces/msg/X": text of X.msg}`` from the first folder holding all of them."""
    tried = []
    for folder in interface_msg_dirs():
        tried.append(str(folder))
        files = {m: folder / f"{m}.msg" for m in OWN_MESSAGES}
        if all(f.is_file() for f in files.values()):
            return {f"{INTERFACES}/msg/{f.stem}": f.read_text(encoding="utf-8")
                    for f in sorted(folder.glob("*.msg"))}
    raise MessageDefinitionError(f"no folder with {', '.join(m + '.msg' for m in OWN_MESSAGES)} found; "
                                 f"tried {', '.join(tried)}")


class TypeLibrary:
    """A rosbags typestore plus the ``.msg`` texts to embed for each type.

    Definitions embedded in a bag are rosbag2's concatenated ``ros2msg`` format: the type's own
    text, then ``====...`` and ``MSG: pkg/Type`` sections for every nested type. Our own types keep
    their original ``.msg`` text (comments with units included); standard types come from
    ``Stores.ROS2_JAZZY``.
    """

    def __init__(self, typestore: Any, own_texts: dict[str, str]) -> None:
        self.typestore = typestore
        self.own_texts = dict(own_texts)

    @classmethod
    def for_graph(cls, own_texts: dict[str, str] | None = None) -> "TypeLibrary":
        """ROS 2 Jazzy's standard types plus dvsa_interfaces (found by :func:`find_interface_msgs`)."""
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        texts = find_interface_msgs() if own_texts is None else own_texts
        store = get_typestore(Stores.ROS2_JAZZY)
        types: dict[str, Any] = {}
        for name, text in texts.items():
            types.update(get_types_from_msg(text, name))
        store.register(types)
        return cls(store, texts)

    def msgdef(self, msgtype: str) -> str:
        """The concatenated definition of ``msgtype`` to embed (MCAP schema, sqlite3 table)."""
        text, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
        sections = text.split(SEPARATOR)
        if msgtype in self.own_texts:
            sections[0] = self.own_texts[msgtype].rstrip("\n") + "\n"
        for i in range(1, len(sections)):
            head, _, _ = sections[i].partition("\n")
            nested = head.removeprefix("MSG: ")
            full = nested if "/msg/" in nested else nested.replace("/", "/msg/", 1)
            if full in self.own_texts:
                sections[i] = f"{head}\n{self.own_texts[full].rstrip(chr(10))}\n"
        return SEPARATOR.join(sections)

    def rihs01(self, msgtype: str) -> str:
        """The type's RIHS01 hash (equal to rosidl's, checked against the generated JSON)."""
        return str(self.typestore.hash_rihs01(msgtype))


def typestore_from_definitions(definitions: Iterable[tuple[str, str]]) -> Any:
    """A typestore with the types of ``(msgtype, ros2msg text)`` pairs read from a bag."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    types: dict[str, Any] = {}
    for msgtype, text in definitions:
        if text:
            types.update(get_types_from_msg(text, msgtype))
    store.register(types)
    return store


# -- the run as arrays -----------------------------------------------------------------------------
@dataclass(frozen=True)
class JointSeries:
    """A ``sensor_msgs/JointState`` topic, columns ordered [motor, load] (NaN where absent).

    position [rad], velocity [rad/s], effort [N*m]. On ``controller/desired`` the effort column
    carries the desired acceleration [rad/s^2] (JointState has no acceleration field):
    :attr:`acceleration` is that column.
    """

    stamp_ns: np.ndarray
    log_ns: np.ndarray
    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def __len__(self) -> int:
        return int(self.stamp_ns.size)

    @property
    def acceleration(self) -> np.ndarray:
        return self.effort


@dataclass(frozen=True)
class ActuatorSeries:
    """``actuator_state``: bits 0..7, k_eq [N*m/rad], deflection [rad], spring torque [N*m], flags, counters."""

    stamp_ns: np.ndarray
    log_ns: np.ndarray
    t: np.ndarray
    bits: np.ndarray
    k_eq: np.ndarray
    deflection: np.ndarray
    spring_torque: np.ndarray
    engage_deflection: np.ndarray
    motor_clamped: np.ndarray
    load_clamped: np.ndarray
    watchdog_tripped: np.ndarray
    step: np.ndarray
    late_steps: np.ndarray
    skipped_steps: np.ndarray
    rejected_commands: np.ndarray

    def __len__(self) -> int:
        return int(self.stamp_ns.size)


@dataclass(frozen=True)
class ClutchMessage:
    """One ``clutch_state`` plan: ``bits`` from ``stamp_ns`` on, then ``schedule`` ((stamp_ns, bits), ...)."""

    log_ns: int
    stamp_ns: int
    bits: int
    k_eq: float
    schedule: tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class Run:
    """Everything recorded in one bag, as arrays. See the module docstring for the time conventions."""

    path: Path
    storage: str
    truncated: bool
    truncation_reasons: tuple[str, ...]
    t0_ns: int
    joint_states: JointSeries
    torque_command: JointSeries
    desired: JointSeries
    actuator_state: ActuatorSeries
    clutch_state: tuple[ClutchMessage, ...]
    identification: tuple[dict[str, Any], ...]
    references: tuple[dict[str, Any], ...]
    counts: dict[str, int]
    duplicates: dict[str, int]
    log_range: dict[str, tuple[int, int]]
    topic_types: dict[str, str]
    raw_joint_states: tuple[np.ndarray, np.ndarray]
    custom_data: dict[str, str] = field(default_factory=dict)
    # /diagnostics, one dict per status: log_ns, name, level, message, values (key -> text)
    diagnostics: tuple[dict[str, Any], ...] = ()

    @property
    def duration(self) -> float:
        """Span of the joint states' stamps [s] (0 with fewer than two)."""
        t = self.joint_states.t
        return float(t[-1] - t[0]) if t.size > 1 else 0.0


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _ordered(names_: list[str], values: Any) -> tuple[float, float]:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if list(names_) == list(JOINTS) and arr.size == 2:
        return float(arr[0]), float(arr[1])
    out = [np.nan, np.nan]
    for j, joint in enumerate(JOINTS):
        if joint in names_:
            k = list(names_).index(joint)
            if k < arr.size:
                out[j] = float(arr[k])
    return out[0], out[1]


class _Collector:
    """Accumulates decoded messages per topic, then builds the :class:`Run`."""

    def __init__(self) -> None:
        self.joint: dict[str, list[tuple[int, int, tuple[float, float], tuple[float, float], tuple[float, float]]]] = {
            JOINT_STATES: [], TORQUE_COMMAND: [], DESIRED: []}
        self.actuator: list[tuple[Any, ...]] = []
        self.clutch: list[ClutchMessage] = []
        self.identification: list[dict[str, Any]] = []
        self.references: list[dict[str, Any]] = []
        self.diagnostics: list[dict[str, Any]] = []
        self.counts: dict[str, int] = {}
        self.log_range: dict[str, tuple[int, int]] = {}
        self.types: dict[str, str] = {}

    def add(self, name: str, msgtype: str, log_ns: int, msg: Any) -> None:
        self.counts[name] = self.counts.get(name, 0) + 1
        first, last = self.log_range.get(name, (log_ns, log_ns))
        self.log_range[name] = (min(first, log_ns), max(last, log_ns))
        self.types[name] = msgtype
        if msg is None:
            return
        if name in self.joint:
            n = list(msg.name)
            self.joint[name].append((_stamp_ns(msg.header.stamp), log_ns, _ordered(n, msg.position),
                                     _ordered(n, msg.velocity), _ordered(n, msg.effort)))
        elif name == ACTUATOR_STATE:
            g = lambda f, d=0: getattr(msg, f, d)  # noqa: E731 - older bags may lack a field
            self.actuator.append((
                _stamp_ns(msg.header.stamp), log_ns, int(msg.bits), float(g("k_eq", np.nan)),
                float(g("deflection", np.nan)), float(g("spring_torque", np.nan)),
                tuple(float(x) for x in np.asarray(g("engage_deflection", (np.nan,) * 3)).reshape(-1)[:3]),
                bool(g("motor_clamped", False)), bool(g("load_clamped", False)),
                bool(g("watchdog_tripped", False)), int(g("step")), int(g("late_steps")),
                int(g("skipped_steps")), int(g("rejected_commands"))))
        elif name == CLUTCH_STATE:
            schedule = tuple((_stamp_ns(s), int(b)) for s, b in zip(getattr(msg, "schedule_stamps", ()),
                                                                     getattr(msg, "schedule_bits", ())))
            self.clutch.append(ClutchMessage(log_ns, _stamp_ns(msg.stamp), int(msg.bits),
                                             float(getattr(msg, "k_eq", np.nan)), schedule))
        elif name == IDENTIFICATION:
            self.identification.append(_plain(msg) | {"log_ns": log_ns})
        elif name == DIAGNOSTICS:
            self.diagnostics.extend({"log_ns": log_ns, "name": st.name, "level": int.from_bytes(bytes(st.level), "little")
                                     if isinstance(st.level, (bytes, bytearray)) else int(st.level),
                                     "message": st.message, "values": {kv.key: kv.value for kv in st.values}}
                                    for st in msg.status)
        elif name == REFERENCE:
            self.references.append({
                "log_ns": log_ns, "stamp_ns": _stamp_ns(msg.header.stamp), "joint_names": list(msg.joint_names),
                "points": [{"time_from_start": _stamp_ns(p.time_from_start) * 1e-9,
                            "positions": [float(x) for x in p.positions],
                            "velocities": [float(x) for x in p.velocities],
                            "accelerations": [float(x) for x in p.accelerations]} for p in msg.points]})

    def build(self, path: Path, storage: str, truncated: bool, reasons: list[str],
              custom_data: dict[str, str]) -> Run:
        duplicates: dict[str, int] = {}
        js_rows = self.joint[JOINT_STATES]
        raw = (np.array([r[0] for r in js_rows], dtype=np.int64), np.array([r[1] for r in js_rows], dtype=np.int64))
        js_keep = _last_per_stamp(raw[0]) if js_rows else np.zeros(0, dtype=np.int64)
        duplicates[JOINT_STATES] = len(js_rows) - js_keep.size
        act_stamps = np.array([r[0] for r in self.actuator], dtype=np.int64)
        act_keep = _last_per_stamp(act_stamps) if self.actuator else np.zeros(0, dtype=np.int64)
        duplicates[ACTUATOR_STATE] = len(self.actuator) - act_keep.size
        if js_keep.size:
            t0 = int(raw[0][js_keep].min())
        else:
            stamps = [r[0] for rows in self.joint.values() for r in rows] + act_stamps.tolist()
            t0 = int(min(stamps)) if stamps else 0
        return Run(
            path=path, storage=storage, truncated=truncated, truncation_reasons=tuple(reasons), t0_ns=t0,
            joint_states=_joint_series([js_rows[i] for i in js_keep], t0),
            torque_command=_joint_series(self.joint[TORQUE_COMMAND], t0),
            desired=_joint_series(self.joint[DESIRED], t0),
            actuator_state=_actuator_series([self.actuator[i] for i in act_keep], t0),
            clutch_state=tuple(self.clutch), identification=tuple(self.identification),
            references=tuple(self.references), counts=dict(self.counts), duplicates=duplicates,
            log_range=dict(self.log_range), topic_types=dict(self.types), raw_joint_states=raw,
            custom_data=custom_data, diagnostics=tuple(self.diagnostics))


def _last_per_stamp(stamps: np.ndarray) -> np.ndarray:
    """Indices keeping the LAST message of each stamp (arrival order), sorted by stamp."""
    rev = stamps[::-1]
    _, first_in_rev = np.unique(rev, return_index=True)  # unique sorts by stamp
    return (stamps.size - 1 - first_in_rev).astype(np.int64)


def _joint_series(rows: list[tuple[Any, ...]], t0: int) -> JointSeries:
    n = len(rows)
    stamp = np.array([r[0] for r in rows], dtype=np.int64)
    cols = [np.array([r[k] for r in rows], dtype=float).reshape(n, 2) for k in (2, 3, 4)]
    return JointSeries(stamp, np.array([r[1] for r in rows], dtype=np.int64), (stamp - t0) * 1e-9, *cols)


def _actuator_series(rows: list[tuple[Any, ...]], t0: int) -> ActuatorSeries:
    n = len(rows)

    def col(k: int, dtype: Any) -> np.ndarray:
        return np.array([r[k] for r in rows], dtype=dtype)

    stamp = col(0, np.int64)
    return ActuatorSeries(
        stamp, col(1, np.int64), (stamp - t0) * 1e-9, col(2, np.uint8), col(3, float), col(4, float), col(5, float),
        np.array([r[6] for r in rows], dtype=float).reshape(n, 3), col(7, bool), col(8, bool), col(9, bool),
        col(10, np.int64), col(11, np.int64), col(12, np.int64), col(13, np.int64))


def _plain(msg: Any) -> dict[str, Any]:
    """A rosbags message as JSON-able plain values (nested messages as dicts, stamps in ns)."""
    out: dict[str, Any] = {}
    for key in getattr(msg, "__dataclass_fields__", {}):
        if key == "__msgtype__":
            continue
        value = getattr(msg, key)
        if hasattr(value, "sec") and hasattr(value, "nanosec"):
            out[key + "_ns"] = _stamp_ns(value)
        elif hasattr(value, "__dataclass_fields__"):
            out[key] = _plain(value)
        elif isinstance(value, np.ndarray):
            out[key] = value.tolist()
        elif isinstance(value, (np.generic,)):
            out[key] = value.item()
        else:
            out[key] = value
    return out


# -- finding and reading the storage ---------------------------------------------------------------
def locate(path: str | os.PathLike[str]) -> tuple[Path, Path | None]:
    """The bag folder and its storage file (None if there is none) for ``path``.

    Raises
    ------
    NotABagError : ``path`` is neither a rosbag2 folder, a run folder with ``bag/``, nor a storage file.
    """
    p = Path(path).expanduser().resolve()
    expected = ("expected a rosbag2 folder (metadata.yaml and a .mcap or .db3 file), a run folder "
                "holding bag/, or the .mcap/.db3 file itself")
    if not p.exists():
        raise NotABagError(f"{str(p)!r} does not exist; {expected}")
    if p.is_file():
        if p.suffix in (".mcap", ".db3"):
            return p.parent, p
        if p.name == "metadata.yaml":
            p = p.parent
        else:
            raise NotABagError(f"{str(p)!r} is a {p.suffix or 'plain'} file; {expected}")
    for folder in (p, p / "bag"):
        if not folder.is_dir():
            continue
        files = sorted(folder.glob("*.mcap")) + sorted(folder.glob("*.db3"))
        if (folder / "metadata.yaml").is_file() or files:
            return folder, (files[0] if files else None)
    raise NotABagError(f"{str(p)!r} holds no metadata.yaml, .mcap or .db3; {expected}")


Message = tuple[str, str, int, Any]  # topic, msgtype, log time [ns], decoded message


def _read_complete(folder: Path) -> Iterator[Message]:
    from rosbags.highlevel import AnyReader

    with AnyReader([folder]) as reader:
        for conn, log_ns, data in reader.messages():
            msg = reader.deserialize(data, conn.msgtype) if conn.topic in DECODED else None
            yield conn.topic, conn.msgtype, int(log_ns), msg


def _read_mcap_chunks(file: Path, reasons: list[str]) -> Iterator[Message]:
    """Every message of every complete chunk of an MCAP file, in file order (no summary needed)."""
    from mcap.records import Channel, Chunk, Message as McapMessage, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    stores: dict[int, Any] = {}
    with file.open("rb") as stream:
        records = StreamReader(stream, emit_chunks=True, record_size_limit=1 << 31).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except Exception as exc:  # noqa: BLE001 - the cut: EndOfFile, short struct, bad magic
                reasons.append(f"{file.name}: storage ends in a partial record ({type(exc).__name__}), "
                               "read up to the last complete chunk")
                return
            inner: list[Any]
            if isinstance(record, Chunk):
                if record.compression == "" and len(record.data) != record.uncompressed_size:
                    reasons.append(f"{file.name}: last chunk cut short ({len(record.data)} of "
                                   f"{record.uncompressed_size} bytes), dropped")
                    return
                try:
                    inner = list(breakup_chunk(record, validate_crc=True))
                except Exception as exc:  # noqa: BLE001
                    reasons.append(f"{file.name}: a chunk could not be decoded ({exc!r}), stopped there")
                    return
            else:
                inner = [record]
            for rec in inner:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, McapMessage) and rec.channel_id in channels:
                    ch = channels[rec.channel_id]
                    schema = schemas.get(ch.schema_id)
                    if schema is None:
                        continue
                    if ch.topic not in DECODED:
                        yield ch.topic, schema.name, int(rec.log_time), None
                        continue
                    if schema.id not in stores:
                        stores[schema.id] = typestore_from_definitions([(schema.name, schema.data.decode())])
                    yield ch.topic, schema.name, int(rec.log_time), stores[schema.id].deserialize_cdr(
                        rec.data, schema.name)


def _read_sqlite(file: Path, reasons: list[str]) -> Iterator[Message]:
    """Every committed message of a rosbag2 sqlite3 file (no metadata.yaml needed)."""
    # Not read-only: a hot journal left by a killed writer must be rolled back to read consistently.
    conn = sqlite3.connect(f"file:{file}", uri=True)
    try:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"topics", "messages"} <= tables:
            reasons.append(f"{file.name}: no topics/messages tables (nothing was committed)")
            return
        defs: list[tuple[str, str]] = []
        if "message_definitions" in tables:
            defs = [(t, d) for t, enc, d in conn.execute(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions") if enc == "ros2msg"]
        store = typestore_from_definitions(defs) if defs else TypeLibrary.for_graph().typestore
        topics = {i: (n, t) for i, n, t in conn.execute("SELECT id, name, type FROM topics")}
        for topic_id, log_ns, data in conn.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp"):
            name, msgtype = topics[topic_id]
            yield name, msgtype, int(log_ns), store.deserialize_cdr(data, msgtype) if name in DECODED else None
    finally:
        conn.close()


def _custom_data(folder: Path) -> dict[str, str]:
    import yaml

    try:
        meta = yaml.safe_load((folder / "metadata.yaml").read_text(encoding="utf-8"))
        return dict(meta["rosbag2_bagfile_information"].get("custom_data") or {})
    except Exception:  # noqa: BLE001 - custom data is optional
        return {}


def read_run(path: str | os.PathLike[str]) -> Run:
    """Read a dvsa bag into a :class:`Run` (de-duplicated, [motor, load] ordered arrays).

    Parameters
    ----------
    path : bag folder, run folder holding ``bag/``, or the bag's ``.mcap``/``.db3`` file.

    Returns
    -------
    Run : ``truncated`` is True (with ``truncation_reasons``) when the recorder did not close the bag;
        every complete MCAP chunk (or committed sqlite3 row) is still read.

    Raises
    ------
    NotABagError : ``path`` is not a bag.
    BagReadError : the storage cannot be read at all.
    """
    folder, file = locate(path)
    storage = file.suffix.lstrip(".").replace("db3", "sqlite3") if file else "unknown"
    reasons: list[str] = []
    collector = _Collector()
    complete = (folder / "metadata.yaml").is_file()
    if complete:
        try:
            for msg in _read_complete(folder):
                collector.add(*msg)
            return collector.build(folder, storage, False, reasons, _custom_data(folder))
        except Exception as exc:  # noqa: BLE001 - e.g. MCAP without footer: fall back below
            reasons.append(f"metadata.yaml present but the bag cannot be read whole ({exc})")
            collector = _Collector()
    else:
        reasons.append("metadata.yaml missing: the recorder did not close the bag")
    if file is None:
        raise BagReadError(f"{str(folder)!r}: metadata.yaml names no readable storage and no .mcap/.db3 is there")
    try:
        source = _read_mcap_chunks(file, reasons) if file.suffix == ".mcap" else _read_sqlite(file, reasons)
        for msg in source:
            collector.add(*msg)
    except Exception as exc:  # noqa: BLE001
        raise BagReadError(f"{str(file)!r} cannot be read: {exc}") from exc
    return collector.build(folder, storage, True, reasons, {})

