"""What a lockstep plant does while nobody answers its waiting state (pure: the clock is passed in).

A lockstep plant publishes a state and steps only when the command answering it arrives. A
state nobody answered is published again (announced) every ``announce_period`` [wall s], so a
subscriber that matched after the first publish (discovery) still gets it. After ``timeout``
[wall s] without a new state it says once that it is holding, and once again when a command
steps it. Things worth a log line come back as :class:`~dvsa_sim.plant.Event` values.
"""
from __future__ import annotations

from .plant import Event


class LockstepWatch:
    """The wall times of a plant's publishes and the "waiting for a command" verdict.

    Attributes
    ----------
    timed_out : no new state for ``timeout`` [wall s]: the plant is holding, waiting for a command.
    waits : how many times that happened.
    """

    def __init__(self, announce_period: float, timeout: float, now: float) -> None:
        self.announce_period, self.timeout = float(announce_period), float(timeout)
        self.last_publish = self.waiting_since = now
        self.timed_out = False
        self.waits = 0

    def new_state(self, now: float, stamp_ns: int) -> list[Event]:
        """A new state (of ``stamp_ns``) is about to go out at ``now`` [monotonic s]: the wait is over."""
        self.waiting_since = now
        if not self.timed_out:
            return []
        self.timed_out = False
        return [Event("info", f"lockstep: a command arrived, stepping again from t = {stamp_ns * 1e-9:.3f} s")]

    def sent(self, now: float) -> None:
        """A state (new or announced) went out at ``now`` [monotonic s]."""
        self.last_publish = now

    def check(self, now: float, stamp_ns: int, at_end: bool, started: bool = True) -> tuple[bool, list[Event]]:
        """(announce the waiting state of ``stamp_ns`` again now?, events); ``at_end``: the run's last state.

        At the end nobody needs to answer: no announce (its answers would vary in number).
        ``started``: the plant has stepped; before that, waiting is how a run starts (its controller
        is started after the plant), said at info level, not as a warning.
        """
        if now - self.last_publish < self.announce_period or at_end:
            return False, []
        waited = now - self.waiting_since
        if waited < self.timeout or self.timed_out:
            return True, []
        self.timed_out = True
        self.waits += 1
        return True, [Event("warning" if started else "info", f"lockstep: no command answering t = {stamp_ns * 1e-9:.3f} s for "
                                       f"{waited:.1f} s; holding the state until a controller answers")]
