"""Cubic trajectory planning between waypoints (paper Section 5.2), per joint, pure (no ROS).

Each segment between waypoints i and i+1 is the cubic that matches both positions and both
velocities; it holds from waypoint i (included) to i+1. Before the first waypoint the reference
is the first point at rest, after the last one the last point at rest. A trajectory whose first
waypoint is later than its start begins at the measured state (:meth:`CubicTrajectory.starting_from`,
as the controller applies it), so one waypoint is enough: the minimum everywhere is one.
Joints are always ``[motor, load]`` (``dvsa_sim.model.JOINTS``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from dvsa_sim.model import JOINTS
from numpy.typing import ArrayLike

from .errors import MismatchedLengthError, NonFiniteError, NonIncreasingTimeError, UnknownJointError

PAPER_ANGLE = math.radians(10.0)
"""The paper's target: theta_m and theta_L from 0 to 10 deg [rad] ..."""
PAPER_DURATION = 3.0
"""... in 3 s with zero end velocities [s]."""


@dataclass(frozen=True)
class Preview:
    """The reference over the next steps: row i is at ``t + (i + 1) dt`` for a sample taken at ``t``.

    ``positions`` [rad] and ``velocities`` [rad/s] have shape (n, 2), columns [motor, load].
    A predictive controller (MPC) reads it; the caller fills it when the controller's
    ``preview_steps`` is > 0.
    """

    positions: np.ndarray
    velocities: np.ndarray
    dt: float

    def __len__(self) -> int:
        return int(self.positions.shape[0])


@dataclass(frozen=True)
class Reference:
    """One sample of the reference for [motor, load]: rad, rad/s, rad/s^2 (arrays of 2).

    ``jerk`` [rad/s^3] is only used by the underactuated CTC (its flat output needs it); zero
    when not given. ``preview`` is the reference over the next steps (None: not asked for).
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray = field(default_factory=lambda: np.zeros(2))
    preview: Preview | None = None

    @classmethod
    def hold(cls, position: ArrayLike, preview_steps: int = 0, dt: float = 1e-3) -> "Reference":
        """Stand still at ``position`` [rad] (with a standing preview of ``preview_steps`` steps of ``dt`` [s])."""
        pos = np.array(position, dtype=float)
        preview = None
        if preview_steps > 0:
            preview = Preview(np.tile(pos, (preview_steps, 1)), np.zeros((preview_steps, 2)), float(dt))
        return cls(pos, np.zeros(2), np.zeros(2), preview=preview)


def cubic(t0: float, q0: ArrayLike, v0: ArrayLike, t1: float, q1: ArrayLike, v1: ArrayLike) -> np.ndarray:
    """Coefficients of the cubic through (t0, q0, v0) and (t1, q1, v1).

    Parameters
    ----------
    t0, t1 : float
        Start and end time [s], ``t1 > t0``.
    q0, q1 : float or array
        Positions [rad] at t0 and t1.
    v0, v1 : float or array
        Velocities [rad/s] at t0 and t1.

    Returns
    -------
    numpy.ndarray, shape (4, ...)
        ``a`` with ``q(t) = a[0] + a[1] s + a[2] s**2 + a[3] s**3``, ``s = t - t0`` [s].
    """
    h = float(t1) - float(t0)
    if not (math.isfinite(h) and h > 0):
        raise NonIncreasingTimeError(f"cubic needs t1 > t0, got t0 = {t0}, t1 = {t1}")
    q0, v0, q1, v1 = (np.asarray(x, dtype=float) for x in (q0, v0, q1, v1))
    dq = q1 - q0
    return np.array([q0, v0, (3 * dq / h - 2 * v0 - v1) / h, (-2 * dq / h + v0 + v1) / h**2])


def _finite(values: Any, what: str) -> np.ndarray:
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as exc:
        raise NonFiniteError(f"{what} must be numbers: {exc}") from None
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{what} must be finite, got {arr.tolist()}")
    return arr


def _joint_order(joint_names: Sequence[str]) -> list[int]:
    """Indices that reorder values given for ``joint_names`` into [motor, load]."""
    names = list(joint_names)
    unknown = [n for n in names if n not in JOINTS]
    if unknown:
        raise UnknownJointError(f"unknown joints {unknown}: only {list(JOINTS)} exist")
    if len(set(names)) != len(names) or len(names) != len(JOINTS):
        raise UnknownJointError(f"joint_names {names}: give each of {list(JOINTS)} exactly once")
    return [names.index(j) for j in JOINTS]


class CubicTrajectory:
    """Piecewise-cubic reference for [motor, load] through waypoints.

    Parameters
    ----------
    times : sequence of float, length n >= 1
        Waypoint times [s], strictly increasing, >= 0 (relative to the trajectory's start).
    positions : array (n, 2)
        Waypoint positions [rad], columns ordered as ``joint_names``.
    velocities : array (n, 2) or None
        Waypoint velocities [rad/s]; None means zero at every waypoint.
    joint_names : the joints of the columns, each of ``motor`` and ``load`` once, any order.

    Raises
    ------
    MismatchedLengthError, NonIncreasingTimeError, UnknownJointError, NonFiniteError
    """

    def __init__(self, times: Sequence[float], positions: ArrayLike, velocities: ArrayLike | None = None,
                 joint_names: Sequence[str] = JOINTS) -> None:
        order = _joint_order(joint_names)
        t = _finite(times, "times").reshape(-1)
        n = t.size
        if n == 0:
            raise MismatchedLengthError("a trajectory needs at least one waypoint")
        pos = self._table(positions, n, "positions")
        vel = np.zeros_like(pos) if velocities is None else self._table(velocities, n, "velocities")
        if t[0] < 0:
            raise NonIncreasingTimeError(f"times[0] = {t[0]} s is negative: times are from the start, >= 0")
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise NonIncreasingTimeError(
                f"times must be strictly increasing: times[{i}] = {t[i]} s <= times[{i - 1}] = {t[i - 1]} s")
        self.times = t
        self.positions = pos[:, order]
        self.velocities = vel[:, order]
        # coeffs[i] has shape (4, 2): segment i, powers 0..3, joints [motor, load].
        with np.errstate(over="ignore", invalid="ignore"):
            self.coeffs = [cubic(t[i], self.positions[i], self.velocities[i], t[i + 1], self.positions[i + 1],
                                 self.velocities[i + 1]) for i in range(n - 1)]
        bad = [i for i, a in enumerate(self.coeffs) if not np.all(np.isfinite(a))]
        if bad:
            raise NonFiniteError(f"segment {bad[0]} (times {t[bad[0]]} to {t[bad[0] + 1]} s) overflows: "
                                 "waypoints too far apart for their times")
        self._stacked = np.stack(self.coeffs) if self.coeffs else np.zeros((0, 4, 2))  # for window()

    @staticmethod
    def _table(values: ArrayLike, n: int, what: str) -> np.ndarray:
        try:
            rows = [list(r) for r in values]  # type: ignore[union-attr]
        except TypeError:
            raise MismatchedLengthError(f"{what} must be a list of [motor, load] rows") from None
        if len(rows) != n:
            raise MismatchedLengthError(f"{len(rows)} rows of {what} for {n} waypoint times")
        for i, row in enumerate(rows):
            if len(row) != len(JOINTS):
                raise MismatchedLengthError(f"{what}[{i}] has {len(row)} entries, expected {len(JOINTS)} (one per joint)")
        return _finite(rows, what)

    def starting_from(self, position: ArrayLike, velocity: ArrayLike, at: float = 0.0) -> "CubicTrajectory":
        """This trajectory started at ``at`` [s, its own time] from the measured state, as
        ros2_controllers' JointTrajectoryController starts one.

        If ``at`` is before the first waypoint, the measured ``position`` [rad] and ``velocity``
        [rad/s] of [motor, load] become a waypoint at ``at``, so the first segment is the cubic from
        where the joints are to the first waypoint: one point is a move over its time_from_start,
        not a step. Otherwise (the first waypoint at 0, or started late past it) it is unchanged.
        """
        at = float(at)
        if not (math.isfinite(at) and at < self.times[0]):
            return self
        q = _finite(position, "measured position").reshape(-1)
        v = _finite(velocity, "measured velocity").reshape(-1)
        if q.size != len(JOINTS) or v.size != len(JOINTS):
            raise MismatchedLengthError(f"measured state needs {len(JOINTS)} positions and velocities, "
                                        f"got {q.size} and {v.size}")
        return CubicTrajectory([max(at, 0.0), *self.times], [q, *self.positions], [v, *self.velocities])

    @property
    def duration(self) -> float:
        """Time of the last waypoint [s]."""
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position [rad], velocity [rad/s] and acceleration [rad/s^2] of [motor, load] at ``t`` [s]."""
        if t < self.times[0] or len(self.coeffs) == 0:
            return self.positions[0].copy(), np.zeros(2), np.zeros(2)
        if t >= self.times[-1]:
            return self.positions[-1].copy(), np.zeros(2), np.zeros(2)
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        a = self.coeffs[i]
        s = t - self.times[i]
        pos = a[0] + s * (a[1] + s * (a[2] + s * a[3]))
        vel = a[1] + s * (2 * a[2] + 3 * s * a[3])
        acc = 2 * a[2] + 6 * s * a[3]
        return pos, vel, acc

    def window(self, t0: float, n: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions [rad] and velocities [rad/s], each (n, 2), at ``t0 + i dt`` for i = 0..n-1.

        The same values as :meth:`sample` at each time (to rounding), evaluated in one pass.
        """
        t = t0 + dt * np.arange(n)
        first, last = self.times[0], self.times[-1]
        if not self.coeffs or t[-1] < first or t[0] >= last:  # all of it at rest on one end
            return np.tile(self.positions[0] if t[0] < last else self.positions[-1], (n, 1)), np.zeros((n, 2))
        lo = int(np.searchsorted(self.times, t[0], side="right")) - 1
        if t[0] >= first and t[-1] < self.times[lo + 1]:  # inside one segment: the common case, cheap
            a, s = self.coeffs[lo], (t - self.times[lo])[:, None]
        else:
            seg = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, len(self.coeffs) - 1)
            a = np.moveaxis(self._stacked[seg], 1, 0)  # (4, n, 2)
            s = (t - self.times[seg])[:, None]
        pos = a[0] + s * (a[1] + s * (a[2] + s * a[3]))
        vel = a[1] + s * (2 * a[2] + 3 * s * a[3])
        if t[0] < first or t[-1] >= last:
            before, after = t < first, t >= last
            pos[before], pos[after] = self.positions[0], self.positions[-1]
            vel[before | after] = 0.0
        return pos, vel

    def preview(self, t: float, n: int, dt: float) -> Preview:
        """The :class:`Preview` of the ``n`` steps of ``dt`` [s] after ``t`` [s]."""
        pos, vel = self.window(t + dt, n, dt)
        return Preview(pos, vel, float(dt))

    def reference(self, t: float) -> Reference:
        """:meth:`sample` at ``t`` [s] as a Reference, with the segment's jerk 6 a3 [rad/s^3]."""
        pos, vel, acc = self.sample(t)
        inside = self.coeffs and self.times[0] <= t < self.times[-1]
        i = int(np.searchsorted(self.times, t, side="right")) - 1
        jerk = 6 * self.coeffs[i][3] if inside else np.zeros(2)
        return Reference(pos, vel, acc, jerk)

    @classmethod
    def from_message(cls, msg: Any) -> "CubicTrajectory":
        """Build from a trajectory_msgs/JointTrajectory (or any object with the same fields).

        ``points[i].time_from_start`` may be a builtin_interfaces/Duration or seconds; empty
        ``velocities`` mean zero. ``header.stamp`` (the start time) is the caller's business.
        """
        points = list(msg.points)
        times = [_seconds(p.time_from_start) for p in points]
        width = len(list(msg.joint_names))
        for i, p in enumerate(points):
            for what in ("positions", "velocities"):
                got = len(getattr(p, what))
                if got != width and not (what == "velocities" and got == 0):
                    raise MismatchedLengthError(
                        f"points[{i}].{what} has {got} entries for {width} joint_names")
        velocities = [list(p.velocities) or [0.0] * width for p in points]
        return cls(times, [list(p.positions) for p in points], velocities, list(msg.joint_names))


def _seconds(duration: Any) -> float:
    if hasattr(duration, "sec"):
        return duration.sec + duration.nanosec * 1e-9
    return float(duration)


def paper_reference(motor_angle: float = PAPER_ANGLE, load_angle: float = PAPER_ANGLE,
                    duration: float = PAPER_DURATION) -> CubicTrajectory:
    """The paper's reference: both joints from rest at 0 to rest at 10 deg in 3 s (Section 5.2).

    ``load_angle`` below ``motor_angle`` gives the ``deflection-*`` scenarios (DESIGN.md).
    """
    return CubicTrajectory([0.0, duration], [[0.0, 0.0], [motor_angle, load_angle]])
