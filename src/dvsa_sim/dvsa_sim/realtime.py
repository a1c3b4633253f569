"""The realtime plant's stepping thread: steps on absolute deadlines (plain: a thread, no rclpy).

A loop thread waits for the next deadline of a :class:`~dvsa_sim.deadline.DeadlineScheduler`
and runs every step due by then, back to back when it woke late; past ``max_catch_up`` missed
steps the scheduler skips the excess, the plant is told (``skip``) and a warning says how many
so far. A thread on absolute deadlines, not an executor timer: a timer stepping the same way
measured no better here (latency and jitter are set by the host's load), and rclpy timers drop ticks.
"""
from __future__ import annotations

import threading
import time
from typing import Callable, ContextManager

from .deadline import DeadlineScheduler


def skip_warning(skipped: int, max_catch_up: int, dt: float) -> str:
    """What the plant says when it fell behind: ``skipped`` steps so far, of ``dt`` [s] each."""
    return (f"fell more than {max_catch_up} steps behind: skipped {skipped} steps "
            f"({skipped * dt:.3f} s of emulated time) so far")


class RealtimeStepper:
    """Runs ``step()`` once per due deadline of ``scheduler`` on a thread of its own, under ``lock``.

    ``skip(n)`` is told of the ``n`` steps the scheduler skipped before the due ones run (n may be 0);
    ``warn(text)`` hears each new skip total. ``ended(exc)``: an exception out of a step that means
    the program is shutting down (the loop then ends quietly; any other is raised on the thread).
    """

    def __init__(self, scheduler: DeadlineScheduler, step: Callable[[], None], skip: Callable[[int], None],
                 lock: ContextManager[object], warn: Callable[[str], None],
                 ended: Callable[[BaseException], bool] = lambda _exc: False,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.scheduler, self._step, self._skip, self._lock = scheduler, step, skip, lock
        self._warn, self._ended, self._clock = warn, ended, clock
        self._reported_skips = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="plant-loop", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def counts(self, now: float) -> tuple[int, int, int]:
        """(late, skipped, behind) steps at ``now`` [monotonic s], for the diagnostics."""
        s = self.scheduler
        return s.late_steps, s.skipped_steps, s.behind(now)

    def _loop(self) -> None:
        while not self._stop.is_set():
            wait = self.scheduler.next_deadline() - self._clock()
            if wait > 0 and self._stop.wait(wait):
                break
            try:
                self.run_due()
            except Exception as exc:  # noqa: BLE001 - re-raised unless it means shutdown
                if not self._ended(exc):
                    raise
                return  # the context was shut down under us (an embedding program): close() follows

    def run_due(self) -> None:
        """Run every step due by now (absolute deadlines: late ones back to back, counted)."""
        sch, step = self.scheduler, self._step
        before = sch.skipped_steps
        due = sch.due(self._clock())
        with self._lock:
            self._skip(sch.skipped_steps - before)
            for _ in range(due):
                step()
        if sch.skipped_steps != self._reported_skips:
            self._reported_skips = sch.skipped_steps
            self._warn(skip_warning(self._reported_skips, sch.max_catch_up, sch.dt))

    def close(self, timeout: float = 2.0) -> None:
        """Stop the loop and wait (at most ``timeout`` [s]) for its thread; idempotent."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=timeout)
