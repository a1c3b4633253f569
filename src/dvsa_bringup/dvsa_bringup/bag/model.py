"""The data model of a recorded run: one array dataclass per topic, :class:`Run`, and the collector.

Time: ``stamp_ns`` are header stamps and ``log_ns`` receive times [ns since the epoch, int64];
``t`` is ``(stamp_ns - run.t0_ns) / 1e9`` [s], with ``t0_ns`` the first joint state's stamp.
Two-column arrays are ordered as :data:`dvsa_sim.model.JOINTS` ([motor, load]). Pure: no rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dvsa_common import names
from dvsa_common.stamps import to_ns
from dvsa_sim.model import JOINTS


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

Message = tuple[str, str, int, Any]  # topic, msgtype, log time [ns], decoded message (None: not decoded)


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


class Collector:
    """Accumulates decoded messages per topic (:meth:`add`), then builds the :class:`Run` (:meth:`build`)."""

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
        """Count one message of topic ``name``; keep its values if it was decoded (``msg`` not None)."""
        self.counts[name] = self.counts.get(name, 0) + 1
        first, last = self.log_range.get(name, (log_ns, log_ns))
        self.log_range[name] = (min(first, log_ns), max(last, log_ns))
        self.types[name] = msgtype
        if msg is None:
            return
        if name in self.joint:
            n = list(msg.name)
            self.joint[name].append((to_ns(msg.header.stamp), log_ns, _ordered(n, msg.position),
                                     _ordered(n, msg.velocity), _ordered(n, msg.effort)))
        elif name == ACTUATOR_STATE:
            g = lambda f, d=0: getattr(msg, f, d)  # noqa: E731 - older bags may lack a field
            self.actuator.append((
                to_ns(msg.header.stamp), log_ns, int(msg.bits), float(g("k_eq", np.nan)),
                float(g("deflection", np.nan)), float(g("spring_torque", np.nan)),
                tuple(float(x) for x in np.asarray(g("engage_deflection", (np.nan,) * 3)).reshape(-1)[:3]),
                bool(g("motor_clamped", False)), bool(g("load_clamped", False)),
                bool(g("watchdog_tripped", False)), int(g("step")), int(g("late_steps")),
                int(g("skipped_steps")), int(g("rejected_commands"))))
        elif name == CLUTCH_STATE:
            schedule = tuple((to_ns(s), int(b)) for s, b in zip(getattr(msg, "schedule_stamps", ()),
                                                                getattr(msg, "schedule_bits", ())))
            self.clutch.append(ClutchMessage(log_ns, to_ns(msg.stamp), int(msg.bits),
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
                "log_ns": log_ns, "stamp_ns": to_ns(msg.header.stamp), "joint_names": list(msg.joint_names),
                "points": [{"time_from_start": to_ns(p.time_from_start) * 1e-9,
                            "positions": [float(x) for x in p.positions],
                            "velocities": [float(x) for x in p.velocities],
                            "accelerations": [float(x) for x in p.accelerations]} for p in msg.points]})

    def build(self, path: Path, storage: str, truncated: bool, reasons: list[str],
              custom_data: dict[str, str]) -> Run:
        """The :class:`Run`: joint and actuator states de-duplicated per stamp (the last copy kept)."""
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
            out[key + "_ns"] = to_ns(value)
        elif hasattr(value, "__dataclass_fields__"):
            out[key] = _plain(value)
        elif isinstance(value, np.ndarray):
            out[key] = value.tolist()
        elif isinstance(value, (np.generic,)):
            out[key] = value.item()
        else:
            out[key] = value
    return out
