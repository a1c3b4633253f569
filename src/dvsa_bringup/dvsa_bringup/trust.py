"""Is a run trustworthy? One verdict from the plant's ``actuator_state`` counts (pure, no ROS).

``dvsa analyze`` prints it and writes it to ``metrics.json`` (key ``trust``); the supervisor
calls :func:`verdict` live on the same counts, so a run is judged the same way while it runs and
afterwards. A run is *not* trustworthy when the plant did not emulate the actuator it claims to:

- **watchdog**: more than :attr:`Thresholds.watchdog_fraction` (1 %) of the steps ran with the
  torques held at zero because the controller's answer was older than ``command_timeout``
  (0.05 s, config/dvsa.yaml). One controller restart costs ``command_timeout`` + 1 step = 51
  steps, 1.5 % of a 3.5 s scenario and 0.07 % of a 70 s session; 1 % thus tolerates a blip in a
  long session but not a run where the torque was missing often (the run of issue 12 had 8.6 %).
  Zero torque is not the controller's law, so the tracking and energy figures of such a run
  describe the watchdog, not the controller.
- **skipped steps**: any. A skipped step is time the plant jumped over (more than
  ``max_catch_up`` = 200 steps behind): the state is no longer the model stepped every 1 ms, so
  even one breaks the emulation for that interval.
- **late steps**: more than :attr:`Thresholds.late_fraction` (5 %) of the steps. A late step is
  still the exact model step, only published after its deadline (and caught up), so the
  controller answers it with more delay than its design assumes (one step in realtime). An
  occasional late step changes nothing visible; when one step in twenty is late, the loop runs
  with a delay the figures do not show, so the run is flagged.

Lockstep runs have neither late nor skipped steps (the plant waits for each answer).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Thresholds:
    """Where a run stops being trustworthy: fractions of the steps [1] (skipped: any is too many)."""

    watchdog_fraction: float = 0.01
    late_fraction: float = 0.05
    skipped_steps: int = 0


@dataclass(frozen=True)
class Counts:
    """Plant steps over a span and how many of them were not nominal (from ``actuator_state``)."""

    steps: int
    watchdog_steps: int
    late_steps: int
    skipped_steps: int

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if int(value) != value or value < 0:
                raise ValueError(f"{name} must be a count >= 0, got {value!r}")
        if self.watchdog_steps > self.steps:
            raise ValueError(f"watchdog_steps {self.watchdog_steps} > steps {self.steps}")


@dataclass(frozen=True)
class Verdict:
    """``trustworthy`` and, when not, ``reasons`` (one sentence each, with the numbers)."""

    trustworthy: bool
    reasons: tuple[str, ...]
    counts: Counts
    thresholds: Thresholds

    def summary(self) -> str:
        """One line: ``trustworthy (...)`` or ``NOT trustworthy: reason; reason``."""
        c = self.counts
        if self.trustworthy:
            return (f"trustworthy: {c.steps} steps, watchdog {_pct(c.watchdog_steps, c.steps)}, "
                    f"late {_pct(c.late_steps, c.steps)}, skipped {c.skipped_steps}")
        return "NOT trustworthy: " + "; ".join(self.reasons)

    def as_dict(self) -> dict[str, Any]:
        return {"trustworthy": self.trustworthy, "reasons": list(self.reasons), "summary": self.summary(),
                "counts": asdict(self.counts), "thresholds": asdict(self.thresholds)}


def _pct(n: int, of: int) -> str:
    return f"{100.0 * n / of:.2f} %" if of else "n/a"


def verdict(counts: Counts, thresholds: Thresholds = Thresholds()) -> Verdict:
    """The verdict on ``counts`` (see the module docstring for the thresholds and why)."""
    c, th, reasons = counts, thresholds, []
    if c.steps == 0:
        return Verdict(False, ("no plant steps recorded (no actuator_state)",), c, th)
    if c.watchdog_steps > th.watchdog_fraction * c.steps:
        reasons.append(f"watchdog held zero torque on {c.watchdog_steps} of {c.steps} steps "
                       f"({_pct(c.watchdog_steps, c.steps)} > {100 * th.watchdog_fraction:g} %)")
    if c.skipped_steps > th.skipped_steps:
        reasons.append(f"{c.skipped_steps} steps skipped (the plant jumped over time; allowed: {th.skipped_steps})")
    if c.late_steps > th.late_fraction * c.steps:
        reasons.append(f"{c.late_steps} of {c.steps} steps late ({_pct(c.late_steps, c.steps)} > "
                       f"{100 * th.late_fraction:g} %)")
    return Verdict(not reasons, tuple(reasons), c, th)


def counts_from_series(watchdog_tripped: np.ndarray, late_steps: np.ndarray, skipped_steps: np.ndarray,
                       step: np.ndarray | None = None) -> Counts:
    """:class:`Counts` over a span of ``actuator_state`` messages (one per plant step).

    ``late_steps`` and ``skipped_steps`` are the plant's running counters: the span's are the last
    minus the one before the span (taken as 0 when the span starts at the plant's first step, ``step``
    0). ``step`` (the plant's step index) gives the steps, else the number of messages.
    """
    tripped = np.asarray(watchdog_tripped, dtype=bool)
    n = int(tripped.size)
    if n == 0:
        return Counts(0, 0, 0, 0)
    late, skipped = np.asarray(late_steps, dtype=np.int64), np.asarray(skipped_steps, dtype=np.int64)
    from_start = step is None or int(np.asarray(step)[0]) == 0
    steps = n if step is None else max(n, int(np.asarray(step)[-1] - np.asarray(step)[0]) + 1)
    # From the plant's first step the counters start at 0; later, the first message's counters
    # already hold what came before the span.
    late_n = int(late[-1]) if from_start else int(late[-1] - late[0])
    skipped_n = int(skipped[-1]) if from_start else int(skipped[-1] - skipped[0])
    return Counts(steps, int(tripped.sum()), max(0, late_n), max(0, skipped_n))
