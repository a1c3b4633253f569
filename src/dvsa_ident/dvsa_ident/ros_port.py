"""The identification port over the graph: services to act, topics to confirm and record.

Used by the ``identifier`` node: its callbacks hand every ``joint_states`` and ``actuator_state``
sample to :class:`RosPort` (which only stores it), and the procedure, on the node's worker thread,
calls the port, whose bounded waits sleep while the executor spins in the main thread.
Recording answers every joint state with a zero ``torque_command`` stamped with it: in lockstep
that is what advances the plant; in realtime it is a harmless zero.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from dvsa_common import names, service
from dvsa_interfaces.srv import Clamp, ResetState, SetStiffness
from dvsa_sim.model import JOINTS
from rclpy.node import Node

from .errors import ExperimentError

POLL = 0.02  # [s] granularity of the bounded waits (they also watch for the stop event)


@dataclass(frozen=True)
class Timeouts:
    service: float = 5.0    # wall s for a service answer or for actuator_state to confirm it
    record: float = 60.0    # wall s per recorded ringdown
    skip_time: float = 0.02  # graph s after the reset left out of the trace (realtime: states in flight)


class RosPort:
    """:class:`~dvsa_ident.procedure.ActuatorPort` through ``clutch_manager`` and ``plant``."""

    SERVICES = {names.SET_STIFFNESS: SetStiffness, names.CLAMP: Clamp, names.RESET: ResetState}

    def __init__(self, node: Node, answer: Callable[[int], None], stop: threading.Event,
                 timeouts: Timeouts = Timeouts()) -> None:
        self.node = node
        self._answer = answer  # publish a zero torque_command for the state of this stamp [ns]
        self._stop = stop
        self.timeouts = timeouts
        self.clients = {n: node.create_client(t, n) for n, t in self.SERVICES.items()}
        self._lock = threading.Lock()
        self._state_cond = threading.Condition()
        self.latest_ns: int | None = None
        self._answering = self._recording = False
        self._record_after_ns = self._record_end_ns = 0
        self._joint = 0
        self._times: list[int] = []
        self._angles: list[float] = []
        self._bad_samples = 0
        self._recorded = threading.Event()
        self._plant_state: tuple[int, bool, bool] | None = None  # (bits, motor_clamped, load_clamped)
        self._skipped_steps = 0  # realtime plant: steps skipped after a stall (time jumps, physics does not)

    # -- samples from the node's callbacks (store only) ---------------------------------------------
    def on_actuator_state(self, bits: int, motor_clamped: bool, load_clamped: bool, skipped_steps: int) -> None:
        with self._state_cond:
            self._plant_state = (bits, motor_clamped, load_clamped)
            self._skipped_steps = skipped_steps
            self._state_cond.notify_all()

    def on_joint_state(self, stamp: int, joint_names: Sequence[str], position: Sequence[float]) -> bool:
        """Store a sample; True when it must be answered (with a zero command of its stamp)."""
        with self._lock:
            self.latest_ns = stamp
            if not self._answering:
                return False
            if self._recording and stamp > self._record_after_ns and (not self._times or stamp > self._times[-1]):
                try:
                    angle = position[list(joint_names).index(JOINTS[self._joint])]
                except (ValueError, IndexError):
                    self._bad_samples += 1
                else:
                    self._times.append(stamp)
                    self._angles.append(float(angle))
                    if stamp >= self._record_end_ns:
                        self._recording = False
                        self._recorded.set()
            return True

    def stop_answering(self) -> None:
        with self._lock:
            self._answering = self._recording = False

    # -- waiting ----------------------------------------------------------------------------------
    def wait(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Until ``condition()`` holds, at most ``timeout`` wall seconds, or until the stop event."""
        deadline = time.monotonic() + timeout
        while not condition():
            left = deadline - time.monotonic()
            if self._stop.is_set() or left <= 0:
                return condition()
            time.sleep(min(0.002, left))
        return True

    def missing(self) -> list[str]:
        """The services and topics the experiments use that are not on the graph yet."""
        ns = self.node.get_namespace().rstrip("/")
        gone = [f"service {ns}/{n}" for n, c in self.clients.items() if not c.service_is_ready()]
        return gone + [f"topic {ns}/{t} (no publisher)" for t in (names.JOINT_STATES, names.ACTUATOR_STATE)
                       if self.node.count_publishers(t) == 0]

    def _call(self, name: str, request: Any, what: str) -> Any:
        try:
            full = f"{self.node.get_namespace().rstrip('/')}/{name}"
            return service.call(self.clients[name], request, self.timeouts.service, self.wait, what, full)
        except service.ServiceError as exc:
            raise ExperimentError(str(exc)) from None

    def _await_plant_state(self, predicate: Callable[[tuple[int, bool, bool]], bool], what: str) -> None:
        deadline = time.monotonic() + self.timeouts.service
        with self._state_cond:
            while not (self._plant_state is not None and predicate(self._plant_state)):
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set():
                    raise ExperimentError(f"no {what} within {self.timeouts.service:g} s "
                                          f"(last seen: {self._describe_state()})")
                self._state_cond.wait(min(left, POLL))

    def _describe_state(self) -> str:
        s = self._plant_state
        if s is None:
            return "no actuator_state received"
        return f"bits {s[0]}, clamped {'motor' if s[1] else 'load' if s[2] else 'none'}"

    # -- the port ---------------------------------------------------------------------------------
    def set_bits(self, bits: int) -> float:
        reply = self._call(names.SET_STIFFNESS, SetStiffness.Request(bits=bits), f"set_stiffness({bits})")
        self._await_plant_state(lambda s: s[0] == bits, f"actuator_state showing bits {bits}")
        return float(reply.k_eq)

    def clamp(self, joint: str) -> None:
        self._call(names.CLAMP, Clamp.Request(joint=joint), f"clamp {joint}")
        if joint == "none":
            return
        want = (joint == "motor", joint == "load")
        self._await_plant_state(lambda s: s[1:] == want, f"actuator_state showing the {joint} clamped")

    def ringdown(self, joint: str, position: Sequence[float], duration: float) -> tuple[np.ndarray, np.ndarray]:
        """Reset to the IC, then answer every state with zero torque and record ``joint``."""
        with self._lock:
            self._times, self._angles, self._bad_samples = [], [], 0
            self._joint = JOINTS.index(joint)
            self._recorded.clear()
        position = list(position)
        self._call(names.RESET, ResetState.Request(position=position, velocity=[0.0, 0.0]), f"reset to {position} rad")
        skip_ns, length_ns = int(round(self.timeouts.skip_time * 1e9)), int(round(duration * 1e9))
        skipped_before = self._skipped_steps
        with self._lock:
            latest = self.latest_ns
            # samples stamped after the newest state seen when the reset was confirmed are post-reset
            self._record_after_ns = (latest if latest is not None else -1) + skip_ns
            self._record_end_ns = self._record_after_ns + length_ns
            self._answering = self._recording = True
        if latest is not None:
            self._answer(latest)  # the plant may be waiting on a state we already have
        got = self.wait(self._recorded.is_set, self.timeouts.record)
        with self._lock:
            self._answering = self._recording = False
            times, angles, bad = np.array(self._times, dtype=np.int64), np.array(self._angles), self._bad_samples
        if bad:
            self.node.get_logger().warning(f"{bad} joint_states without the {joint} joint ignored")
        skipped = self._skipped_steps - skipped_before
        if skipped > 0:
            raise ExperimentError(f"the plant skipped {skipped} steps during the ringdown (a stall longer than "
                                  "its max_catch_up): its stamps no longer follow the physics, trace discarded")
        if not got:
            span = (times[-1] - times[0]) * 1e-9 if times.size > 1 else 0.0
            raise ExperimentError(f"recorded only {times.size} samples ({span:.3f} s of the {duration:g} s "
                                  f"of graph time) within record_timeout {self.timeouts.record:g} s wall: "
                                  "is the plant stepping (lockstep: is anything else commanding it)?")
        return (times - times[0]) * 1e-9, angles
