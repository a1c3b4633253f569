"""The plant core without ROS: watchdog, lockstep command matching, sensors, clutch plan, latency."""
import numpy as np

from dvsa_sim.clutch import ClutchPlan
from dvsa_sim.model import ActuatorParams
from dvsa_sim.plant import Plant, Sensor

DT = 1e-3
DT_NS = 1_000_000


def test_watchdog_zeroes_torque_after_command_timeout_and_clears_on_a_fresh_command():
    plant = Plant(ActuatorParams(), DT, bits=7, command_timeout=0.005)
    plant.offer_command(np.array([1.0, 0.0]), 0, now=0.0)
    applied = []
    for _ in range(8):
        events = plant.step()
        applied.append(plant.actuator.applied[0])
        if events:
            assert "6.0 ms old" in events[0].message or "applying it" in events[0].message
    # The command of stamp 0 is applied while its age <= 5 ms (steps at stamps 0..5), then zero.
    assert applied == [1.0] * 6 + [0.0] * 2 and plant.tripped
    plant.offer_command(np.array([2.0, 0.0]), plant.stamp_ns, now=0.0)
    events = plant.step()
    assert not plant.tripped and plant.actuator.applied[0] == 2.0 and "fresh command" in events[0].message


def test_lockstep_takes_only_the_command_answering_the_waiting_state():
    plant = Plant(ActuatorParams(), DT, bits=7, lockstep=True)
    taken, _ = plant.offer_command(np.array([1.0, 0.0]), 5 * DT_NS, now=0.0)
    assert not taken and plant.stale == 1 and plant.actuator.step_count == 0
    taken, _ = plant.offer_command(np.array([1.0, 0.0]), 0, now=0.0)  # unstamped: "now"
    assert taken and plant.actuator.step_count == 1 and plant.stamp_ns == DT_NS


def test_a_scheduled_switch_lands_on_the_step_of_its_time_and_says_so():
    plant = Plant(ActuatorParams(), DT, bits=2, lockstep=True)
    plant.set_plan(ClutchPlan(2, 0.0, ((0.003, 5),)))
    for k in range(3):
        _, events = plant.offer_command(np.zeros(2), k * DT_NS, now=0.0)
    assert plant.actuator.bits == 5 and "clutches 2 -> 5 at t = 0.003 s" in events[-1].message


def test_sensor_quantizes_and_draws_noise_once_per_step():
    sensor = Sensor(encoder_counts=4096, angle_noise=0.0)
    res = 2 * np.pi / 4096
    assert sensor.measure([0.6 * res, 1.4 * res], step=0) == [res, res]
    noisy = Sensor(angle_noise=1e-3, seed=3)
    a, b, c = noisy.measure([0.0, 0.0], 1), noisy.measure([0.0, 0.0], 1), noisy.measure([0.0, 0.0], 2)
    assert a == b and a != c  # a re-announced state reads the same: seeded runs reproduce


def test_latency_is_the_arrival_of_a_command_minus_the_publish_of_its_state():
    plant = Plant(ActuatorParams(), DT, bits=7)
    plant.published(now=10.0)
    plant.offer_command(np.zeros(2), plant.stamp_ns, now=10.0004)
    assert plant.latency.commands == 1 and abs(plant.latency.total.maximum - 4e-4) < 1e-12
