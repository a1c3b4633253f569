"""The plant as the ``plant`` node runs it, without ROS (pure): one object stepped with commands.

:class:`Plant` joins the :class:`~dvsa_sim.actuator.Actuator` to what a real drive adds around it:
the clutch plan in force, the command watchdog, the sensors (:class:`Sensor`) and the closed-loop
latency bookkeeping. The node only converts messages and calls it; tests and benchmarks can step
the same object in a loop. Time is the graph's, in integer nanoseconds (``stamp_ns``), so stamps
are exact. Things worth a log line (watchdog trips, clutch switches) are returned as
:class:`Event` values for the caller to log; the core never logs or sleeps itself.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np

from .actuator import Actuator, Snapshot
from .clutch import ClutchPlan
from .latency import LatencyTracker
from .model import ActuatorParams, PlantEffects


@dataclass(frozen=True)
class Event:
    """Something a user should read in the log: ``level`` is ``info`` or ``warning``."""

    level: str
    message: str


def log_events(events: Iterable[Event], logger: Any) -> None:
    """Each of ``events`` through ``logger`` (an rclpy logger: one severity per call site, hence two)."""
    for e in events:
        if e.level == "warning":
            logger.warning(e.message)
        else:
            logger.info(e.message)


class Sensor:
    """The angle sensors: quantized to ``2*pi/encoder_counts`` and with white noise of ``angle_noise`` [rad].

    One noise draw per plant step: a state published again (a lockstep re-announce) reads the
    same, so seeded runs are reproducible.
    """

    def __init__(self, encoder_counts: int = 0, angle_noise: float = 0.0, seed: int = 1) -> None:
        if encoder_counts < 0 or angle_noise < 0:
            raise ValueError(f"encoder_counts and angle_noise must be >= 0, got {encoder_counts}, {angle_noise}")
        self.encoder_counts = int(encoder_counts)
        self.angle_noise = float(angle_noise)
        self._rng = np.random.default_rng(seed)
        self._noise_step, self._noise = -1, np.zeros(2)

    @property
    def ideal(self) -> bool:
        return not self.encoder_counts and not self.angle_noise

    def measure(self, position: Sequence[float], step: int) -> list[float]:
        """The angles [rad] the sensors report for the true ``position`` at plant step ``step``."""
        if self.ideal:
            return list(position)
        x = np.asarray(position, dtype=float)
        if self.encoder_counts:
            res = 2 * np.pi / self.encoder_counts
            x = np.round(x / res) * res
        if self.angle_noise:
            if step != self._noise_step:
                self._noise_step, self._noise = step, self._rng.normal(0.0, self.angle_noise, 2)
            x = x + self._noise
        return x.tolist()


class Watchdog:
    """Zero torque when the newest command is older than ``timeout`` [s] of graph time."""

    def __init__(self, timeout: float) -> None:
        self.timeout = float(timeout)
        self.tripped = False

    def torque(self, command: np.ndarray | None, command_ns: int, stamp_ns: int) -> tuple[np.ndarray | None, Event | None]:
        """The torque to apply now (None: zero) and an event when the watchdog trips or clears."""
        if command is None:
            return None, None
        age = (stamp_ns - command_ns) * 1e-9
        if age > self.timeout + 1e-12:
            if self.tripped:
                return None, None
            self.tripped = True
            return None, Event("warning", f"watchdog: newest command is {age * 1e3:.1f} ms old (> command_timeout "
                                          f"{self.timeout * 1e3:g} ms): applying zero torque")
        if self.tripped:
            self.tripped = False
            return command, Event("info", "watchdog: fresh command again, applying it")
        return command, None


class Plant:
    """Actuator + clutch plan + watchdog + sensors + latency, stepped with ``(command, stamp)``.

    Parameters
    ----------
    params : the true physical parameters.
    dt : step [s].
    bits : clutches engaged at start (until a plan says otherwise).
    command_timeout : a command older than this [s, graph time] gives zero torque.
    lockstep : a command is taken only if it answers the state waiting now (its stamp equals
        ``stamp_ns``), and taking it steps the plant; otherwise (realtime) the newest command is
        held and :meth:`step` is called on the plant's own deadlines.
    sensor : the angle sensors (default: ideal).
    backlash_substeps : RK4 sub-steps per step when ``params.backlash > 0``.
    effects : the non-ideal effects (friction, gear efficiency, torque lag and delay; default: none).
    """

    def __init__(self, params: ActuatorParams, dt: float, bits: int = 0, *, command_timeout: float = 0.05,
                 lockstep: bool = False, sensor: Sensor | None = None, backlash_substeps: int = 20,
                 effects: PlantEffects | None = None) -> None:
        self.actuator = Actuator(params, dt, bits=bits, backlash_substeps=backlash_substeps, effects=effects)
        self.plan = ClutchPlan(bits)
        self.lockstep = lockstep
        self.sensor = sensor or Sensor()
        self.watchdog = Watchdog(command_timeout)
        self.latency = LatencyTracker(dt)
        self.dt_ns = int(round(dt * 1e9))
        self.stamp_ns = 0
        self.command: np.ndarray | None = None
        self.command_ns = 0
        self.stale = 0  # lockstep commands that answered another state than the waiting one
        self.watchdog_steps = 0  # steps run with zero torque because the newest command was too old
        self.end_ns = 0  # lockstep: hold at the first stamp >= this (0: never), so a run ends on a stamp

    @property
    def tripped(self) -> bool:
        return self.watchdog.tripped

    @property
    def at_end(self) -> bool:
        """Lockstep: the waiting state is the last one (``end_ns``): commands answering it do not step."""
        return self.lockstep and self.end_ns > 0 and self.stamp_ns + self.dt_ns // 2 >= self.end_ns

    def set_end(self, end_ns: int) -> bool:
        """Lockstep: hold at the first stamp >= ``end_ns`` [ns] (0: never). True when this releases the
        state held so far: its answer was taken without stepping, so it must be asked for again."""
        held = self.at_end
        self.end_ns = int(end_ns)
        return held and not self.at_end

    def start(self, stamp_ns: int) -> None:
        """Set the graph time of the current state (realtime: the wall clock at start)."""
        self.stamp_ns = int(stamp_ns)

    # -- inputs -------------------------------------------------------------------------------------
    def offer_command(self, torque: np.ndarray, stamp_ns: int, now: float) -> tuple[bool, list[Event]]:
        """A validated command ``torque`` [N*m] answering the state of ``stamp_ns`` (0: now), arriving at ``now``.

        Returns (taken, events). In lockstep a taken command steps the plant at once.
        """
        if not self.lockstep:
            stamp_ns = stamp_ns or self.stamp_ns  # an unstamped command (e.g. typed by hand) means "now"
        # Lockstep takes the stamp as it is: zero is t = 0, not "now". The waiting t = 0 state is
        # announced again while a controller starts, and a late answer to one of those copies must
        # not step the plant once more (runs then differed from step 2 on).
        self.latency.command_arrived(stamp_ns, now)
        if self.lockstep:
            if stamp_ns != self.stamp_ns:
                self.stale += 1
                return False, []
            if self.at_end:
                return False, []
            self.command, self.command_ns = torque, stamp_ns
            return True, self.step()
        if stamp_ns >= self.command_ns:
            self.command, self.command_ns = torque, stamp_ns
        return True, []

    def set_plan(self, plan: ClutchPlan) -> list[Event]:
        """Adopt a new clutch plan; in lockstep the waiting state takes its bits at once."""
        self.plan = plan
        if self.lockstep:
            return self._apply_plan()
        return []

    def skip(self, steps: int) -> None:
        """Realtime: ``steps`` steps were never run (the host stalled); time moves on, physics does not."""
        self.stamp_ns += steps * self.dt_ns

    # -- stepping -----------------------------------------------------------------------------------
    def step(self) -> list[Event]:
        """One step with the held command (zero if none or stale), then the new stamp's clutch bits."""
        torque, event = self.watchdog.torque(self.command, self.command_ns, self.stamp_ns)
        self.watchdog_steps += self.watchdog.tripped
        self.actuator.step(np.zeros(2) if torque is None else torque)
        self.stamp_ns += self.dt_ns
        events = self._apply_plan()
        return [event, *events] if event else events

    def _apply_plan(self) -> list[Event]:
        bits = self.plan.bits_at(self.stamp_ns * 1e-9, tolerance=0.5 * self.actuator.dt)
        if bits == self.actuator.bits:
            return []
        old = self.actuator.bits
        self.actuator.set_bits(bits)
        return [Event("info", f"clutches {old} -> {bits} at t = {self.stamp_ns * 1e-9:.3f} s "
                              f"(step {self.actuator.step_count})")]

    # -- outputs ------------------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        return self.actuator.snapshot()

    def measured_position(self, snapshot: Snapshot) -> list[float]:
        return self.sensor.measure(snapshot.position, snapshot.step)

    def published(self, now: float) -> None:
        """The state of ``stamp_ns`` went out at ``now`` [monotonic s] (the start of its latency)."""
        self.latency.state_published(self.stamp_ns, now)

    def report(self, *, late: int = 0, skipped: int = 0, behind: int = 0, rejected: int = 0,
               publishers: int = 1, waiting: bool = False) -> tuple[list[str], dict[str, object]]:
        """What ``/diagnostics`` says of the plant: the problems (empty: all well) and the values.

        Starts a new latency window (the ``window_*`` figures cover the time since the last report).
        """
        lat = self.latency
        problems = [text for flag, text in (
            (self.tripped, "watchdog tripped: zero torque"), (waiting, "lockstep: waiting for a command"),
            (skipped > 0, f"{skipped} steps skipped"), (publishers > 1, f"{publishers} command publishers")) if flag]
        values: dict[str, object] = {
            "mode": "lockstep" if self.lockstep else "realtime", "step": self.actuator.step_count,
            "sim_time": self.stamp_ns * 1e-9, "bits": self.actuator.bits, "states_published": lat.published,
            "commands_answering": lat.commands, "commands_stale": self.stale, "commands_rejected": rejected,
            "late_steps": late, "skipped_steps": skipped, "behind_steps": behind,
            "watchdog_tripped": self.tripped, "watchdog_steps": self.watchdog_steps, "command_publishers": publishers,
            "latency_p50_ms": lat.total.percentile(50) * 1e3, "latency_p99_ms": lat.total.percentile(99) * 1e3,
            "latency_max_ms": lat.total.maximum * 1e3,
            # the same over the last period only (steady-state figures without start-up transients)
            "window_latency_p50_ms": lat.window.percentile(50) * 1e3,
            "window_latency_p99_ms": lat.window.percentile(99) * 1e3, "window_commands": lat.window.total,
        }
        lat.new_window()
        return problems, values
