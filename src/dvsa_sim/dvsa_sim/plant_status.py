"""What the plant node says of itself: its ``/diagnostics`` figures and its command publishers (plain: no rclpy).

The figures come from the pure core (:meth:`~dvsa_sim.plant.Plant.report`) and, in realtime mode,
the stepping thread's deadline counts (:meth:`~dvsa_sim.realtime.RealtimeStepper.counts`).
"""
from __future__ import annotations

from .lockstep import LockstepWatch
from .plant import Plant
from .realtime import RealtimeStepper


def publishers_warning(publishers: int, before: int) -> str | None:
    """The warning for ``publishers`` on ``torque_command`` (``before`` at the last look): only when more
    than one, and only when the number changed (said once, not every period)."""
    if publishers > 1 and publishers != before:
        return (f"{publishers} publishers on torque_command: the command with the newest stamp wins; "
                "stop all but one controller")
    return None


def report(plant: Plant, stepper: RealtimeStepper | None, watch: LockstepWatch, now: float, rejected: int,
           publishers: int) -> tuple[list[str], dict[str, object]]:
    """The plant's problems (empty: all well) and values at ``now`` [monotonic s]; ``stepper`` None: lockstep.

    Starts a new latency window of ``plant`` (as :meth:`~dvsa_sim.plant.Plant.report`).
    """
    late, skipped, behind = stepper.counts(now) if stepper is not None else (0, 0, 0)
    return plant.report(late=late, skipped=skipped, behind=behind, rejected=rejected, publishers=publishers,
                        waiting=watch.timed_out)
