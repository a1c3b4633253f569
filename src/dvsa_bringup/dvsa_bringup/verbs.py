"""The shell verbs' pure part: what their arguments mean and how their answers read (no rclpy).

The ROS side (:mod:`dvsa_bringup.shell`) turns these into requests and messages, and messages
back into the duck-typed objects read here (anything with the fields of the ROS message), so
each function is tested without a graph. Angles on the command line are degrees, as in the
scenario files; messages carry radians.
"""
from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import yaml
from dvsa_common.config import Lined, read_yaml
from dvsa_common.errors import ConfigError
from dvsa_control.errors import TrajectoryError
from dvsa_control.trajectory import CubicTrajectory
from dvsa_sim.model import JOINTS, bits_label

from .bag.info import BagInfo

# Exit codes of every verb.
EXIT_DONE, EXIT_REFUSED, EXIT_USAGE, EXIT_NO_GRAPH = 0, 1, 2, 3


class VerbError(Exception):
    """A verb that did not do what was asked; ``code`` is its exit code."""

    code = EXIT_REFUSED


class Refused(VerbError):
    """The node (or, for a reference, the controllers' own rule) refused: the message is its reason."""


class VerbUsageError(VerbError, ValueError):
    """Bad command-line input or file: the message says what is valid."""

    code = EXIT_USAGE


class NoGraph(VerbError):
    """Nothing on the domain served what the verb needs within its bounded wait."""

    code = EXIT_NO_GRAPH


def no_graph(what: str, timeout: float, domain: str, discovery: str) -> NoGraph:
    """The error for ``what`` (a service, topic or node) not seen within ``timeout`` [s] on ``domain``."""
    return NoGraph(f"no graph on ROS_DOMAIN_ID {domain} (discovery {discovery}): {what} not seen within "
                   f"{timeout:g} s. Is `dvsa up` (or the node) running with this ROS_DOMAIN_ID? A loaded host "
                   "can take a few seconds to discover: --timeout S waits longer; --network for another host.")


# -- stiffness ------------------------------------------------------------------------------------
def check_bits_field(bits: int) -> int:
    """``bits`` if it fits the services' uint8 field; the clutch manager itself says 0..7 (its reason)."""
    if not 0 <= bits <= 255:
        raise VerbUsageError(f"bits {bits}: must be 0..7 (the three springs as a 3-bit number)")
    return bits


def parse_switch(text: str) -> tuple[float, int]:
    """``"BITS@TIME"`` -> (time [s], bits), e.g. ``"7@2.5"`` -> (2.5, 7)."""
    bits, at, time = text.partition("@")
    try:
        if not at:
            raise ValueError
        return float(time), check_bits_field(int(bits))
    except ValueError:
        raise VerbUsageError(f"switch {text!r}: expected BITS@TIME, e.g. 7@2.5 (bits 0..7 at 2.5 s)") from None


EPOCH_STAMP_S = 1e9  # s: a stamp past 2001 is the system clock of a realtime graph; lockstep's start at 0


def graph_now(newest_state_s: float, system_now_s: float) -> float:
    """The time [s] the clutch manager calls now, from the plant's newest state stamp [s]: a realtime
    graph runs on the system clock (a plant behind its deadlines publishes older stamps), a lockstep
    graph on the plant's ``/clock``, which its newest state carries."""
    return system_now_s if newest_state_s > EPOCH_STAMP_S else newest_state_s


def schedule(specs: Sequence[str], now: float | None = None) -> tuple[list[float], list[int]]:
    """The ``times`` [s on the graph clock] and ``bits`` of ScheduleStiffness for ``specs``.

    ``now``: the graph time [s] the times are relative to (None: they are absolute). Their order
    is kept: the clutch manager refuses an unsorted or past schedule, with its reason.
    """
    if not specs:
        raise VerbUsageError("give at least one switch BITS@TIME")
    switches = [parse_switch(s) for s in specs]
    offset = 0.0 if now is None else now
    return [t + offset for t, _ in switches], [b for _, b in switches]


# -- reference --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Stamp:
    """builtin_interfaces Time or Duration."""

    sec: int = 0
    nanosec: int = 0

    @classmethod
    def of(cls, seconds: float) -> "Stamp":
        sec, nanosec = divmod(int(round(seconds * 1e9)), 1_000_000_000)
        return cls(sec, nanosec)

    @property
    def seconds(self) -> float:
        return self.sec + self.nanosec * 1e-9


@dataclass(frozen=True)
class Point:
    positions: tuple[float, ...]
    velocities: tuple[float, ...] = ()
    time_from_start: Stamp = field(default_factory=Stamp)


@dataclass(frozen=True)
class Header:
    stamp: Stamp = field(default_factory=Stamp)


@dataclass(frozen=True)
class Trajectory:
    """A trajectory_msgs/JointTrajectory as plain data (radians, seconds); ``header.stamp`` 0: start at once."""

    joint_names: tuple[str, ...]
    points: tuple[Point, ...]
    header: Header = field(default_factory=Header)

    def check(self) -> CubicTrajectory:
        """The trajectory the controllers would follow, or Refused with the reason they would give
        (the same rule: :meth:`CubicTrajectory.from_message`)."""
        try:
            return CubicTrajectory.from_message(self)
        except TrajectoryError as exc:
            raise Refused(f"the controllers refuse this reference: {exc}; not sent") from None

    def describe(self) -> str:
        start = self.header.stamp.seconds
        when = f"from t = {start:.3f} s" if start else "from the next joint state"
        if len(self.points) == 1 and self.points[0].time_from_start.seconds > 0:
            p = self.points[0]
            to = ", ".join(f"{j} {math.degrees(q):.3f} deg" for j, q in zip(self.joint_names, p.positions))
            return f"{to} in {p.time_from_start.seconds:g} s (a cubic from the measured state), {when}"
        return f"{len(self.points)} points over {self.points[-1].time_from_start.seconds:g} s, {when}"


def move_to(motor_deg: float, load_deg: float, over: float) -> Trajectory:
    """One point: both joints to these angles [deg] ``over`` seconds from the next joint state,
    a cubic from where they are (docs/topics.md, reference)."""
    if not over > 0:
        raise VerbUsageError(f"--over {over:g}: must be > 0 s (the move's duration; 0 would be a step)")
    point = Point((math.radians(motor_deg), math.radians(load_deg)), (0.0, 0.0), Stamp.of(over))
    return Trajectory(JOINTS, (point,))


def _keys(value: Any, allowed: Sequence[str], where: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise VerbUsageError(f"{where}: expected a mapping with keys {', '.join(allowed)}, got {value!r}")
    unknown = [k for k in value if k not in allowed]
    if unknown:
        line = f" (line {value.line_of(unknown[0])})" if isinstance(value, Lined) else ""
        raise VerbUsageError(f"{where}: unknown key {unknown[0]!r}{line}; valid: {', '.join(allowed)}")
    return value


def _stamp(value: Any, where: str) -> Stamp:
    """``{sec, nanosec}`` as in ROS YAML, or a number of seconds."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return Stamp.of(float(value))
    v = _keys(value, ("sec", "nanosec"), where)
    sec, nanosec = v.get("sec", 0), v.get("nanosec", 0)
    if not all(isinstance(x, int) and not isinstance(x, bool) for x in (sec, nanosec)):
        raise VerbUsageError(f"{where}: sec and nanosec must be integers, got {dict(v)!r} (or give seconds: 1.5)")
    return Stamp(sec, nanosec)


def _numbers(value: Any, where: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)):
        raise VerbUsageError(f"{where}: expected a list of numbers, got {value!r}")
    try:
        return tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise VerbUsageError(f"{where}: expected numbers, got {value!r}") from None


def trajectory_file(path: str) -> Trajectory:
    """:func:`trajectory` of a YAML file, read by the project's loader (its errors name the line)."""
    try:
        data = read_yaml(path, lined=True, what="reference file")
    except ConfigError as exc:
        raise VerbUsageError(str(exc)) from None
    return trajectory(data, path)


def trajectory_text(text: str, source: str) -> Trajectory:
    """:func:`trajectory` of YAML text (e.g. stdin)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise VerbUsageError(f"{source}: invalid YAML: {exc}") from None
    return trajectory(data, source)


def trajectory(data: Any, source: str) -> Trajectory:
    """A JointTrajectory from YAML data as ``ros2 topic pub`` takes it (rad, ``time_from_start:
    {sec, nanosec}`` or seconds; ``header.stamp`` optional). Wrong keys or values: VerbUsageError
    naming ``source`` and the key."""
    top = _keys(data, ("header", "joint_names", "points"), source)
    header = _keys(top.get("header") or {}, ("stamp", "frame_id"), f"{source}: header")
    names = top.get("joint_names", [])
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise VerbUsageError(f"{source}: joint_names must be a list of names, e.g. [motor, load]")
    points = top.get("points", [])
    if not isinstance(points, list):
        raise VerbUsageError(f"{source}: points must be a list")
    out = []
    for i, p in enumerate(points):
        where = f"{source}: points[{i}]"
        p = _keys(p, ("positions", "velocities", "accelerations", "effort", "time_from_start"), where)
        out.append(Point(_numbers(p.get("positions", []), f"{where}.positions"),
                         _numbers(p.get("velocities", []), f"{where}.velocities"),
                         _stamp(p.get("time_from_start", 0), f"{where}.time_from_start")))
    return Trajectory(tuple(names), tuple(out), Header(_stamp(header.get("stamp", 0), f"{source}: header.stamp")))


# -- state ------------------------------------------------------------------------------------------
def format_stamp(ns: int) -> str:
    """A graph time for people: lockstep's seconds from 0, or realtime's epoch time as UTC clock time."""
    if ns > EPOCH_STAMP_S * 1e9:  # the system clock of a realtime graph
        t = _dt.datetime.fromtimestamp(ns / 1e9, _dt.timezone.utc)
        return t.strftime("%H:%M:%S.") + f"{t.microsecond // 1000:03d} UTC"
    return f"{ns * 1e-9:.3f} s"


def stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def by_joint(msg: Any, what: str) -> list[float]:
    """``msg.<what>`` of a JointState as [motor, load] by its names (NaN where absent)."""
    values, names = list(getattr(msg, what)), list(msg.name)
    return [float(values[names.index(j)]) if j in names and names.index(j) < len(values) else math.nan
            for j in JOINTS]


def _clamped(act: Any) -> str:
    return ", ".join(j for j, c in zip(JOINTS, (act.motor_clamped, act.load_clamped)) if c) or "none"


def state_text(js: Any, act: Any, desired: Any | None) -> str:
    """The newest joint_states, actuator_state and controller/desired as a block of lines."""
    q, v, tau = (by_joint(js, w) for w in ("position", "velocity", "effort"))
    qd = by_joint(desired, "position") if desired is not None else [math.nan] * 2
    lines = [f"graph time {format_stamp(stamp_ns(js))} (plant step {act.step})",
             f"{'joint':<6}{'angle [deg]':>13}{'velocity [deg/s]':>18}{'torque [N*m]':>15}{'desired [deg]':>15}"]
    for i, (j, torque) in enumerate(zip(JOINTS, ("T_in", "T_ext"))):
        lines.append(f"{j:<6}{math.degrees(q[i]):>13.3f}{math.degrees(v[i]):>18.3f}{tau[i]:>9.3f} {torque:<5}"
                     f"{math.degrees(qd[i]):>15.3f}")
    lines.append(f"bits {act.bits} ({bits_label(act.bits)}, K_eq {act.k_eq:g} N*m/rad), deflection "
                 f"{math.degrees(act.deflection):.3f} deg, spring torque {act.spring_torque:.3f} N*m")
    lines.append(f"clamped: {_clamped(act)}; watchdog {'TRIPPED (zero torque)' if act.watchdog_tripped else 'ok'}; "
                 f"late steps {act.late_steps}, skipped {act.skipped_steps}, rejected commands {act.rejected_commands}")
    if desired is None:
        lines.append("desired: nan (no controller/desired received: no controller running?)")
    return "\n".join(lines)


STATE_HEADER = (f"{'graph time':<17}{'bits':>5}{'motor':>10}{'desired':>9}{'load':>10}{'desired':>9}"
                f"{'T_in':>9}{'T_ext':>8}{'defl':>8}  flags\n"
                f"{'':<22}{'[deg]':>10}{'[deg]':>9}{'[deg]':>10}{'[deg]':>9}{'[N*m]':>9}{'[N*m]':>8}{'[deg]':>8}")


def state_row(js: Any, act: Any, desired: Any | None) -> str:
    """One line of ``dvsa state --follow`` (columns of :data:`STATE_HEADER`)."""
    q, tau = by_joint(js, "position"), by_joint(js, "effort")
    qd = by_joint(desired, "position") if desired is not None else [math.nan] * 2
    flags = [f"clamped {_clamped(act)}"] if act.motor_clamped or act.load_clamped else []
    flags += ["WATCHDOG"] if act.watchdog_tripped else []
    return (f"{format_stamp(stamp_ns(js)):<17}{act.bits:>5}{math.degrees(q[0]):>10.3f}{math.degrees(qd[0]):>9.3f}"
            f"{math.degrees(q[1]):>10.3f}{math.degrees(qd[1]):>9.3f}{tau[0]:>9.3f}{tau[1]:>8.3f}"
            f"{math.degrees(act.deflection):>8.3f}  {' '.join(flags)}").rstrip()


# -- diagnostics ------------------------------------------------------------------------------------
LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def diagnostics_text(statuses: Mapping[str, Mapping[str, str]]) -> str:
    """Every node's newest status: ``{name: {key: value, "_level": "0", "_message": ...}}`` (Supervisor's)."""
    lines = []
    for name in sorted(statuses):
        values = statuses[name]
        level = LEVELS.get(int(values.get("_level", 0)), values.get("_level", "?"))
        at = f" at {format_stamp(int(values['_stamp_ns']))}" if values.get("_stamp_ns", "").isdigit() else ""
        lines.append(f"{name}: {level} ({values.get('_message', '')}){at}")
        shown = {k: v for k, v in values.items() if not k.startswith("_")}
        width = max((len(k) for k in shown), default=0)
        lines += [f"  {k:<{width}}  {v}" for k, v in shown.items()]
    return "\n".join(lines)


# -- bag info ---------------------------------------------------------------------------------------
def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024  # type: ignore[assignment]
    return str(n)


def _time(ns: int) -> str:
    t = _dt.datetime.fromtimestamp(ns / 1e9, _dt.timezone.utc)
    sec, nanosec = divmod(ns, 1_000_000_000)
    return f"{t.strftime('%b %d %Y %H:%M:%S')}.{nanosec:09d} UTC ({sec}.{nanosec:09d})"


def bag_info_text(info: BagInfo) -> str:
    """``ros2 bag info``'s layout: files, size, storage, duration, start, end, messages, one line per topic."""
    label = 19
    lines = [f"{'Files:':<{label}}{', '.join(name for name, _ in info.files) or '(none)'}",
             f"{'Bag size:':<{label}}{_size(info.size)}",
             f"{'Storage id:':<{label}}{info.storage}" + (f" ({info.compression})" if info.compression else "")]
    if info.ros_distro:
        lines.append(f"{'ROS Distro:':<{label}}{info.ros_distro}")
    lines.append(f"{'Duration:':<{label}}{info.duration_s:.9f}s")
    if info.messages:
        lines += [f"{'Start:':<{label}}{_time(info.start_ns)}", f"{'End:':<{label}}{_time(info.end_ns)}"]
    lines.append(f"{'Messages:':<{label}}{info.messages}")
    width = max((len(t.name) for t in info.topics), default=0)
    for i, t in enumerate(info.topics):
        lines.append(f"{'Topic information: ' if i == 0 else '':<{label}}Topic: {t.name:<{width}} | "
                     f"Type: {t.msgtype} | Count: {t.count} | Serialization Format: {t.serialization}")
    if not info.topics:
        lines.append("Topic information: (none)")
    if not info.complete:
        lines.append(f"{'Closed:':<{label}}no: " + "; ".join(info.reasons))
    return "\n".join(lines)
