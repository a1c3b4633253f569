"""One plant step with the non-ideal effects of :class:`~dvsa_sim.model.PlantEffects`.

Scheme: exact, event-located steps. With Coulomb friction, lossy gears and backlash the plant is
piecewise *linear*: once each joint's mode (sliding +, sliding -, stuck, held by a clamp), the
sign of the spring torque (which, with the direction of motion, fixes the direction of power
flow through each gear stage) and each spring's backlash zone are fixed, the dynamics are LTI
with constant input over the step, so the exact ZOH of that mode (``expm``, cached per mode)
advances the state. Every mode change is a zero crossing of a function that is linear in the
state (a velocity, the spring torque, a deflection at the gap edge, or a stuck joint's driving
torque reaching +-F_c). After each step those functions are checked; if one changed sign its
crossing is located by safeguarded Newton on the exact flow ``expm(M s)`` (to 1e-14 s), the state is
advanced to it, the mode switched, and the rest of the step taken in the new mode.

Why not fine fixed sub-steps: a reversal that falls inside a sub-step puts the wrong friction
sign on part of it, an O(h) error per reversal that sets the accuracy of the whole ringdown; and
a joint at rest in a sub-stepped integrator chatters about zero velocity unless it is snapped.
Here, stiction is a mode (velocity exactly 0, rows zeroed), so a joint whose driving torque
stays within +-F_c does not move at all, and between events the result is exact to rounding.
Events are rare (a reversal each half period, >= 14 ms here), so the step costs one cached
9x9 matrix-vector product and a few dot products, and ~0.3 ms at an event.

Augmented state ``z = [theta_m, omega_m, theta_L, omega_L, T_m, u_m, u_L, 1, c]``: T_m is the
motor torque after the first-order lag (equal to the command when the lag is 0), u the delayed
commands held over the step, c the rest-deflection (and gap) offset of the spring torque
``tau_s = N k_z (theta_m - theta_L) - c`` of the engaged springs outside their gap.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy.linalg import expm

from . import model
from .model import ActuatorParams, PlantEffects

STUCK, HELD, FREE = 0, 2, 3  # joint modes besides +1 / -1 (sliding in that direction)
_MAX_EVENTS = 32  # per step; a consistent mode sequence needs a handful at most
_T_TOL = 1e-14  # event-time tolerance [s]
_START_TOL = 1e-9  # a mode entered with an event function below -this is left at once (N*m, rad/s, rad)


class EffectStepper:
    """Advances (q, motor torque, delay line) over one step of ``dt`` with the effects on.

    Parameters
    ----------
    params : physical parameters (I, B, N, K0, backlash, torque limit).
    effects : the non-ideal effects.
    dt : step [s].
    """

    def __init__(self, params: ActuatorParams, effects: PlantEffects, dt: float) -> None:
        self.p, self.e, self.dt = params, effects, float(dt)
        self.eta = effects.gear_efficiency
        self.fc = effects.coulomb_friction
        self.motor_torque = 0.0  # T_m, the lag's state [N*m]
        self._delay: deque[np.ndarray] = deque([np.zeros(2)] * effects.torque_delay_steps)
        self._cache: dict[tuple, tuple] = {}
        self._mode: tuple | None = None
        self.events = 0  # located mode changes since construction (for benches and tests)

    def invalidate(self) -> None:
        """The state, clamps or clutches changed from outside: rebuild the mode at the next step."""
        self._mode = None
        self._cache.clear()  # its offsets hold phi

    # -- the mode -----------------------------------------------------------------------------
    def _free_code(self, j: int) -> bool:
        return self.fc[j] == 0.0 and self.eta == 1.0  # direction changes nothing: no events

    def _springs(self, bits: int, zones: tuple[int, ...], phi: np.ndarray) -> tuple[float, float]:
        """(N k_z, c) of the engaged springs outside their gap, in zone z_n (+1 / -1)."""
        k = model.spring_stiffnesses(bits, self.p.k0)
        b = self.p.backlash
        kz = sum(k[n] for n in range(model.N_SPRINGS) if zones[n])
        c = sum(k[n] * (phi[n] + zones[n] * b) for n in range(model.N_SPRINGS) if zones[n])
        return self.p.gear_ratio * kz, self.p.gear_ratio * c

    def _gain(self, j: int, sigma: int, s: int) -> float:
        """Factor on the spring torque felt by joint j moving in direction s (lossy mesh)."""
        if self.eta == 1.0:
            return 1.0
        torque_sign = -sigma if j == 0 else sigma  # tau_s pulls the motor back, drives the load
        return self.eta if torque_sign * s > 0 else 1.0 / self.eta

    def _rest(self, j: int, z: np.ndarray, sigma: int, nk: float) -> int:
        """Direction a joint at rest starts to move in (+1 / -1), or STUCK (stiction)."""
        tau = nk * (z[0] - z[2]) - z[8]
        tau_j, drive = (-tau, z[4]) if j == 0 else (tau, z[6])
        if self._gain(j, sigma, 1) * tau_j + drive > self.fc[j]:
            return 1
        if self._gain(j, sigma, -1) * tau_j + drive < -self.fc[j]:
            return -1
        return STUCK

    def _initial_mode(self, z: np.ndarray, bits: int, phi: np.ndarray, clamped: tuple[bool, bool]) -> tuple:
        b = self.p.backlash
        rate = z[1] - z[3]
        zones = []
        for n, on in enumerate(model.engaged(bits)):
            x = z[0] - z[2] - phi[n]
            if not on:
                zones.append(0)
            elif b == 0.0:
                zones.append(1)
            else:
                zones.append(1 if x > b or (x == b and rate > 0) else -1 if x < -b or (x == -b and rate < 0) else 0)
        zones_t = tuple(zones)
        nk, c = self._springs(bits, zones_t, phi)
        z[8] = c
        tau = nk * (z[0] - z[2]) - c
        sigma = 1 if tau > 0 or (tau == 0 and rate >= 0) else -1
        joints = []
        for j, vel in ((0, z[1]), (1, z[3])):
            if clamped[j]:
                joints.append(HELD)
            elif self._free_code(j):
                joints.append(FREE)
            elif vel != 0.0:
                joints.append(1 if vel > 0 else -1)
            else:
                joints.append(self._rest(j, z, sigma, nk))
        return (bits, zones_t, joints[0], joints[1], sigma)

    def _system(self, mode: tuple) -> tuple[np.ndarray, np.ndarray, list[tuple]]:
        """(M, E, kinds): z' = M z in this mode; event functions E z + d, >= 0 inside it."""
        bits, zones, jm, jl, sigma = mode
        p, fc = self.p, self.fc
        nk = self.p.gear_ratio * sum(model.spring_stiffnesses(bits, p.k0)[n] for n in range(3) if zones[n])
        m = np.zeros((9, 9))
        tau_row = np.zeros(9)  # tau_s = nk (th_m - th_L) - c
        tau_row[0], tau_row[2], tau_row[8] = nk, -nk, -1.0
        rows: list[np.ndarray] = []
        kinds: list[tuple] = []
        for j, code, (ix, iv), inertia, damping, sign in (
                (0, jm, (0, 1), p.motor_inertia, p.motor_damping, -1.0),
                (1, jl, (2, 3), p.load_inertia, p.load_damping, 1.0)):
            drive = np.zeros(9)
            drive[4 if j == 0 else 6] = 1.0
            if code == STUCK:
                for s in (1, -1):  # F_c - s (g_s tau_j + drive) >= 0 while stuck
                    r = -s * (self._gain(j, sigma, s) * sign * tau_row + drive)
                    r[7] += fc[j]
                    rows.append(r)
                    kinds.append(("break", j, s))
            if code in (HELD, STUCK):
                continue
            g = 1.0 if code == FREE else self._gain(j, sigma, code)
            m[ix, iv] = 1.0
            # joint torque: drive - B w - s F_c + sign * g * tau_s
            m[iv] += (drive + sign * g * tau_row) / inertia
            m[iv, iv] -= damping / inertia
            if code != FREE:
                m[iv, 7] = -code * fc[j] / inertia
                r = np.zeros(9)
                r[iv] = code
                rows.append(r)
                kinds.append(("slide", j))
        if self.e.torque_lag > 0:
            m[4, 4], m[4, 5] = -1.0 / self.e.torque_lag, 1.0 / self.e.torque_lag
        if self.eta < 1.0 and nk > 0:
            rows.append(sigma * tau_row)
            kinds.append(("sigma",))
        if p.backlash > 0:
            for n, zn in enumerate(zones):
                if not model.engaged(bits)[n]:
                    continue
                r = np.zeros(9)
                r[0], r[2] = 1.0, -1.0  # the deflection; phi_n and b go in d (they change with phi)
                if zn == 0:
                    rows += [-r, r]
                    kinds += [("zone", n, 1, 0), ("zone", n, -1, 0)]
                else:
                    rows.append(zn * r)
                    kinds.append(("zone", n, 0, zn))
        return m, np.array(rows).reshape(-1, 9), kinds

    def _offsets(self, kinds: list[tuple], phi: np.ndarray) -> np.ndarray:
        """Constant parts d of the event functions (only the gap edges have one)."""
        b = self.p.backlash
        d = np.zeros(len(kinds))
        for i, k in enumerate(kinds):
            if k[0] == "zone":
                n, to, zn = k[1:]
                d[i] = (phi[n] + b if to == 1 else -phi[n] + b) if zn == 0 else -zn * phi[n] - b
        return d

    def _transition(self, mode: tuple, kind: tuple, z: np.ndarray, phi: np.ndarray) -> tuple:
        """The mode after event ``kind`` fired at state z (a reversing joint gets omega = 0)."""
        bits, zones, jm, jl, sigma = mode
        joints: list[int | None] = [jm, jl]
        new_zones = list(zones)
        if kind[0] == "slide":
            z[1 + 2 * kind[1]] = 0.0
            joints[kind[1]] = None  # decided below, with the final sigma and zones
        elif kind[0] == "break":
            joints[kind[1]] = kind[2]
        elif kind[0] == "sigma":
            sigma = -sigma
        else:
            new_zones[kind[1]] = kind[2]
        nk, z[8] = self._springs(bits, tuple(new_zones), phi)
        for j in (0, 1):
            if joints[j] is None:
                joints[j] = self._rest(j, z, sigma, nk)
        return (bits, tuple(new_zones), joints[0], joints[1], sigma)

    def _flow(self, mode: tuple, phi: np.ndarray) -> tuple:
        """(M, E, d, kinds, c, expm(M dt)) of a mode; d and c hold phi, so invalidate() drops them."""
        if mode not in self._cache:
            m, e, kinds = self._system(mode)
            self._cache[mode] = (m, e, self._offsets(kinds, phi), kinds,
                                 self._springs(mode[0], mode[1], phi)[1], expm(m * self.dt))
        return self._cache[mode]

    @staticmethod
    def _crossing(m: np.ndarray, row: np.ndarray, offset: float, z: np.ndarray, g0: float, g1: float,
                  rem: float) -> tuple[float, np.ndarray]:
        """(s, z(s)) just past the first zero of g(s) = row . expm(M s) z + offset in [0, rem].

        g(0) = g0 >= 0 > g1 = g(rem). Newton with the exact slope row . M z(s) from the secant
        guess, kept inside the bracket (bisection otherwise): 3-4 expm per event, not brentq's ~10.
        """
        if g0 <= 0.0:
            return 0.0, z
        lo, hi = 0.0, rem
        s = rem * g0 / (g0 - g1)
        for _ in range(60):
            zs = expm(m * s) @ z
            gs = float(row @ zs) + offset
            if gs >= 0:
                lo = s
            else:
                hi = s
            dz = m @ zs
            slope = float(row @ dz)
            nxt = s - gs / slope if slope != 0 else 0.5 * (lo + hi)
            if abs(nxt - s) <= _T_TOL or hi - lo <= _T_TOL:
                past = s if gs < 0 else min(max(nxt, s) + 2 * _T_TOL, rem)
                return past, zs + dz * (past - s)  # first order over <= 3e-14 s: exact to rounding
            s = nxt if lo < nxt < hi else 0.5 * (lo + hi)
        return s, zs

    # -- the step -----------------------------------------------------------------------------
    def step(self, q: np.ndarray, u: np.ndarray, bits: int, phi: np.ndarray,
             clamped: tuple[bool, bool]) -> tuple[np.ndarray, np.ndarray]:
        """Advance one ``dt`` from q under the saturated command u [N*m].

        Returns
        -------
        (q, applied) : the new state, and the torques that acted, averaged over the step
        (T_m through delay and lag, T_ext through the delay) [N*m].
        """
        if self._delay:
            self._delay.append(u.copy())
            u = self._delay.popleft()
        lag = self.e.torque_lag
        t0 = self.motor_torque if lag > 0 else float(u[0])
        z = np.concatenate([q, [t0, u[0], u[1], 1.0, 0.0]])
        if self._mode is None:
            self._mode = self._initial_mode(z, bits, phi, clamped)
        mode, t = self._mode, 0.0
        for _ in range(_MAX_EVENTS):
            m, e, d, kinds, z[8], flow = self._flow(mode, phi)
            now = e @ z + d
            if (now < -_START_TOL).any():  # the input jumped at the step boundary: switch now
                mode = self._transition(mode, kinds[int(np.argmin(now))], z, phi)
                continue
            rem = self.dt - t
            end = (flow if t == 0.0 else expm(m * rem)) @ z
            g = e @ end + d
            if not (g < 0).any():
                z = end
                break
            first, kind, z_first = rem, kinds[0], end
            for i in np.flatnonzero(g < 0):
                s, zs = self._crossing(m, e[i], d[i], z, float(now[i]), float(g[i]), rem)
                if s <= first:
                    first, kind, z_first = s, kinds[i], zs
            z = z_first.copy()
            t += first
            mode = self._transition(mode, kind, z, phi)
            self.events += 1
        else:  # no consistent mode sequence (rounding at a threshold): finish in the last mode
            z = expm(self._flow(mode, phi)[0] * (self.dt - t)) @ z
        self._mode = mode
        if lag > 0:
            x = self.dt / lag
            applied_m = u[0] + (self.motor_torque - u[0]) * (-math.expm1(-x)) / x
            self.motor_torque = float(z[4])
        else:
            applied_m = float(u[0])
            self.motor_torque = applied_m
        return z[:4].copy(), np.array([applied_m, u[1]])
