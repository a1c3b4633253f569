"""What a bag holds, as ``ros2 bag info`` tells it: files, storage, duration, topics with types and counts.

A closed bag is described from its ``metadata.yaml`` alone (rosbags' Reader: no message is read).
A bag cut short (no metadata, e.g. a recorder still writing or killed) is counted message by
message with the salvage reader of its storage kind (:data:`.readers.SALVAGE_READERS`), nothing
deserialized. Pure: no rclpy.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import BagReadError
from .readers import SALVAGE_READERS, SUFFIXES, locate


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int
    serialization: str = "cdr"


@dataclass(frozen=True)
class BagInfo:
    """``start_ns``/``end_ns``: first and last log time [ns since the epoch, 0 when empty]; sizes in bytes.

    ``complete`` False: the bag was not closed; the counts are those of what could be read
    (``reasons`` says where the read stopped).
    """

    folder: Path
    files: tuple[tuple[str, int], ...]
    storage: str
    start_ns: int
    end_ns: int
    topics: tuple[TopicInfo, ...]
    complete: bool = True
    compression: str = ""
    ros_distro: str = ""
    reasons: tuple[str, ...] = field(default_factory=tuple)

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    @property
    def messages(self) -> int:
        return sum(t.count for t in self.topics)

    @property
    def size(self) -> int:
        return sum(size for _, size in self.files)


def _files(folder: Path) -> tuple[tuple[str, int], ...]:
    found = sorted(f for suffix in SUFFIXES for f in folder.glob(f"*{suffix}"))
    return tuple((f.name, os.path.getsize(f)) for f in found)


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Describe the bag at ``path`` (a bag folder, a run folder holding ``bag/``, or the .mcap/.db3 file).

    Raises
    ------
    NotABagError : ``path`` is not a bag.
    BagReadError : neither its metadata nor its storage can be read.
    """
    folder, file = locate(path)
    files = _files(folder)
    reasons: list[str] = []
    if (folder / "metadata.yaml").is_file():
        import yaml
        from rosbags.rosbag2 import Reader

        try:
            meta = yaml.safe_load((folder / "metadata.yaml").read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
            with Reader(folder) as reader:
                topics = tuple(TopicInfo(c.topic, c.msgtype, c.msgcount, getattr(c.ext, "serialization_format", "cdr"))
                               for c in sorted(reader.connections, key=lambda c: c.topic))
                # As ros2 bag info: start and duration from the metadata (rosbags' end_time is the last + 1 ns).
                start = int(meta["starting_time"]["nanoseconds_since_epoch"]) if reader.message_count else 0
                end = start + int(meta["duration"]["nanoseconds"]) if reader.message_count else 0
                return BagInfo(folder, files, str(meta.get("storage_identifier", "?")), start, end, topics,
                               compression=reader.compression_format or "", ros_distro=reader.ros_distro or "")
        except Exception as exc:  # noqa: BLE001 - unreadable metadata: count what the storage holds
            reasons.append(f"metadata.yaml present but unreadable ({exc})")
    else:
        reasons.append("metadata.yaml missing: the recorder did not close the bag (still recording, or killed)")
    if file is None:
        raise BagReadError(f"{str(folder)!r}: metadata.yaml names no readable storage and no .mcap/.db3 is there")
    kind = SUFFIXES[file.suffix]
    counts: dict[tuple[str, str], int] = {}
    start = end = 0
    try:
        for topic, msgtype, log_ns, _ in SALVAGE_READERS[kind](file, decoded=frozenset()).messages(reasons):
            counts[topic, msgtype] = counts.get((topic, msgtype), 0) + 1
            start = log_ns if not start else min(start, log_ns)
            end = max(end, log_ns)
    except Exception as exc:  # noqa: BLE001
        raise BagReadError(f"{str(file)!r} cannot be read: {exc}") from exc
    topics = tuple(TopicInfo(t, m, n) for (t, m), n in sorted(counts.items()))
    return BagInfo(folder, files, kind, start, end, topics, complete=False, reasons=tuple(reasons))
