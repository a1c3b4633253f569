"""What the controller node does with each plant state, without ROS (pure).

:class:`ControlLoop` holds everything between the messages and the control law: the reference in
force, the clutch plan, the plant's clutches at each stamp (from its ``actuator_state``, else
reconstructed from the plan with eq. 3), and the torque ramp of a controller that joins a running
plant. The node converts messages and calls it; tests step it directly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dvsa_sim.clutch import ClutchPlan

from .controller import Clutch, Controller, ReferenceHolder
from .plant_status import PlantStatus
from .trajectory import CubicTrajectory, Reference


@dataclass(frozen=True)
class Answer:
    """The torques [T_in, T_ext] [N*m] answering one state, and the reference sampled for it.

    ``ramping_in``: the loop's first answer, on a running plant: its torque ramps up over ``ramp_time``.
    """

    torque: np.ndarray
    reference: Reference
    ramping_in: bool = False


class ControlLoop:
    """One controller answering plant states.

    Parameters
    ----------
    controller : the control law.
    dt : plant step [s].
    ramp_time : a loop whose first state is not at t = 0 (joining a running plant) scales its
        torque linearly from 0 to 1 over this long [s], so a restart gives no torque step.
    require_reference : answer no state before a reference arrived.
    """

    DEFAULT_RAMP_TIME = 0.05  # [s]: 35 N*m over 50 steps is at most 0.7 N*m per step

    def __init__(self, controller: Controller, dt: float, ramp_time: float = DEFAULT_RAMP_TIME,
                 require_reference: bool = False) -> None:
        self.controller = controller
        self.dt = float(dt)
        self.ramp_time = float(ramp_time)
        self.require_reference = require_reference
        self.holder = ReferenceHolder()
        self.plan: ClutchPlan | None = None
        self.clutch: Clutch | None = None  # the clutches used for the latest answer
        self._plant_clutch: tuple[int, Clutch] | None = None  # (stamp ns, clutch) of the latest actuator_state
        self._status = PlantStatus()  # watchdog and clamps of the latest actuator_state
        self.preview_steps = int(getattr(controller, "preview_steps", 0) or 0)
        self.first_stamp_ns: int | None = None
        self.latest_ns: int | None = None  # stamp of the newest state answered
        self.skipped_states = 0  # states never answered because a newer one was there first
        self._last: tuple[int, bytes, Answer] | None = None  # (stamp, state bytes, answer) of the latest answer

    # -- inputs -------------------------------------------------------------------------------------
    def set_reference(self, trajectory: CubicTrajectory, start: float | None) -> None:
        """A new trajectory from ``start`` [s, graph clock] (None: from the next state)."""
        self.holder.set(trajectory, start)

    def set_plan(self, plan: ClutchPlan) -> None:
        self.plan = plan

    def plant_state(self, stamp_ns: int, clutch: Clutch, watchdog_tripped: bool = False,
                    motor_clamped: bool = False, load_clamped: bool = False) -> None:
        """The plant's actuator_state at ``stamp_ns``: its clutches beat the plan; its watchdog and
        clamps tell an integrating controller when its commands are not being applied."""
        self._plant_clutch = (stamp_ns, clutch)
        self._status = PlantStatus(watchdog_tripped, motor_clamped, load_clamped)

    @property
    def joined_running_plant(self) -> bool:
        return bool(self.first_stamp_ns)

    @property
    def waiting_for_reference(self) -> bool:
        """``require_reference`` and none arrived yet: states are not answered, nor kept for later."""
        return self.require_reference and self.holder.trajectory is None

    # -- the step -----------------------------------------------------------------------------------
    def clutch_at(self, stamp_ns: int, q: np.ndarray) -> Clutch | None:
        """The plant's clutches at this stamp: its actuator_state if of this stamp, else the plan (eq. 3).

        None when neither is known: an older actuator_state may hold another step's bits (a switch).
        """
        old = self.clutch
        if self._plant_clutch is not None and self._plant_clutch[0] == stamp_ns:
            self.clutch = self._plant_clutch[1]
        elif self.plan is not None:
            bits = self.plan.bits_at(stamp_ns * 1e-9, tolerance=0.5 * self.dt)
            base = self.clutch or (self._plant_clutch[1] if self._plant_clutch else Clutch(self.plan.bits))
            self.clutch = base if base.bits == bits else base.switched(bits, float(q[0] - q[2]))
        else:
            return None
        if old is not None and self.clutch is not None and old.bits != self.clutch.bits:
            self.controller.on_switch(old, self.clutch, stamp_ns * 1e-9)
        return self.clutch

    def ramp(self, stamp_ns: int) -> float:
        """Torque scale in [0, 1]: 1 on a fresh run, a linear ramp after starting on a running plant."""
        if self.first_stamp_ns is None:
            self.first_stamp_ns = stamp_ns
        if self.first_stamp_ns == 0 or self.ramp_time <= 0:
            return 1.0
        return min(1.0, ((stamp_ns - self.first_stamp_ns) * 1e-9 + self.dt) / self.ramp_time)

    def answer(self, stamp_ns: int, q: np.ndarray, applied: np.ndarray | None = None) -> Answer | None:
        """Answer the state ``q`` = [theta_m, theta_m', theta_L, theta_L'] of ``stamp_ns``.

        ``applied``: the torques the plant applies now (its joint_states effort), for a
        controller re-entering after a gap.

        None when no answer is due yet: ``require_reference`` and no reference, or the clutches of
        this stamp are not known yet (neither its actuator_state nor a plan): the caller answers it
        once they arrive. Not a zero torque: in lockstep a zero answer steps the plant, and the
        first real torque would then count as joining a running plant (the ramp).
        """
        if self.waiting_for_reference:
            return None
        key = np.ascontiguousarray(q, dtype=float).tobytes()
        if self._last is not None and self._last[0] == stamp_ns and self._last[1] == key:
            # A state announced again (lockstep: our answer had not arrived yet) gets the same answer:
            # solving again would move a stateful law (MPC's warm start, an integrator) and the run
            # would no longer repeat bit for bit.
            return self._last[2]
        clutch = self.clutch_at(stamp_ns, q)
        if clutch is None:
            return None
        if self.latest_ns is not None and stamp_ns > self.latest_ns:
            self.skipped_states += max(0, round((stamp_ns - self.latest_ns) * 1e-9 / self.dt) - 1)
        self.latest_ns = stamp_ns if self.latest_ns is None else max(stamp_ns, self.latest_ns)
        t = stamp_ns * 1e-9
        ref = self.holder.sample(t, q, self.preview_steps, self.dt)  # sampled when answered: a start of None is now
        s = self._status
        status = PlantStatus(s.watchdog_tripped, s.motor_clamped, s.load_clamped, applied)
        first = self.first_stamp_ns is None
        torque = self.controller.update(t, q, ref, clutch, status) * self.ramp(stamp_ns)
        answer = Answer(torque, ref, first and self.joined_running_plant and self.ramp_time > 0)
        self._last = (stamp_ns, key, answer)
        return answer


class DuplicateFilter:
    """Drops the second delivery of one message taken by two subscriptions of one topic.

    A latched publisher reaches both the volatile and the transient-local subscription; the
    transient-local one also replays history on matching. ``seen(data, latched, now)`` is True
    for a duplicate: a latched delivery equal to the last message taken (a replay or the twin of
    a volatile delivery), or a volatile delivery equal to it within ``window`` [s] (its twin).
    A volatile publisher re-sending the same message later is taken again (e.g. to restart a move).
    """

    def __init__(self, window: float = 0.5) -> None:
        self.window = window
        self._last: bytes | None = None
        self._at = float("-inf")

    def seen(self, data: bytes, latched: bool, now: float) -> bool:
        duplicate = data == self._last and (latched or now - self._at <= self.window)
        if not duplicate:
            self._last, self._at = data, now
        return duplicate
