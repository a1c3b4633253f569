"""Writing a rosbag2 that survives a SIGKILL up to its last flush: one writer thread, one flush per storage.

:class:`ThreadedBagWriter` is the recorder's writer: callbacks :meth:`~ThreadedBagWriter.put` raw CDR
bytes on a queue (never blocking), one thread owns a rosbags :class:`BagWriter` and flushes it every
``flush_period`` seconds. It is a context manager; its constructor returns only with the bag open
(or raises, leaving nothing open), and :meth:`~ThreadedBagWriter.close` drains the queue and writes
the index and ``metadata.yaml``.

Flushing is per storage, behind one protocol (:class:`FlushingStorage`: rosbags' ``StorageWriter``
plus ``flush()``), registered with rosbags' ``Writer`` through its ``STORAGE_PLUGINS`` table:

- :class:`McapStorage` writes MCAP with the ``mcap`` library's writer, whose public ``flush()``
  closes the open chunk and flushes the file (rosbags' own MCAP writer has no public flush); its
  chunks are stored as they are or zstd-compressed, by one of :data:`COMPRESSIONS` (rosbag2's
  MCAP storage presets ``zstd_fast`` and ``zstd_small``);
- :class:`Sqlite3Storage` is rosbags' sqlite3 storage plus a commit (rosbags commits only at close).
"""
from __future__ import annotations

import queue
import sys
import threading
import time
from contextlib import suppress
from contextvars import ContextVar
from dataclasses import dataclass
from functools import partial
from importlib.metadata import version
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Callable, Protocol, Sequence, cast

from rosbags.interfaces import (Connection, ConnectionExtRosbag2, MessageDefinitionFormat, Qos, QosDurability,
                                QosHistory, QosLiveliness, QosReliability, QosTime)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionMode
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from ..errors import BagWriteError, WriterOptionError
from .types import TypeLibrary

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile


class FlushingStorage(Protocol):
    """rosbags' ``StorageWriter`` protocol plus :meth:`flush`."""

    path: Path

    def add_msgtype(self, connection: Connection) -> None: ...

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None: ...

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None: ...

    def flush(self) -> bool:
        """Make every message written so far survive a SIGKILL; False if there was nothing new."""
        ...

    def close(self, version: int, metadata: str) -> None: ...

    def abort(self) -> None: ...


@dataclass(frozen=True)
class ChunkCompression:
    """How :class:`McapStorage` stores its chunks: ``level`` None keeps them as they are, else zstd at ``level``.

    ``chunk_size`` [B of message records] closes a chunk; the recorder's ``flush_period`` closes one
    sooner (0.5 s of the realtime graph is ~0.2 MB), and compression works per chunk.
    """

    name: str
    level: int | None
    chunk_size: int
    meaning: str


# rosbag2_storage_mcap's storage presets of the same names (its README): zstd_fast is zstd at the mcap
# level "Fastest" with the default chunks, zstd_small zstd at "Slowest" with 4 MiB chunks; mcap's C++
# writer makes those zstd levels -5 and 19, and 768 KiB its default chunk. Unlike rosbag2's zstd_fast we
# keep the chunk CRCs: they cost next to nothing at this rate and let the salvage reader refuse a torn chunk.
COMPRESSIONS: dict[str, ChunkCompression] = {c.name: c for c in (
    ChunkCompression("none", None, 1 << 20, "chunks stored uncompressed (1 MiB)"),
    ChunkCompression("zstd_fast", -5, 768 << 10, "zstd level -5 in 768 KiB chunks, as rosbag2's zstd_fast preset"),
    ChunkCompression("zstd_small", 19, 4 << 20, "zstd level 19 in 4 MiB chunks, as rosbag2's zstd_small preset"),
)}


def chunk_compression(storage: str, compression: str) -> ChunkCompression:
    """The :data:`COMPRESSIONS` entry named ``compression``, valid for ``storage``.

    Raises
    ------
    WriterOptionError : unknown ``storage`` or ``compression``, or a compression other than ``none``
        on a storage without chunks (sqlite3).
    """
    if storage not in STORAGES:
        raise WriterOptionError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
    if compression not in COMPRESSIONS:
        raise WriterOptionError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}")
    preset = COMPRESSIONS[compression]
    if preset.level is not None and storage != "mcap":
        raise WriterOptionError(f"compression {compression} compresses MCAP chunks: storage {storage} has none "
                                "(use storage mcap, or compression none)")
    return preset


# The zstd level of the chunk being closed, set by McapStorage around its chunk closes (None: zstandard's default).
_ZSTD_LEVEL: ContextVar[int | None] = ContextVar("dvsa_mcap_zstd_level", default=None)


class _LevelledZstd:
    """What ``mcap.writer`` calls ``zstandard`` once :func:`_use_levelled_zstd` ran.

    mcap's writer (1.6.0) compresses each chunk with ``zstandard.compress(data)``, looked up in its
    module at every chunk: always zstd level 3, no option for another, while rosbag2's presets are
    levels. This compresses at :data:`_ZSTD_LEVEL`, set only while a :class:`McapStorage` closes a
    chunk; every other caller (another mcap writer in the process) gets zstandard's default, as before.
    """

    def __init__(self, zstandard: Any) -> None:
        self.zstandard = zstandard

    def compress(self, data: bytes) -> bytes:
        level = _ZSTD_LEVEL.get()
        if level is None:
            return cast(bytes, self.zstandard.compress(data))
        return cast(bytes, self.zstandard.ZstdCompressor(level=level).compress(data))


def _use_levelled_zstd() -> None:
    """Make ``mcap.writer`` compress through :class:`_LevelledZstd` (once per process).

    Raises
    ------
    WriterOptionError : zstandard is not installed, or this mcap no longer compresses through
        ``mcap.writer.zstandard`` (its level could then not be set: requirements.txt pins mcap).
    """
    import mcap.writer

    current = getattr(mcap.writer, "zstandard", False)
    if isinstance(current, _LevelledZstd):
        return
    if current is None:
        raise WriterOptionError("zstd chunk compression needs the zstandard package (requirements.txt pins it)")
    if current is not sys.modules.get("zstandard"):
        raise WriterOptionError(f"mcap {version('mcap')} does not compress chunks through mcap.writer.zstandard: "
                                "the zstd level of a compression preset cannot be set (requirements.txt pins mcap)")
    mcap.writer.zstandard = _LevelledZstd(current)


# Bytes of an MCAP Message record besides its data: opcode 1, length 8, channel 2, sequence 4, two times 16.
_MESSAGE_RECORD = 31


class McapStorage:
    """rosbag2 MCAP (profile ``ros2``, ``ros2msg`` schemas, ``cdr`` channels), written by ``mcap.writer``.

    The file is what rosbags' own MCAP storage writes (chunks, summary, the ``rosbag2`` metadata
    record), with chunk CRCs; :meth:`flush` is ``mcap``'s public ``flush()``. Chunks are closed here
    (``mcap`` is told never to close one itself), at ``preset.chunk_size`` or a flush, so that one
    place sets the zstd level of the preset. A compressed bag is what rosbag2 records with
    ``--storage-preset-profile`` of the preset's name: metadata.yaml says no compression (it is
    inside the storage, per chunk), and every MCAP reader decompresses it.
    """

    def __init__(self, path: Path, compression: CompressionMode,
                 preset: ChunkCompression = COMPRESSIONS["none"]) -> None:
        from mcap.writer import CompressionType, Writer as McapWriter

        if compression != CompressionMode.NONE:
            raise WriterOptionError(f"the recorder compresses MCAP per chunk (compression {', '.join(COMPRESSIONS)}), "
                                    f"not by rosbags' {compression.name} mode")
        if preset.level is not None:
            _use_levelled_zstd()
        self.path = path / f"{path.name}.mcap"
        self.preset = preset
        self._file = self.path.open("xb")
        self._mcap = McapWriter(self._file, chunk_size=sys.maxsize,
                                compression=CompressionType.NONE if preset.level is None else CompressionType.ZSTD)
        self._mcap.start(profile="ros2", library=f"dvsa on mcap-{version('mcap')}, rosbags-{version('rosbags')}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}  # rosbags connection id -> MCAP channel id
        self._unflushed = 0
        self._chunk_bytes = 0

    def add_msgtype(self, connection: Connection) -> None:
        encoding = "ros2msg" if connection.msgdef.format == MessageDefinitionFormat.MSG else "ros2idl"
        self._schemas[connection.msgtype] = self._mcap.register_schema(
            connection.msgtype, encoding, connection.msgdef.data.encode())

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        ext = cast(ConnectionExtRosbag2, connection.ext)
        self._channels[connection.id] = self._mcap.register_channel(
            connection.topic, ext.serialization_format, self._schemas[connection.msgtype],
            {"offered_qos_profiles": offered_qos_profiles})

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        self._mcap.add_message(self._channels[connection.id], timestamp, bytes(data), timestamp)
        self._unflushed += 1
        self._chunk_bytes += _MESSAGE_RECORD + len(data)
        if self._chunk_bytes > self.preset.chunk_size:
            self._close_chunk()

    def _close_chunk(self) -> None:
        """Close the open chunk, compressed at the preset's level, and flush the file."""
        token = _ZSTD_LEVEL.set(self.preset.level)
        try:
            self._mcap.flush()
        finally:
            _ZSTD_LEVEL.reset(token)
        self._unflushed = self._chunk_bytes = 0

    def flush(self) -> bool:
        if not self._unflushed:
            return False
        self._close_chunk()
        return True

    def close(self, version: int, metadata: str) -> None:
        self._close_chunk()  # the last chunk before the metadata record, as rosbag2 orders them
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": metadata})
        self._mcap.finish()
        self._file.close()

    def abort(self) -> None:
        self._file.close()


class Sqlite3Storage(Sqlite3Writer):
    """rosbags' sqlite3 storage; :meth:`flush` commits the open transaction (its ``conn``)."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        self._unflushed = 0

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        super().write(connection, timestamp, data)
        self._unflushed += 1

    def flush(self) -> bool:
        if not self._unflushed:
            return False
        self.conn.commit()
        self._unflushed = 0
        return True


# The storages by rosbag2 storage identifier.
STORAGES: dict[str, tuple[StoragePlugin, type]] = {
    "mcap": (StoragePlugin.MCAP, McapStorage), "sqlite3": (StoragePlugin.SQLITE3, Sqlite3Storage)}


class BagWriter(Writer):
    """rosbags' ``Writer`` (metadata.yaml, connections, custom data) on the flushing storages.

    ``compression``: one of :data:`COMPRESSIONS` (MCAP only; see :func:`chunk_compression`).
    """

    STORAGE_PLUGINS = {plugin: cls for plugin, cls in STORAGES.values()}

    def __init__(self, path: Path | str, storage: str = "mcap", compression: str = "none") -> None:
        preset = chunk_compression(storage, compression)
        super().__init__(path, version=9, storage_plugin=STORAGES[storage][0])
        self.compression = preset
        # rosbags' open() makes the storage from (path, compression mode) alone: this bag's table hands
        # the MCAP storage its preset too.
        self.STORAGE_PLUGINS = {**BagWriter.STORAGE_PLUGINS,
                                StoragePlugin.MCAP: partial(McapStorage, preset=preset)}

    def flush(self) -> bool:
        """Flush the storage (see :meth:`FlushingStorage.flush`)."""
        if self.storage is None:
            raise BagWriteError(f"{self.path} is not open: nothing to flush")
        return cast(FlushingStorage, self.storage).flush()


# -- QoS as ros2 bag writes it -----------------------------------------------------------------------
# rmw's "infinite" duration as ros2 bag writes it in metadata.yaml (RMW_DURATION_INFINITE).
INFINITE = QosTime(9223372036, 854775807)


def _duration(ns: int) -> QosTime:
    """rclpy's 0 ("unspecified") is the rmw default, infinite; anything else as sec/nsec."""
    return INFINITE if ns == 0 else QosTime(*divmod(int(ns), 1_000_000_000))


def to_bag_qos(profile: "QoSProfile") -> Qos:
    """The rosbags ``Qos`` of an rclpy profile, as the publisher offers it on the wire.

    rclpy and rosbags enums share the rmw values (KEEP_LAST = 1, RELIABLE = 1, TRANSIENT_LOCAL = 1,
    VOLATILE = 2, ...). ``SYSTEM_DEFAULT`` liveliness is what Fast DDS offers, AUTOMATIC.
    """
    liveliness = QosLiveliness(int(profile.liveliness))
    if liveliness == QosLiveliness.SYSTEM_DEFAULT:
        liveliness = QosLiveliness.AUTOMATIC
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_duration(profile.deadline.nanoseconds),
        lifespan=_duration(profile.lifespan.nanoseconds),
        liveliness=liveliness,
        liveliness_lease_duration=_duration(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


# -- the writer thread -----------------------------------------------------------------------------
_STOP = object()


class ThreadedBagWriter:
    """A :class:`BagWriter` owned by one thread and fed by an unbounded queue (never blocks a caller).

    The thread opens, writes, flushes and closes the bag (sqlite3 objects must stay in the thread
    that made them). The constructor returns once the bag is open, or raises why it could not be.

    Parameters
    ----------
    path : bag folder to create (must not exist).
    topics : (full topic name, msgtype, offered Qos) per connection, in connection order.
    library : message definitions of every type (embedded in the bag).
    storage : ``mcap`` or ``sqlite3``.
    flush_period : seconds between flushes (bounds what a SIGKILL loses).
    on_error : called with a message if the writer thread fails (the rest is then dropped, counted).
    open_timeout : seconds to wait for the bag to open [s].
    compression : one of :data:`COMPRESSIONS` (MCAP chunk compression; ``none`` for sqlite3).

    Counts for the bag's custom data and benchmarks: ``flushes``, ``flush_seconds`` (their total
    time [s]) and ``flush_max`` [s]: closing a chunk (compressing and writing it) or committing.

    Raises
    ------
    WriterOptionError : unknown ``storage`` or ``compression``, both not valid together, or
        ``flush_period`` not > 0.
    BagWriteError : the bag could not be opened within ``open_timeout`` (it is then closed empty).
    rosbags.rosbag2.WriterError : ``path`` exists already.
    """

    def __init__(self, path: Path, topics: Sequence[tuple[str, str, Qos]], library: TypeLibrary,
                 storage: str = "mcap", flush_period: float = 0.5,
                 on_error: Callable[[str], None] | None = None, open_timeout: float = 30.0,
                 compression: str = "none") -> None:
        chunk_compression(storage, compression)  # refuse bad options here, before the thread starts
        if not flush_period > 0:
            raise WriterOptionError(f"flush_period must be > 0 s, got {flush_period!r}")
        self.path = Path(path)
        self.storage = storage
        self.compression = compression
        self.flush_period = float(flush_period)
        self.topics = [t for t, _, _ in topics]
        self._specs = list(topics)
        self._library = library
        self._on_error = on_error or (lambda msg: None)
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.received = [0] * len(topics)
        self.written = [0] * len(topics)
        self.max_depth = 0
        self.dropped = 0
        self.flushes = 0
        self.flush_seconds = 0.0
        self.flush_max = 0.0
        self.error: str | None = None
        self._open_error: BaseException | None = None
        self._ready = threading.Event()
        self._accepting = False
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()
        if not self._ready.wait(open_timeout):
            self._queue.put(_STOP)  # the thread closes the bag as soon as it is open: never left half-open
            raise BagWriteError(f"opening {self.path} took more than {open_timeout:g} s")
        if self._open_error is not None:
            raise self._open_error
        self._accepting = True

    def __enter__(self) -> "ThreadedBagWriter":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def put(self, index: int, log_ns: int, data: bytes) -> None:
        """Queue one message of connection ``index`` (callback side: O(1), never blocks)."""
        if not self._accepting:
            self.dropped += 1
            return
        self.received[index] += 1
        q = self._queue
        q.put((index, log_ns, data))
        depth = q.qsize()
        if depth > self.max_depth:
            self.max_depth = depth

    def _open(self) -> tuple[BagWriter, list[Connection]]:
        writer = BagWriter(self.path, self.storage, self.compression)
        writer.open()
        try:
            lib = self._library
            connections = [writer.add_connection(topic, msgtype, msgdef=lib.msgdef(msgtype),
                                                 rihs01=lib.rihs01(msgtype), serialization_format="cdr",
                                                 offered_qos_profiles=[offered])
                           for topic, msgtype, offered in self._specs]
        except BaseException:
            writer.abort()
            raise
        return writer, connections

    def _run(self) -> None:
        try:
            writer, connections = self._open()
        except BaseException as exc:  # noqa: BLE001 - handed to the constructor
            self._open_error = exc
            self._ready.set()
            return
        self._ready.set()
        next_flush = time.monotonic() + self.flush_period
        failed = False
        while True:
            try:
                item = self._queue.get(timeout=max(next_flush - time.monotonic(), 1e-3))
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            if failed:
                continue
            try:
                if item is not None:
                    index, log_ns, data = item
                    writer.write(connections[index], log_ns, data)
                    self.written[index] += 1
                if (now := time.monotonic()) >= next_flush:
                    if writer.flush():
                        took = time.monotonic() - now
                        self.flushes += 1
                        self.flush_seconds += took
                        self.flush_max = max(self.flush_max, took)
                    next_flush = time.monotonic() + self.flush_period
            except Exception as exc:  # noqa: BLE001 - disk full, ...: say so, drop the rest (counted)
                self.error = f"writing {self.path} failed: {exc!r}"
                self._accepting = False
                failed = True
                self._on_error(self.error)
        self._finish(writer)

    def _finish(self, writer: BagWriter) -> None:
        try:
            writer.set_custom_data("dvsa.recorder.max_queue_depth", str(self.max_depth))
            writer.set_custom_data("dvsa.recorder.received", str(sum(self.received)))
            writer.set_custom_data("dvsa.recorder.dropped", str(self.dropped))
            writer.set_custom_data("dvsa.recorder.compression", self.compression)
            writer.set_custom_data("dvsa.recorder.flushes", str(self.flushes))
            writer.set_custom_data("dvsa.recorder.flush_ms_mean", f"{1e3 * self.flush_seconds / max(self.flushes, 1):.3f}")
            writer.set_custom_data("dvsa.recorder.flush_ms_max", f"{1e3 * self.flush_max:.3f}")
            if self.error:
                writer.set_custom_data("dvsa.recorder.error", self.error)
            writer.close()
        except Exception as exc:  # noqa: BLE001
            self.error = f"closing {self.path} failed: {exc!r}"
            with suppress(Exception):
                writer.abort()
            self._on_error(self.error)

    def close(self, timeout: float = 30.0) -> dict[str, int]:
        """Stop accepting, drain the queue, close the bag (index, metadata.yaml); written counts.

        Raises
        ------
        BagWriteError : the queue was not drained within ``timeout`` [s] (the thread goes on closing).
        """
        if self._closed:
            return self.written_counts()
        self._accepting = False
        self._queue.put(_STOP)
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise BagWriteError(f"the bag writer did not drain its queue within {timeout:g} s "
                                f"({self._queue.qsize()} messages left)")
        self._closed = True
        return self.written_counts()

    def received_counts(self) -> dict[str, int]:
        """Messages queued per topic (full names), so far."""
        return dict(zip(self.topics, self.received))

    def written_counts(self) -> dict[str, int]:
        """Messages written to the bag per topic (full names), so far."""
        return dict(zip(self.topics, self.written))
