"""Reading a dvsa rosbag2 into a :class:`~.model.Run`: three readers behind one protocol.

:func:`read_run` accepts a bag folder, a run folder holding ``bag/``, or the ``.mcap``/``.db3`` file.
A closed bag (``metadata.yaml`` present) is read whole by :class:`RosbagReader` (rosbags' AnyReader,
types from the bag's own definitions). A bag cut short (recorder killed: no ``metadata.yaml``, MCAP
without summary and footer) is salvaged by the reader registered for its storage kind in
:data:`SALVAGE_READERS` (as rosbags' ``reader.py`` picks a storage plugin by identifier): MCAP up to
its last complete chunk (with the independent ``mcap`` stream reader), sqlite3 up to its last
commit. Such a run is flagged ``truncated``. Pure: no rclpy.
"""
from __future__ import annotations

import os
import sqlite3
from pathlib import Path
from typing import Any, Callable, ClassVar, Iterator, Protocol

from ..errors import BagReadError, NotABagError
from .model import DECODED, Collector, Message, Run
from .types import TypeLibrary, typestore_from_definitions


class StorageReader(Protocol):
    """One way of reading a bag: every message it can, in storage order.

    ``complete`` says whether a read that succeeds saw the whole bag (False: salvaged, truncated).
    Problems that end the read early are appended to ``reasons`` (they become the run's
    ``truncation_reasons``); an exception means nothing usable could be read this way.
    """

    complete: ClassVar[bool]

    def messages(self, reasons: list[str]) -> Iterator[Message]: ...

    def custom_data(self) -> dict[str, str]: ...


class RosbagReader:
    """A closed bag, through rosbags' AnyReader (metadata.yaml, summary and index)."""

    complete = True

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def messages(self, reasons: list[str]) -> Iterator[Message]:
        from rosbags.highlevel import AnyReader

        with AnyReader([self.folder]) as reader:
            for conn, log_ns, data in reader.messages():
                msg = reader.deserialize(data, conn.msgtype) if conn.topic in DECODED else None
                yield conn.topic, conn.msgtype, int(log_ns), msg

    def custom_data(self) -> dict[str, str]:
        import yaml

        try:
            meta = yaml.safe_load((self.folder / "metadata.yaml").read_text(encoding="utf-8"))
            return dict(meta["rosbag2_bagfile_information"].get("custom_data") or {})
        except Exception:  # noqa: BLE001 - custom data is optional
            return {}


class McapChunkReader:
    """Every message of every complete chunk of an MCAP file, in file order (no summary needed)."""

    kind = "mcap"
    suffix = ".mcap"
    complete = False

    def __init__(self, file: Path, decoded: frozenset[str] = DECODED) -> None:
        self.file = file
        self.decoded = decoded  # topics to deserialize; the others are yielded with None (counted only)

    def messages(self, reasons: list[str]) -> Iterator[Message]:
        from mcap.records import Channel, Chunk, Message as McapMessage, Schema
        from mcap.stream_reader import StreamReader, breakup_chunk

        file = self.file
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
                        if ch.topic not in self.decoded:
                            yield ch.topic, schema.name, int(rec.log_time), None
                            continue
                        if schema.id not in stores:
                            stores[schema.id] = typestore_from_definitions([(schema.name, schema.data.decode())])
                        yield ch.topic, schema.name, int(rec.log_time), stores[schema.id].deserialize_cdr(
                            rec.data, schema.name)

    def custom_data(self) -> dict[str, str]:
        return {}  # written into metadata.yaml at close only


class Sqlite3RowReader:
    """Every committed message of a rosbag2 sqlite3 file (no metadata.yaml needed)."""

    kind = "sqlite3"
    suffix = ".db3"
    complete = False

    def __init__(self, file: Path, decoded: frozenset[str] = DECODED) -> None:
        self.file = file
        self.decoded = decoded  # topics to deserialize; the others are yielded with None (counted only)

    def messages(self, reasons: list[str]) -> Iterator[Message]:
        file = self.file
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
                    "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")
                        if enc == "ros2msg"]
            store = typestore_from_definitions(defs) if defs else TypeLibrary.for_graph().typestore
            topics = {i: (n, t) for i, n, t in conn.execute("SELECT id, name, type FROM topics")}
            for topic_id, log_ns, data in conn.execute(
                    "SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp"):
                name, msgtype = topics[topic_id]
                yield name, msgtype, int(log_ns), store.deserialize_cdr(data, msgtype) if name in self.decoded else None
        finally:
            conn.close()

    def custom_data(self) -> dict[str, str]:
        return {}


# Salvage readers by storage kind (rosbag2's storage identifier), and the kind of each file suffix.
# Each is built as ``reader(file, decoded=...)``: ``decoded`` the topics to deserialize (bag info: none).
SALVAGE_READERS: dict[str, Callable[..., StorageReader]] = {
    McapChunkReader.kind: McapChunkReader, Sqlite3RowReader.kind: Sqlite3RowReader}
SUFFIXES = {McapChunkReader.suffix: McapChunkReader.kind, Sqlite3RowReader.suffix: Sqlite3RowReader.kind}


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
        if p.suffix in SUFFIXES:
            return p.parent, p
        if p.name == "metadata.yaml":
            p = p.parent
        else:
            raise NotABagError(f"{str(p)!r} is a {p.suffix or 'plain'} file; {expected}")
    for folder in (p, p / "bag"):
        if not folder.is_dir():
            continue
        files = [f for suffix in SUFFIXES for f in sorted(folder.glob(f"*{suffix}"))]
        if (folder / "metadata.yaml").is_file() or files:
            return folder, (files[0] if files else None)
    raise NotABagError(f"{str(p)!r} holds no metadata.yaml, .mcap or .db3; {expected}")


def read_run(path: str | os.PathLike[str]) -> Run:
    """Read a dvsa bag into a :class:`~.model.Run` (de-duplicated, [motor, load] ordered arrays).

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
    kind = SUFFIXES[file.suffix] if file else "unknown"
    reasons: list[str] = []
    if (folder / "metadata.yaml").is_file():
        whole = RosbagReader(folder)
        collector = Collector()
        try:
            for msg in whole.messages(reasons):
                collector.add(*msg)
            return collector.build(folder, kind, not whole.complete, reasons, whole.custom_data())
        except Exception as exc:  # noqa: BLE001 - e.g. MCAP without footer: salvage below
            reasons.append(f"metadata.yaml present but the bag cannot be read whole ({exc})")
    else:
        reasons.append("metadata.yaml missing: the recorder did not close the bag")
    if file is None:
        raise BagReadError(f"{str(folder)!r}: metadata.yaml names no readable storage and no .mcap/.db3 is there")
    salvage = SALVAGE_READERS[kind](file)
    collector = Collector()
    try:
        for msg in salvage.messages(reasons):
            collector.add(*msg)
    except Exception as exc:  # noqa: BLE001
        raise BagReadError(f"{str(file)!r} cannot be read: {exc}") from exc
    return collector.build(folder, kind, not salvage.complete, reasons, salvage.custom_data())
