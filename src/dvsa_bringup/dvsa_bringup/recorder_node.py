"""``recorder``: every graph topic, as serialized CDR, into a rosbag2 (MCAP by default).

The callbacks take the raw CDR bytes (``raw=True``: no deserialization) and the wall-clock receive
time, and put them on a queue; one writer thread owns the ``rosbags`` writer. Nothing is published.

Time stamps: a message's log time in the bag is its receive time [ns since the epoch, system clock],
read in the callback, as ``ros2 bag record`` does; header stamps stay inside the messages.
(``MessageInfo.received_timestamp`` would be the middleware's receive time, but a two-argument
callback crashes the 7.1.6 EventsExecutor with ``SystemError: null argument to internal routine``.)

Crash safety: the writer thread closes an MCAP chunk (and flushes the file) every
``flush_period`` seconds, so a SIGKILL loses at most that much plus the queue; with ``sqlite3``
it commits at the same period (rosbags alone commits only at close).

Output: ``output`` names the bag folder; it must not exist (a bag is never overwritten). Left
empty, the bag goes to ``<runs_dir>/<UTC time>_<suffix>/bag``, and a clash with an existing run
folder of the same second gets ``-2``, ``-3``, ... appended (generated names never fail).
"""
from __future__ import annotations

import datetime as _dt
import queue
import re
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from dvsa_interfaces.msg import ActuatorState, ClutchState, IdentificationResult
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from dvsa_common import names, qos
from dvsa_common.rosutil import declare, run_node

from .bag import TypeLibrary
from .errors import OutputExistsError, UnsafeNameError

# rmw's "infinite" duration as ros2 bag writes it in metadata.yaml (RMW_DURATION_INFINITE).
INFINITE = QosTime(9223372036, 854775807)
SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


@dataclass(frozen=True)
class TopicSpec:
    """One recorded topic: name relative to ``/dvsa``, ROS type, subscription QoS, publishers' QoS."""

    name: str
    msgtype: str
    msg_class: type
    subscribe: QoSProfile
    offered: QoSProfile


# Subscriptions are at least as deep as the publishers (STREAM: reliable, 1000 deep; no loss at
# 1 kHz, notes/ros-on-pip.md); ``offered`` is what each publisher offers, for ros2 bag play.
TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(names.JOINT_STATES, "sensor_msgs/msg/JointState", JointState, qos.STREAM, qos.STREAM),
    TopicSpec(names.TORQUE_COMMAND, "sensor_msgs/msg/JointState", JointState, qos.STREAM, qos.STREAM),
    TopicSpec(names.ACTUATOR_STATE, "dvsa_interfaces/msg/ActuatorState", ActuatorState, qos.STREAM, qos.STREAM),
    TopicSpec(names.CLUTCH_STATE, "dvsa_interfaces/msg/ClutchState", ClutchState, qos.LATCHED, qos.LATCHED),
    TopicSpec(names.DESIRED, "sensor_msgs/msg/JointState", JointState, qos.STREAM, qos.STREAM),
    TopicSpec(names.REFERENCE, "trajectory_msgs/msg/JointTrajectory", JointTrajectory, qos.LATCHED, qos.LATCHED),
    TopicSpec(names.IDENTIFICATION, "dvsa_interfaces/msg/IdentificationResult", IdentificationResult,
              qos.RESULTS, qos.RESULTS),
    TopicSpec(names.DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", DiagnosticArray, qos.DIAGNOSTICS,
              qos.DIAGNOSTICS),
    TopicSpec(names.CLOCK, "rosgraph_msgs/msg/Clock", Clock,
              QoSProfile(history=qos.CLOCK.history, depth=1000, reliability=qos.CLOCK.reliability,
                         durability=qos.CLOCK.durability), qos.CLOCK),
)


# -- QoS as ros2 bag writes it -----------------------------------------------------------------------
def _duration(ns: int) -> QosTime:
    """rclpy's 0 ("unspecified") is the rmw default, infinite; anything else as sec/nsec."""
    return INFINITE if ns == 0 else QosTime(*divmod(int(ns), 1_000_000_000))


def to_bag_qos(profile: QoSProfile) -> Qos:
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


# -- where the bag goes ----------------------------------------------------------------------------
def check_name(value: str, what: str) -> str:
    """Return ``value`` if it is a plain file name (letters, digits, ``_.-``, no leading dot)."""
    if not SAFE_NAME.match(value):
        raise UnsafeNameError(f"{what} {value!r} must be a plain name of letters, digits and '_.-' "
                              "(no '/', no leading '.'), so the bag stays inside the runs folder")
    return value


def resolve_output(output: str, runs_dir: str, suffix: str, now: _dt.datetime | None = None) -> Path:
    """The bag folder to create: ``output`` if given (must not exist), else a fresh run folder.

    Parameters
    ----------
    output : explicit bag folder; empty for the default.
    runs_dir : folder holding the run folders (default layout ``runs/<UTC time>_<suffix>/bag``).
    suffix : the run folder's name after the time stamp.
    now : the time used in the default name (UTC; ``datetime.now(timezone.utc)`` if None).
    """
    if output:
        path = Path(output).expanduser()
        if path.exists():
            raise OutputExistsError(f"output {str(path)!r} exists already: a bag is never overwritten; "
                                    "give a new folder (it is created, with its parents)")
        return path
    check_name(suffix, "suffix")
    stamp = (now or _dt.datetime.now(_dt.timezone.utc)).strftime("%Y%m%dT%H%M%SZ")
    base = Path(runs_dir).expanduser()
    run = base / f"{stamp}_{suffix}"
    n = 2
    while run.exists():
        run = base / f"{stamp}_{suffix}-{n}"
        n += 1
    return run / "bag"


# -- the writer thread -----------------------------------------------------------------------------
_STOP = object()


class ThreadedBagWriter:
    """A rosbags ``Writer`` owned by one thread and fed by an unbounded queue (never blocks a caller).

    The thread opens, writes, flushes and closes the bag (sqlite3 objects must stay in the thread
    that made them). The constructor returns once the bag is open, or raises why it could not be.

    Parameters
    ----------
    path : bag folder to create (must not exist).
    topics : (full topic name, msgtype, offered Qos) per connection, in connection order.
    library : message definitions of every type (embedded in the bag).
    storage : ``mcap`` or ``sqlite3``.
    flush_period : seconds between chunk closes / commits (bounds what a SIGKILL loses).
    on_error : called with a message if the writer thread fails (the rest is then dropped, counted).
    """

    def __init__(self, path: Path, topics: Sequence[tuple[str, str, Qos]], library: TypeLibrary,
                 storage: str = "mcap", flush_period: float = 0.5,
                 on_error: Callable[[str], None] | None = None, open_timeout: float = 30.0) -> None:
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        if not flush_period > 0:
            raise ValueError(f"flush_period must be > 0 s, got {flush_period!r}")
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
            raise TimeoutError(f"opening {self.path} took more than {open_timeout:g} s")
        if self._open_error is not None:
            raise self._open_error
        self._accepting = True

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

    def _open(self) -> tuple[Writer, list[Any]]:
        writer = Writer(self.path, version=9, storage_plugin=STORAGES[self.storage])
        writer.open()
        lib = self._library
        connections = [writer.add_connection(topic, msgtype, msgdef=lib.msgdef(msgtype), rihs01=lib.rihs01(msgtype),
                                             serialization_format="cdr", offered_qos_profiles=[offered])
                       for topic, msgtype, offered in self._specs]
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
        pending = False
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
                    pending = True
                if time.monotonic() >= next_flush:
                    if pending:
                        self._flush(writer)
                        pending = False
                    next_flush = time.monotonic() + self.flush_period
            except Exception as exc:  # noqa: BLE001 - disk full, ...: say so, drop the rest (counted)
                self.error = f"writing {self.path} failed: {exc!r}"
                self._accepting = False
                failed = True
                self._on_error(self.error)
        self._finish(writer)

    def _flush(self, writer: Writer) -> None:
        """Make what was written so far survive a SIGKILL (rosbags 0.11 storage internals)."""
        storage = writer.storage
        if hasattr(storage, "close_chunk") and getattr(storage, "chunk", None) is not None:
            if storage.chunk.msgs:  # an MCAP chunk with messages: close it, write it out
                storage.close_chunk()
                storage.bio.flush()
                self.flushes += 1
        elif hasattr(storage, "conn"):  # sqlite3
            storage.conn.commit()
            self.flushes += 1

    def _finish(self, writer: Writer) -> None:
        try:
            writer.set_custom_data("dvsa.recorder.max_queue_depth", str(self.max_depth))
            writer.set_custom_data("dvsa.recorder.received", str(sum(self.received)))
            writer.set_custom_data("dvsa.recorder.dropped", str(self.dropped))
            if self.error:
                writer.set_custom_data("dvsa.recorder.error", self.error)
            writer.close()
        except Exception as exc:  # noqa: BLE001
            self.error = f"closing {self.path} failed: {exc!r}"
            self._on_error(self.error)

    def close(self, timeout: float = 30.0) -> dict[str, int]:
        """Stop accepting, drain the queue, close the bag (index, metadata.yaml); written counts."""
        if self._closed:
            return self.written_counts()
        self._accepting = False
        self._queue.put(_STOP)
        self._thread.join(timeout)
        if self._thread.is_alive():
            raise TimeoutError(f"the bag writer did not drain its queue within {timeout:g} s "
                               f"({self._queue.qsize()} messages left)")
        self._closed = True
        return self.written_counts()

    def received_counts(self) -> dict[str, int]:
        return dict(zip(self.topics, self.received))

    def written_counts(self) -> dict[str, int]:
        return dict(zip(self.topics, self.written))


# -- the node --------------------------------------------------------------------------------------
class RecorderNode(Node):
    """Subscribes raw to every graph topic and writes them to a rosbag2; publishes nothing."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", names.NAMESPACE)
        super().__init__(names.RECORDER, **kwargs)
        output = declare(self, "output", "", "bag folder to create (must not exist); empty: "
                         "<runs_dir>/<UTC time>_<suffix>/bag")
        runs_dir = declare(self, "runs_dir", "runs", "folder of the run folders when output is empty")
        suffix = declare(self, "suffix", "run", "run folder name after the UTC time (letters, digits, _.-)")
        storage = declare(self, "storage", "mcap", "bag storage", choices=tuple(STORAGES))
        flush_period = declare(self, "flush_period", 0.5, "seconds between chunk closes/commits: "
                               "at most this much is lost on SIGKILL", minimum=0.01, maximum=60.0)
        self.bag_path = resolve_output(output, runs_dir, suffix)
        library = TypeLibrary.for_graph()
        resolved = [self.resolve_topic_name(spec.name) for spec in TOPICS]
        self.writer = ThreadedBagWriter(
            self.bag_path, [(name, spec.msgtype, to_bag_qos(spec.offered)) for name, spec in zip(resolved, TOPICS)],
            library, storage, flush_period, on_error=lambda msg: self.get_logger().error(msg))
        try:
            self._subs = [self.create_subscription(spec.msg_class, spec.name, self._callback(i), spec.subscribe,
                                                   raw=True) for i, spec in enumerate(TOPICS)]
        except BaseException:
            self.writer.close()  # leave a complete (empty) bag, not an open one
            raise
        self._closed = False
        self._checked: set[int] = set()
        self.create_timer(1.0, self._check_publisher_qos)
        self.get_logger().info(f"recording {len(TOPICS)} topics to {self.bag_path} ({storage}, "
                               f"flush every {flush_period:g} s)")

    def _callback(self, index: int) -> Callable[[bytes], None]:
        put = self.writer.put
        now = time.time_ns

        def on_message(data: bytes) -> None:
            put(index, now(), data)

        return on_message

    def _check_publisher_qos(self) -> None:
        """Warn once per topic if a publisher's reliability or durability differs from the bag's metadata.

        Discovery reports only those two (history and depth come back UNKNOWN/0), so only they are compared.
        """
        for i, spec in enumerate(TOPICS):
            if i in self._checked:
                continue
            infos = self.get_publishers_info_by_topic(self.resolve_topic_name(spec.name))
            if not infos:
                continue
            self._checked.add(i)
            want = (spec.offered.reliability, spec.offered.durability)
            for info in infos:
                got = (info.qos_profile.reliability, info.qos_profile.durability)
                if got != want:
                    self.get_logger().warning(
                        f"{spec.name}: {info.node_namespace}/{info.node_name} offers {got[0].name}/{got[1].name}, "
                        f"the bag's metadata says {want[0].name}/{want[1].name}")

    def counts(self) -> dict[str, int]:
        """Messages received per topic (full names), so far."""
        return self.writer.received_counts()

    def written_counts(self) -> dict[str, int]:
        """Messages written to the bag per topic (full names), so far."""
        return self.writer.written_counts()

    @property
    def max_queue_depth(self) -> int:
        return self.writer.max_depth

    def close(self) -> None:
        """Drain the queue, close the bag and log the counts (idempotent)."""
        if self._closed:
            return
        self._closed = True
        written = self.writer.close()
        total = sum(written.values())
        per_topic = ", ".join(f"{t} {n}" for t, n in written.items())
        self._say(f"closed {self.bag_path}: {total} messages ({per_topic}); max queue depth "
                  f"{self.writer.max_depth}, dropped {self.writer.dropped}, {self.writer.flushes} flushes")

    def _say(self, text: str) -> None:
        """Log ``text``; after SIGINT/SIGTERM the context is gone and rosout with it: print it instead."""
        if self.context.ok():
            self.get_logger().info(text)
        else:
            print(f"[INFO] [{time.time():.9f}] [{self.get_namespace().strip('/')}.{self.get_name()}]: {text}",
                  file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    return run_node(RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
