"""``recorder``: every graph topic, as serialized CDR, into a rosbag2 (MCAP by default); publishes nothing.

Parameter ``compression`` (``none``, ``zstd_fast``, ``zstd_small``: rosbag2's MCAP storage presets,
:data:`~dvsa_bringup.bag.writer.COMPRESSIONS`) compresses the MCAP chunks; every reader of the
project and any MCAP reader read them as they are.

An adapter: raw subscriptions hand the CDR bytes and the receive time to :class:`ThreadedBagWriter`,
which owns the bag (it flushes every ``flush_period`` s: a SIGKILL loses at most that plus the queue).
The bag folder is :func:`~dvsa_bringup.runs.resolve_output`'s. A message's log time is its receive
time [ns since the epoch, system clock], read in the callback as ``ros2 bag record`` does
(``MessageInfo.received_timestamp`` would crash the 7.1.6 EventsExecutor: ``SystemError``).

Every publisher is recorded whatever durability it offers, as ``ros2 bag record`` adapts its
request to the offers (rosbag2_transport ``adapt_request_to_offers``). rosbag2 picks one
durability when the first publishers appear; we subscribe twice instead, as the controllers do
(``dvsa_control.loop``): a VOLATILE subscription matches every publisher, latched or not, and a
TRANSIENT_LOCAL one gets what a latched publisher sent before we matched. No re-subscription, so
no gap while publishers come and go, and no dependence on who is discovered first. The two
deliveries of one latched message are paired and one is dropped. The topic table, the
subscriptions' profiles, the twin filter and the publisher QoS check are :mod:`dvsa_bringup.recording`'s.
"""
from __future__ import annotations

import sys
import time
from typing import Any, Callable

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from dvsa_common import names
from dvsa_common.rosutil import declare, run_node

from .bag import TypeLibrary
from .bag.writer import COMPRESSIONS, STORAGES, ThreadedBagWriter, to_bag_qos
from .recording import TOPICS, TwinFilter, closing_line, qos_mismatches, subscriptions
from .runs import resolve_output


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
        compression = declare(self, "compression", "none", "MCAP chunk compression (sqlite3: none only); "
                              + "; ".join(f"{c.name}: {c.meaning}" for c in COMPRESSIONS.values()),
                              choices=tuple(COMPRESSIONS))
        self.bag_path = resolve_output(output, runs_dir, suffix)
        connections = [(self.resolve_topic_name(spec.name), spec.msgtype, to_bag_qos(spec.offered)) for spec in TOPICS]
        self.writer = ThreadedBagWriter(self.bag_path, connections, TypeLibrary.for_graph(), storage, flush_period,
                                        on_error=lambda msg: self.get_logger().error(msg), compression=compression)
        try:
            self._subs = []
            for i, spec in enumerate(TOPICS):
                twins = TwinFilter() if spec.latched else None  # one per topic: it takes both durabilities
                for profile, latched in subscriptions(spec):
                    # A volatile publisher cannot match the transient-local twin, by design (the volatile
                    # one takes it): rclpy would warn "incompatible QoS" for each, so it is taken silently.
                    events = SubscriptionEventCallbacks(incompatible_qos=lambda _event: None) if latched else None
                    self._subs.append(self.create_subscription(spec.msg_class, spec.name,
                                                               self._callback(i, twins, bool(latched)), profile,
                                                               raw=True, event_callbacks=events))
        except BaseException:
            self.writer.close()  # leave a complete (empty) bag, not an open one
            raise
        self._closed = False
        self._checked: set[int] = set()
        self.create_timer(1.0, self._check_publisher_qos)
        self.get_logger().info(f"recording {len(TOPICS)} topics to {self.bag_path} ({storage}, compression "
                               f"{compression}, flush every {flush_period:g} s)")

    def _callback(self, index: int, twins: TwinFilter | None = None, latched: bool = False) -> Callable[[bytes], None]:
        put, now = self.writer.put, time.time_ns
        if twins is None:
            def on_message(data: bytes) -> None:
                put(index, now(), data)
            return on_message

        def on_either(data: bytes) -> None:
            if twins.keep(data, latched, time.monotonic()):
                put(index, now(), data)

        return on_either

    def _check_publisher_qos(self) -> None:
        """Warn once per topic if a publisher's QoS differs from the bag's metadata (:func:`qos_mismatches`)."""
        for i, spec in enumerate(TOPICS):
            infos = [] if i in self._checked else self.get_publishers_info_by_topic(self.resolve_topic_name(spec.name))
            if not infos:
                continue
            self._checked.add(i)
            for line in qos_mismatches(spec, infos):
                self.get_logger().warning(line)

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
        self._say(closing_line(self.bag_path, self.writer.close(), self.writer))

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
