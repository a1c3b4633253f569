"""Absolute-deadline stepping for realtime mode (pure: the clock is passed in).

Step k is due at ``t0 + k*dt``. A loop that wakes late runs the missed steps back to back
(catch-up) so the step count never drifts from elapsed time; past ``max_catch_up`` missed steps
it skips the excess and says how many, shifting the time base so stamps stay ``t0 + k*dt``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class DeadlineScheduler:
    dt: float
    t0: float
    max_catch_up: int = 200
    steps: int = 0          # steps run
    late_steps: int = 0     # steps run after their deadline had passed by more than one dt
    skipped_steps: int = 0  # steps never run because the loop fell more than max_catch_up behind

    def __post_init__(self) -> None:
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise ValueError(f"dt must be > 0, got {self.dt}")
        if self.max_catch_up < 1:
            raise ValueError(f"max_catch_up must be >= 1, got {self.max_catch_up}")

    def next_deadline(self) -> float:
        """Time at which the next step is due."""
        return self.t0 + (self.steps + self.skipped_steps) * self.dt

    def behind(self, now: float) -> int:
        """Steps due by ``now`` and not run yet (no side effects)."""
        return max(0, math.floor((now - self.next_deadline()) / self.dt + 1e-9) + 1)

    def due(self, now: float) -> int:
        """How many steps to run now (0 if the next one is not yet due); counts late and skipped steps."""
        behind = self.behind(now)
        if behind == 0:
            return 0
        if behind > self.max_catch_up:
            self.skipped_steps += behind - self.max_catch_up
            behind = self.max_catch_up
        if behind > 1:
            self.late_steps += behind - 1
        self.steps += behind
        return behind
