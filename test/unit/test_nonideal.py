"""The non-ideal plant (PlantEffects) against independent closed forms.

Each closed form is derived here from the ODE of one joint with the other clamped (or a free
inertia), without the actuator's mode machinery; the actuator is exact between events and
locates events to 1e-14 s, so agreement is expected to rounding (~1e-13 rad): 1e-9 rad leaves
a wide margin and is the tolerance the exact ZOH path is held to in test_model.py.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dvsa_sim import model
from dvsa_sim.actuator import Actuator
from dvsa_common.config import config_dir, node_parameters
from dvsa_sim.errors import ConfigError
from dvsa_sim.model import ActuatorParams, PlantEffects

P = ActuatorParams()
EXACT = 1e-9  # [rad], see the module docstring


def clamped(effects: PlantEffects, bits: int, side: str, x0: float, params: ActuatorParams = P,
            dt: float = 1e-3) -> Actuator:
    act = Actuator(params, dt, bits=bits, effects=effects)
    act.clamp("load" if side == "motor" else "motor")
    act.reset([x0, 0.0] if side == "motor" else [0.0, x0])
    return act


def run(act: Actuator, n: int, torque=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(positions, velocities), each (n, 2), after each of n steps."""
    pos, vel = np.empty((n, 2)), np.empty((n, 2))
    for k in range(n):
        act.step(torque)
        pos[k], vel[k] = act.q[[0, 2]], act.q[[1, 3]]
    return pos, vel


def side_values(side: str, params: ActuatorParams = P) -> tuple[float, float, int]:
    if side == "motor":
        return params.motor_inertia, params.motor_damping, 0
    return params.load_inertia, params.load_damping, 1


# -- all effects off: today's path, bit for bit ------------------------------------------------
def test_with_all_effects_off_the_step_is_bit_identical_to_today():
    rng = np.random.default_rng(3)
    plain, off = Actuator(P, bits=3), Actuator(P, bits=3, effects=PlantEffects())
    assert "step" not in off.__dict__  # the class's exact ZOH step, not the effects' one
    for act in (plain, off):
        act.reset([0.05, -0.02], [0.1, 0.0])
    for k in range(3000):
        u = rng.normal(0.0, 2.0, 2)
        if k == 1000:
            for act in (plain, off):
                act.set_bits(6)
        if k == 2000:
            for act in (plain, off):
                act.clamp("load")
        assert plain.step(u).tolist() == off.step(u).tolist()
        assert plain.q.tolist() == off.q.tolist()


# -- Coulomb plus viscous friction: piecewise analytic, half-cycle by half-cycle -----------------
def coulomb_ringdown(x0: float, inertia: float, damping: float, k: float, fc: float,
                     t: np.ndarray) -> tuple[np.ndarray, float, float]:
    """I x'' + B x' + F_c sign(x') + k x = 0 released from rest at x0.

    Each half-cycle starts at rest at X and moves in s = -sign(X): an underdamped oscillation
    about x_eq = -s F_c / k = sign(X) F_c / k lasting exactly pi / omega_d, ending at rest at
    X' = x_eq - (X - x_eq) exp(-sigma pi / omega_d). At rest with |k X| <= F_c it sticks.
    Returns x(t), the time it sticks and where.
    """
    sigma = damping / (2 * inertia)
    wd = math.sqrt(k / inertia - sigma**2)
    x = np.empty_like(t)
    start, big_x = 0.0, x0
    while abs(k * big_x) > fc:
        x_eq = math.copysign(fc / k, big_x)
        end = start + math.pi / wd
        sel = (t >= start) & (t < end)
        tau = t[sel] - start
        x[sel] = x_eq + (big_x - x_eq) * np.exp(-sigma * tau) * (np.cos(wd * tau) + sigma / wd * np.sin(wd * tau))
        start, big_x = end, x_eq - (big_x - x_eq) * math.exp(-sigma * math.pi / wd)
    x[t >= start] = big_x
    return x, start, big_x


@pytest.mark.parametrize("side", ["motor", "load"])
@pytest.mark.parametrize("bits,fc", [(1, 0.3), (4, 0.2), (7, 0.5)])
def test_coulomb_viscous_ringdown_matches_the_half_cycle_closed_form(side, bits, fc):
    inertia, damping, i = side_values(side)
    k = P.gear_ratio * bits * P.k0
    friction = (fc, 0.0) if side == "motor" else (0.0, fc)
    act = clamped(PlantEffects(coulomb_friction=friction), bits, side, 0.2)
    n = 3000
    pos, vel = run(act, n)
    t = np.arange(1, n + 1) * act.dt
    expected, stick_t, stick_x = coulomb_ringdown(0.2, inertia, damping, k, fc, t)
    assert stick_t < t[-1] - 0.5, "the ringdown must end stuck inside the record"
    assert np.max(np.abs(pos[:, i] - expected)) < EXACT
    after = t > stick_t + act.dt
    # stuck inside the band |k x| <= F_c, exactly: no chatter, zero velocity, same float
    assert abs(k * stick_x) <= fc
    assert np.all(pos[after, i] == pos[-1, i]) and np.all(vel[after, i] == 0.0)


def test_a_joint_at_rest_below_the_friction_level_does_not_move_until_the_lag_lets_it():
    # Stiction: |T - k x0| < F_c keeps the motor exactly still. With a lag tau the motor torque
    # T(t) = u (1 - exp(-t / tau)) reaches F_c + k x0 at t* = -tau ln(1 - (F_c + k x0) / u):
    # the joint must stay put until the step containing t* and move in it.
    fc, tau, bits, x0 = 0.4, 0.02, 2, 0.001
    k = P.gear_ratio * bits * P.k0
    act = clamped(PlantEffects(coulomb_friction=(fc, 0.0), torque_lag=tau), bits, "motor", x0)
    u = 1.5
    t_star = -tau * math.log(1 - (fc + k * x0) / u)
    pos, vel = run(act, 100, (u, 0.0))
    k_star = int(t_star / act.dt)  # steps 0..k_star-1 end before t*
    assert np.all(pos[:k_star, 0] == x0) and np.all(vel[:k_star, 0] == 0.0)
    assert vel[k_star, 0] > 0.0
    # and a joint held by friction against a constant torque stays put for good
    held = clamped(PlantEffects(coulomb_friction=(fc, 0.0)), bits, "motor", x0)
    pos, vel = run(held, 2000, (0.9 * fc + k * x0, 0.0))
    assert np.all(pos[:, 0] == x0) and np.all(vel[:, 0] == 0.0)


# -- first-order lag and delay -----------------------------------------------------------------
def test_first_order_lag_step_response_is_the_exact_exponential():
    # A free inertia (bits 0, no damping) under the lagged torque T(t) = u (1 - exp(-t/tau)):
    # omega(t) = (u / I) (t - tau (1 - exp(-t/tau))); the step returns T averaged over the step.
    p = ActuatorParams(motor_damping=0.0, load_damping=0.0)
    tau, u = 0.015, 2.0
    act = Actuator(p, bits=0, effects=PlantEffects(torque_lag=tau))
    n = 200
    applied = np.array([act.step([u, 0.0])[0] for _ in range(n)])
    t = np.arange(1, n + 1) * act.dt
    omega = u / p.motor_inertia * (t[-1] - tau * (1 - math.exp(-t[-1] / tau)))
    assert act.q[1] == pytest.approx(omega, rel=1e-12)
    assert act._effects.motor_torque == pytest.approx(u * (1 - math.exp(-t[-1] / tau)), rel=1e-12)
    lo = t - act.dt  # mean of u (1 - exp(-s / tau)) over [lo, lo + dt]
    mean = u * (1 - tau / act.dt * np.exp(-lo / tau) * (1 - math.exp(-act.dt / tau)))
    assert np.max(np.abs(applied - mean)) < 1e-12


@pytest.mark.parametrize("delay", [1, 3, 17])
def test_a_delay_of_d_steps_shifts_the_applied_torque_by_exactly_d_steps(delay):
    rng = np.random.default_rng(delay)
    cmd = rng.normal(0.0, 3.0, (400, 2))
    late = Actuator(P, bits=5, effects=PlantEffects(torque_delay_steps=delay))
    ideal = Actuator(P, bits=5)
    shifted = np.vstack([np.zeros((delay, 2)), cmd[:-delay]])
    applied = np.array([late.step(c) for c in cmd])
    assert np.array_equal(applied, shifted)
    for c in shifted:
        ideal.step(c)
    # the states differ only by rounding: the effects path takes its own (equal) exact ZOH
    assert np.max(np.abs(late.q - ideal.q)) < 1e-12


# -- gear efficiency by the direction of power flow ----------------------------------------------
@pytest.mark.parametrize("eta", [0.95, 0.8])
@pytest.mark.parametrize("side", ["motor", "load"])
def test_lossy_mesh_ringdown_loses_a_factor_eta_each_half_cycle(eta, side):
    # No damping, no friction. Returning (spring drives the joint: stiffness eta k) from rest at
    # X: x = X cos(w1 t), w1 = sqrt(eta k / I), reaches 0 at pi / (2 w1) with speed X w1; then
    # winding (joint drives the spring: k / eta): x = -(X w1 / w2) sin(w2 t), w2 = sqrt(k / (eta I)),
    # to rest at -X w1 / w2 = -eta X after pi / (2 w2).
    p = ActuatorParams(motor_damping=0.0, load_damping=0.0)
    inertia, _, i = side_values(side, p)
    k = p.gear_ratio * 3 * p.k0
    act = clamped(PlantEffects(gear_efficiency=eta), 3, side, 0.1, p)
    n = 1500
    pos, _ = run(act, n)
    t = np.arange(1, n + 1) * act.dt
    w1, w2 = math.sqrt(eta * k / inertia), math.sqrt(k / (eta * inertia))
    q1, q2 = math.pi / (2 * w1), math.pi / (2 * w2)
    expected = np.empty(n)
    start, big_x = 0.0, 0.1
    while start < t[-1]:
        a = (t >= start) & (t < start + q1)
        b = (t >= start + q1) & (t < start + q1 + q2)
        expected[a] = big_x * np.cos(w1 * (t[a] - start))
        expected[b] = -big_x * w1 / w2 * np.sin(w2 * (t[b] - start - q1))
        start, big_x = start + q1 + q2, -eta * big_x
    assert np.max(np.abs(pos[:, i] - expected)) < EXACT


@pytest.mark.parametrize("eta", [1.0, 0.9, 0.75, 0.7])
def test_efficiency_scales_the_transmitted_torque_by_eta_driving_and_1_over_eta_back_driven(eta):
    # Constant T from rest at zero deflection, load clamped, no damping. Winding (motor drives
    # the spring) I x'' = T - (k / eta) x peaks at x_max = 2 T eta / k after pi / w2: the spring
    # then holds 1/2 k x_max**2 = eta * (work T x_max). Returning (spring drives the motor)
    # I x'' = T - eta k x turns at x_min = 2 T / (eta k) - x_max; there the work against T is
    # eta times the spring energy released. It only returns if eta k x_max > T, i.e. eta > 1/sqrt(2):
    # below, the mesh self-locks and the motor stays at x_max.
    p = ActuatorParams(motor_damping=0.0, load_damping=0.0)
    k, torque, inertia = p.gear_ratio * 2 * p.k0, 1.0, p.motor_inertia
    w1, w2 = math.sqrt(eta * k / inertia), math.sqrt(k / (eta * inertia))
    n = 200
    act = Actuator(p, math.pi / w2 / n, bits=2, effects=PlantEffects(gear_efficiency=eta))
    act.clamp("load")
    for _ in range(n):
        act.step([torque, 0.0])
    x_max = act.q[0]
    assert x_max == pytest.approx(2 * torque * eta / k, rel=1e-9)
    assert 0.5 * k * x_max**2 / (torque * x_max) == pytest.approx(eta, rel=1e-9)
    back = Actuator(p, math.pi / w1 / n, bits=2, effects=PlantEffects(gear_efficiency=eta))
    back.clamp("load")
    back.reset([x_max, 0.0])
    for _ in range(n):
        back.step([torque, 0.0])
    x_min = back.q[0]
    if 2 * eta**2 <= 1:
        assert x_min == x_max and back.q[1] == 0.0
        return
    assert x_min == pytest.approx(2 * torque / (eta * k) - x_max, rel=1e-9, abs=1e-12)
    released = 0.5 * k * (x_max**2 - x_min**2)
    assert torque * (x_max - x_min) == pytest.approx(eta * released, rel=1e-9)


def test_with_every_effect_on_the_plant_only_loses_energy():
    # Passivity: friction, damping and lossy meshes dissipate, so the stored energy can never
    # grow by more than the work the (held, delayed) inputs did: u . (theta_end - theta_start).
    eff = PlantEffects(coulomb_friction=(0.1, 0.05), gear_efficiency=0.85, torque_delay_steps=2)
    act = Actuator(P, bits=5, effects=eff)
    act.reset([0.05, -0.03], [1.0, -0.5])
    rng = np.random.default_rng(7)

    def energy() -> float:
        q = act.q
        return 0.5 * (P.motor_inertia * q[1] ** 2 + P.load_inertia * q[3] ** 2
                      + P.gear_ratio * 5 * P.k0 * (q[0] - q[2]) ** 2)

    e0, work = energy(), 0.0
    for _ in range(2000):
        before = act.q[[0, 2]].copy()
        applied = act.step(rng.normal(0.0, 1.0, 2))
        work += float(applied @ (act.q[[0, 2]] - before))
        assert energy() - e0 <= work + 1e-12
    assert act._effects.events > 10  # reversals and power-flow changes were located


def test_backlash_with_effects_matches_a_tight_ode_solution():
    # Gap edges are events in the effects path. Reference: scipy's DOP853 on eqs. 7-8 with the
    # dead zone (rtol 1e-13, max step 20 us so no kink is stepped over; its own error ~1e-10 rad).
    # Friction of 1e-12 N*m switches the effects path on without changing the physics (< 1e-12).
    # (The RK4 backlash path is 8e-8 rad off here: its 200 sub-steps cross the kinks blindly.)
    p = ActuatorParams(backlash=0.004)
    ev = Actuator(p, bits=5, effects=PlantEffects(coulomb_friction=(1e-12, 1e-12)))
    ev.reset([0.03, 0.0], [0.0, 0.2])
    q, phi = ev.q.copy(), np.zeros(3)
    for k in range(300):
        u = np.array([0.5 * math.sin(20e-3 * k), -0.2])
        ev.step(u)
        q = solve_ivp(lambda t, y: model.accelerations(y, u, 5, phi, p), (0.0, 1e-3), q, method="DOP853",
                      rtol=1e-13, atol=1e-15, max_step=2e-5).y[:, -1]
    assert np.max(np.abs(ev.q - q)) < 1e-8
    assert ev._effects.events > 4


# -- parameters: table, constructor, refusals ----------------------------------------------------
def test_every_effect_is_described_as_a_parameter_with_its_default_off():
    fields = {f.name: f for f in dataclasses.fields(PlantEffects)}
    assert set(fields) == {"coulomb_friction", "gear_efficiency", "torque_lag", "torque_delay_steps"}
    assert PlantEffects.from_parameters({n: f.default for n, f in fields.items()}) == PlantEffects()
    assert not PlantEffects().enabled
    for f in fields.values():  # description with its unit, and the default inside the stated range
        lo, hi = f.metadata["minimum"], f.metadata["maximum"]
        value = min(f.default) if isinstance(f.default, tuple) else f.default
        assert "[" in f.metadata["description"] and (lo is None or lo <= value) and (hi is None or value <= hi)


def test_the_realistic_profile_loads_into_the_model():
    values = node_parameters(config_dir() / "profiles" / "realistic.yaml", "plant")
    eff = PlantEffects.from_parameters(values)
    assert eff.enabled and eff.gear_efficiency < 1 and min(eff.coulomb_friction) > 0
    assert values["encoder_counts"] == 4096 and values["angle_noise"] > 0 and values["backlash"] >= 0
    assert set(PlantEffects.field_names()) <= set(values)


@pytest.mark.parametrize("values, words", [
    ({"gear_efficiency": 1.2}, ["gear_efficiency", "(0, 1]", "1.2"]),
    ({"gear_efficiency": 0.0}, ["gear_efficiency", "(0, 1]"]),
    ({"gear_efficiency": float("nan")}, ["gear_efficiency", "(0, 1]"]),
    ({"coulomb_friction": [-0.1, 0.0]}, ["coulomb_friction", "[0, inf)", "-0.1"]),
    ({"coulomb_friction": [0.1]}, ["coulomb_friction", "[motor, load]"]),
    ({"coulomb_friction": "00"}, ["coulomb_friction", "[motor, load]"]),
    ({"torque_lag": -0.001}, ["torque_lag", "[0, inf)", "-0.001"]),
    ({"torque_delay_steps": 1.5}, ["torque_delay_steps", "integer", "1.5"]),
    ({"torque_delay_steps": -1}, ["torque_delay_steps", "[0,"]),
])
def test_bad_effect_values_are_refused_with_name_and_range(values, words):
    with pytest.raises(ConfigError) as err:
        PlantEffects.from_parameters(values)
    for w in words:
        assert w in str(err.value)


def test_effects_do_not_touch_the_nominal_model_controllers_read():
    assert model.ActuatorParams.field_names() == ActuatorParams().field_names()
    assert not set(PlantEffects.field_names()) & set(ActuatorParams.field_names())
