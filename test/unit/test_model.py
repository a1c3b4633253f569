"""The actuator model against closed forms (paper eqs. 1-8)."""
import math

import numpy as np
import pytest

from dvsa_sim import model
from dvsa_sim.actuator import Actuator
from dvsa_common.config import default_parameter_file
from dvsa_sim.config import load_actuator_params
from dvsa_sim.errors import InvalidBitsError, InvalidCommandError, InvalidStateError, UnknownJointError
from dvsa_sim.model import ActuatorParams

P = ActuatorParams()


def ringdown(x0: float, inertia: float, damping: float, stiffness: float, t: np.ndarray) -> np.ndarray:
    """Released from rest at x0: x = x0 e^{-zeta wn t} (cos wd t + zeta wn / wd sin wd t)."""
    wn = math.sqrt(stiffness / inertia)
    zeta = damping / (2 * math.sqrt(stiffness * inertia))
    wd = wn * math.sqrt(1 - zeta**2)
    return x0 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))


@pytest.mark.parametrize("side", ["motor", "load"])
@pytest.mark.parametrize("bits", [1, 4, 7])
def test_clamped_ringdown_matches_closed_form_to_1e_9_rad(side, bits):
    # ZOH is exact for a linear plant with zero input, so only float rounding remains.
    act = Actuator(P, bits=bits)
    act.clamp("load" if side == "motor" else "motor")
    x0 = 0.1
    act.reset([x0, 0.0] if side == "motor" else [0.0, x0])
    idx = 0 if side == "motor" else 1
    inertia = P.motor_inertia if side == "motor" else P.load_inertia
    damping = P.motor_damping if side == "motor" else P.load_damping
    n = 3000
    xs = np.empty(n)
    for k in range(n):
        act.step([0.0, 0.0])
        xs[k] = act.snapshot().position[idx]
    t = np.arange(1, n + 1) * act.dt
    expected = ringdown(x0, inertia, damping, P.gear_ratio * bits * P.k0, t)
    assert np.max(np.abs(xs - expected)) < 1e-9
    held = act.snapshot().position[1 - idx]
    assert held == 0.0


def test_without_damping_energy_stays_constant():
    # Energy of an undamped ZOH step is conserved up to rounding: 1e-9 relative over 5000 steps.
    p = ActuatorParams(motor_damping=0.0, load_damping=0.0)
    act = Actuator(p, bits=5)
    act.reset([0.1, -0.05], [0.3, 0.0])

    def energy() -> float:
        q = act.q
        return 0.5 * (p.motor_inertia * q[1] ** 2 + p.load_inertia * q[3] ** 2
                      + p.gear_ratio * 5 * p.k0 * (q[0] - q[2]) ** 2)

    e0 = energy()
    for _ in range(5000):
        act.step([0.0, 0.0])
    assert energy() == pytest.approx(e0, rel=1e-9)


def test_engaging_a_spring_mid_motion_keeps_spring_torque_continuous():
    act = Actuator(P, bits=2)
    act.reset([0.1, 0.0])
    for _ in range(7):
        act.step([1.0, 0.0])
    before = act.spring_torque
    act.set_bits(7)  # springs 0 and 2 engage at the current deflection
    assert act.spring_torque == pytest.approx(before, abs=1e-12)
    assert act.snapshot().engage_deflection[0] == pytest.approx(act.deflection)
    # One step later the torque has moved by exactly N*K_eq(7)*(change of deflection): no jump term.
    delta0 = act.deflection
    act.step([1.0, 0.0])
    expected = before + P.gear_ratio * 7 * P.k0 * (act.deflection - delta0)
    assert act.spring_torque == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("bits", range(8))
def test_each_bit_level_gives_k_eq_bits_times_k0(bits):
    assert model.k_eq(bits, P.k0) == pytest.approx(bits * P.k0)
    assert sum(model.spring_stiffnesses(bits, P.k0)) == pytest.approx(bits * P.k0)
    a, _ = model.state_space(P, bits)
    assert a[1, 0] == pytest.approx(-P.gear_ratio * bits * P.k0 / P.motor_inertia)


def test_all_springs_give_35_nm_at_10_degrees():
    # DESIGN.md: K0 chosen so that 7*K0*N at 10 deg is the paper's 35 N*m saturation (to 0.1 %).
    assert model.spring_torque(math.radians(10), 7, np.zeros(3), P) == pytest.approx(35.0, rel=1e-3)


def test_backlash_gives_zero_torque_inside_the_gap():
    p = ActuatorParams(backlash=0.01)
    assert model.spring_torque(0.009, 7, np.zeros(3), p) == 0.0
    assert model.spring_torque(-0.009, 7, np.zeros(3), p) == 0.0
    assert model.spring_torque(0.02, 7, np.zeros(3), p) == pytest.approx(p.gear_ratio * 7 * p.k0 * 0.01)


def test_backlash_substeps_converge_to_exact_step_when_gap_is_zero():
    # With a vanishing gap RK4 must agree with the exact ZOH step (1e-8 rad over 1000 steps).
    exact, rk = Actuator(P, bits=3), Actuator(ActuatorParams(backlash=1e-12), bits=3)
    for act in (exact, rk):
        act.reset([0.05, 0.0])
        for _ in range(1000):
            act.step([0.5, -0.2])
    assert np.max(np.abs(exact.q - rk.q)) < 1e-8


def test_torques_saturate_at_the_limit():
    act = Actuator(P)
    assert act.step([100.0, -100.0]).tolist() == [35.0, -35.0]


def test_reset_of_a_clamped_joint_moves_the_hold():
    act = Actuator(P, bits=7)
    act.clamp("load")
    act.reset([0.0, 0.2])
    for _ in range(100):
        act.step([0.0, 0.0])
    assert act.snapshot().position[1] == 0.2
    assert act.snapshot().velocity[1] == 0.0


@pytest.mark.parametrize("call, error", [
    (lambda a: a.set_bits(8), InvalidBitsError),
    (lambda a: a.set_bits(-1), InvalidBitsError),
    (lambda a: a.clamp("elbow"), UnknownJointError),
    (lambda a: a.reset([0.1]), InvalidStateError),
    (lambda a: a.reset([float("nan"), 0.0]), InvalidStateError),
    (lambda a: a.step([float("inf"), 0.0]), InvalidCommandError),
    (lambda a: a.step([1.0, 2.0, 3.0]), InvalidCommandError),
])
def test_bad_input_is_refused_and_the_state_is_untouched(call, error):
    act = Actuator(P, bits=3)
    act.reset([0.05, 0.01])
    act.step([0.2, 0.0])
    before = (act.q.copy(), act.phi.copy(), act.bits, act.step_count)
    with pytest.raises(error):
        call(act)
    assert np.array_equal(act.q, before[0]) and np.array_equal(act.phi, before[1])
    assert (act.bits, act.step_count) == before[2:]


def test_config_file_matches_the_model_defaults():
    assert load_actuator_params(default_parameter_file()) == ActuatorParams()
