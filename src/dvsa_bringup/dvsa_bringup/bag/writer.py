"""Writing a rosbag2 that survives a SIGKILL up to its last flush: one writer thread, one flush per storage.

:class:`ThreadedBagWriter` is the recorder's writer: callbacks :meth:`~ThreadedBagWriter.put` raw CDR
bytes on a queue (never blocking), one thread owns a rosbags :class:`BagWriter` and flushes it every
``flush_period`` seconds. It is a context manager; its constructor returns only with the bag open
(or raises, leaving nothing open), and :meth:`~ThreadedBagWriter.close` drains the queue and writes
the index and ``metadata.yaml``.

Flushing is per storage, behind one protocol (:class:`FlushingStorage`: rosbags' ``StorageWriter``
plus ``flush()``), registered with rosbags' ``Writer`` through its ``STORAGE_PLUGINS`` table:

- :class:`McapStorage` writes MCAP with the ``mcap`` library's writer, whose public ``flush()``
  closes the open chunk and flushes the file (rosbags' own MCAP writer has no public flush);
- :class:`Sqlite3Storage` is rosbags' sqlite3 storage plus a commit (rosbags commits only at close).
"""
from __future__ import annotations

import queue
import threading
import time
from contextlib import suppress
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


class McapStorage:
    """rosbag2 MCAP (profile ``ros2``, ``ros2msg`` schemas, ``cdr`` channels), written by ``mcap.writer``.

    The file is what rosbags' own MCAP storage writes (1 MiB uncompressed chunks, summary, the
    ``rosbag2`` metadata record), with chunk CRCs; :meth:`flush` is ``mcap``'s public ``flush()``.
    """

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        from mcap.writer import CompressionType, Writer as McapWriter

        if compression != CompressionMode.NONE:
            raise WriterOptionError(f"the recorder writes uncompressed MCAP, got compression {compression.name}")
        self.path = path / f"{path.name}.mcap"
        self._file = self.path.open("xb")
        self._mcap = McapWriter(self._file, chunk_size=1 << 20, compression=CompressionType.NONE)
        self._mcap.start(profile="ros2", library=f"dvsa on mcap-{version('mcap')}, rosbags-{version('rosbags')}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}  # rosbags connection id -> MCAP channel id
        self._unflushed = 0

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

    def flush(self) -> bool:
        if not self._unflushed:
            return False
        self._mcap.flush()
        self._unflushed = 0
        return True

    def close(self, version: int, metadata: str) -> None:
        self._mcap.flush()  # the last chunk before the metadata record, as rosbag2 orders them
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
    """rosbags' ``Writer`` (metadata.yaml, connections, custom data) on the flushing storages."""

    STORAGE_PLUGINS = {plugin: cls for plugin, cls in STORAGES.values()}

    def __init__(self, path: Path | str, storage: str = "mcap") -> None:
        if storage not in STORAGES:
            raise WriterOptionError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        super().__init__(path, version=9, storage_plugin=STORAGES[storage][0])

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

    Raises
    ------
    WriterOptionError : unknown ``storage`` or ``flush_period`` not > 0.
    BagWriteError : the bag could not be opened within ``open_timeout`` (it is then closed empty).
    rosbags.rosbag2.WriterError : ``path`` exists already.
    """

    def __init__(self, path: Path, topics: Sequence[tuple[str, str, Qos]], library: TypeLibrary,
                 storage: str = "mcap", flush_period: float = 0.5,
                 on_error: Callable[[str], None] | None = None, open_timeout: float = 30.0) -> None:
        if storage not in STORAGES:
            raise WriterOptionError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        if not flush_period > 0:
            raise WriterOptionError(f"flush_period must be > 0 s, got {flush_period!r}")
        self.path = Path(path)
        self.storage = storage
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
        writer = BagWriter(self.path, self.storage)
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
                if time.monotonic() >= next_flush:
                    if writer.flush():
                        self.flushes += 1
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
