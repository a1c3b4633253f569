"""``clutch_manager``: owns the stiffness plan and publishes it, latched, on ``clutch_state``.

The whole plan (bits now, switches to come) travels in one message, so the plant switches all
three clutches on one step and a scheduled switch lands on the step at its time. On start the
manager learns the bits the plant actually has (the plant is the source of truth) before it
publishes anything, so a restart never switches the clutches.
"""
from __future__ import annotations

from typing import Any

from dvsa_interfaces.msg import ActuatorState, ClutchState
from dvsa_interfaces.srv import ScheduleStiffness, SetStiffness
from rclpy.node import Node

from dvsa_common import names, qos
from .clutch import ClutchPlan, validate_schedule
from .errors import DvsaInputError
from .model import ActuatorParams, check_bits, engaged, k_eq
from dvsa_common.rosutil import declare, declare_field, from_ns, run_node


class ClutchManagerNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        kwargs.setdefault("namespace", names.NAMESPACE)
        super().__init__(names.CLUTCH_MANAGER, **kwargs)
        self.k0 = declare_field(self, ActuatorParams, "k0")
        self.initial_bits = declare(self, "initial_bits", 0, "bits to publish if no plant is on the graph after learn_timeout",
                                    minimum=0, maximum=7)
        self.learn_timeout = declare(self, "learn_timeout", 10.0, "seconds to wait for the plant's bits at start "
                                     "(long: a loaded host can take seconds to match a restarted manager)",
                                     minimum=0.0)
        self.plan: ClutchPlan | None = None
        self._timeouts = 0
        self._pub = self.create_publisher(ClutchState, names.CLUTCH_STATE, qos.LATCHED)
        self._learn_sub = self.create_subscription(ActuatorState, names.ACTUATOR_STATE, self._learn, qos.STREAM)
        self.create_service(SetStiffness, names.SET_STIFFNESS, self._on_set)
        self.create_service(ScheduleStiffness, names.SCHEDULE_STIFFNESS, self._on_schedule)
        # Wall-clock timer: under sim time the clock may not run until the plant is up.
        self._learn_timer = self.create_timer(max(self.learn_timeout, 1e-3), self._learn_timed_out,
                                              clock=self._wall_clock())
        self.create_timer(0.01, self._fold_passed_switches)

    def _wall_clock(self):
        from rclpy.clock import Clock, ClockType

        return Clock(clock_type=ClockType.STEADY_TIME)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _bits_now(self) -> int:
        return self.plan.bits_at(self._now()) if self.plan else self.initial_bits

    # -- learning the plant's bits ---------------------------------------------------------------
    def _learn(self, msg: ActuatorState) -> None:
        if self.plan is None:
            self._adopt(ClutchPlan(int(msg.bits), self._now()), "learned from the plant")

    def _learn_timed_out(self) -> None:
        if self.plan is not None:
            return
        self._timeouts += 1
        if self.count_publishers(f"{names.NAMESPACE}/{names.ACTUATOR_STATE}") and self._timeouts < 5:
            # A plant is there but its state has not arrived yet (slow matching on a loaded host):
            # publishing initial_bits now could switch a running plant, so wait a while longer.
            # (Up to 5 timeouts: the endpoint seen may be a plant that just went away.)
            if self._timeouts == 1:
                self.get_logger().warning(f"plant seen but no actuator_state within {self.learn_timeout:g} s; "
                                          "still waiting to learn its bits")
            return
        self._adopt(ClutchPlan(self.initial_bits, self._now()),
                    f"no plant state within {self._timeouts * self.learn_timeout:g} s: initial_bits")

    def _adopt(self, plan: ClutchPlan, why: str) -> None:
        self.plan = plan
        self.destroy_subscription(self._learn_sub)
        self._learn_timer.cancel()
        self.get_logger().info(f"bits {plan.bits} ({why})")
        self._publish()

    # -- services ---------------------------------------------------------------------------------
    def _on_set(self, request: SetStiffness.Request, response: SetStiffness.Response) -> SetStiffness.Response:
        try:
            bits = check_bits(int(request.bits))
        except DvsaInputError as exc:
            # The answer carries the bits in force, which a refused request leaves as they are.
            response.success, response.message = False, f"{exc}; bits stay {self._bits_now()}"
            response.bits, response.k_eq = self._bits_now(), k_eq(self._bits_now(), self.k0)
            return response
        dropped = len(self.plan.schedule) if self.plan else 0
        self.plan = ClutchPlan(bits, self._now())
        self._publish()
        response.success, response.bits, response.k_eq = True, bits, k_eq(bits, self.k0)
        response.message = f"bits {bits} (K_eq {response.k_eq:g} N*m/rad) from the next plant step" + (
            f"; cancelled {dropped} scheduled switches" if dropped else "")
        self.get_logger().info(response.message)
        return response

    def _on_schedule(self, request: ScheduleStiffness.Request,
                     response: ScheduleStiffness.Response) -> ScheduleStiffness.Response:
        now = self._now()
        try:
            schedule = validate_schedule(list(request.times), list(request.bits), now)
        except DvsaInputError as exc:
            response.success, response.message = False, str(exc)
            return response
        current = self._bits_now()
        self.plan = ClutchPlan(current, now, schedule)
        self._publish()
        response.success = True
        response.message = "scheduled " + ", ".join(f"{b} at {t:.3f} s" for t, b in schedule)
        self.get_logger().info(response.message)
        return response

    # -- publishing -------------------------------------------------------------------------------
    def _fold_passed_switches(self) -> None:
        """Republish once a scheduled switch has passed, so the latched bits are the current ones."""
        if self.plan and self.plan.schedule:
            advanced = self.plan.advanced(self._now())
            if advanced is not self.plan:
                self.plan = advanced
                self._publish()

    def _publish(self) -> None:
        plan = self.plan
        assert plan is not None
        msg = ClutchState(bits=plan.bits, engaged=list(engaged(plan.bits)), k_eq=k_eq(plan.bits, self.k0))
        from_ns(int(round(plan.since * 1e9)), msg.stamp)
        msg.schedule_stamps = [from_ns(int(round(t * 1e9))) for t, _ in plan.schedule]
        msg.schedule_bits = [b for _, b in plan.schedule]
        self._pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run_node(ClutchManagerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
