"""The controller protocol every controller implements, built-in or a user's (pure, no ROS).

A controller answers one plant state per step: ``update(t, q, ref, clutch, status) -> [T_in, T_ext]``
with ``q = [theta_m, dtheta_m, theta_L, dtheta_L]`` [rad, rad/s]. Its class says which parameters
it takes (:class:`Parameter`: name, default, description, range) and builds itself from them with
``from_parameters``; :mod:`dvsa_control.registry` finds the classes by entry point
(``dvsa.controllers``), so one node, one simulation and one report drive any of them.
:class:`ControllerBase` gives the optional parts (``on_switch``, ``describe``, ``diagnostics``).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable, ClassVar, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np
from dvsa_sim import model
from dvsa_sim.model import ActuatorParams
from numpy.typing import ArrayLike

from .plant_status import NOMINAL, PlantStatus
from .trajectory import CubicTrajectory, Reference


@dataclass(frozen=True)
class Parameter:
    """One design parameter of a controller, declared as a node parameter by the generic node.

    ``default`` is a number, a string, a bool or a sequence of numbers (``numbers=True``: a node
    parameter that takes a number or a list). ``realtime_default``, if given, is the default when
    the graph runs in realtime (e.g. a design for one step of computational delay).
    """

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    numbers: bool = False
    realtime_default: Any = None

    def default_for(self, realtime: bool) -> Any:
        return self.realtime_default if realtime and self.realtime_default is not None else self.default


@dataclass(frozen=True)
class Clutch:
    """The clutches as the plant has them: ``bits`` 0..7 and each spring's rest deflection phi_n [rad]."""

    bits: int
    phi: np.ndarray = field(default_factory=lambda: np.zeros(model.N_SPRINGS))

    def switched(self, bits: int, deflection: float) -> "Clutch":
        """The clutches after switching to ``bits`` at ``deflection`` [rad] (eq. 3, as the plant does).

        A spring that engages stores phi_n = deflection; one that disengages forgets its phi_n.
        """
        bits = model.check_bits(bits)
        return Clutch(bits, model.switched_rest_deflections(self.bits, bits, self.phi, deflection))


@runtime_checkable
class Controller(Protocol):
    """A tracking controller of the DVSA, called once per plant step of ``dt``."""

    underactuated: bool

    def update(self, t: float, q: np.ndarray, ref: Reference, clutch: Clutch,
               status: PlantStatus = NOMINAL) -> np.ndarray:
        """Torques [T_in, T_ext] [N*m], saturated, answering state ``q`` at time ``t`` [s].

        ``status`` says whether the plant applies our commands (watchdog, clamps): an integrator
        must not integrate while it does not. Calling it twice with the same ``t`` answers the new
        ``q`` without advancing any internal state twice (a republished plant state).
        """
        ...

    def on_switch(self, old: Clutch, new: Clutch, t: float) -> None:
        """The clutches switched from ``old`` to ``new`` at ``t`` [s] (called before that step's update)."""
        ...

    def reset(self) -> None:
        """Forget internal state (integrators, warm starts)."""
        ...


# What a controller class must offer the registry: (name, what it is).
REQUIRED = (("update", "method update(t, q, ref, clutch, status)"), ("reset", "method reset()"),
            ("on_switch", "method on_switch(old, new, t)"),
            ("from_parameters", "classmethod from_parameters(params, dt, values, *, underactuated, warn)"),
            ("parameters", "class attribute parameters (a sequence of dvsa_control.controller.Parameter)"))


class ControllerBase:
    """Optional parts of the protocol with their defaults; subclass it or implement them yourself.

    A subclass lists its ``parameters`` and implements ``update`` (and ``from_parameters`` if its
    constructor is not ``cls(params, dt, underactuated=..., warn=..., **values)``).
    """

    parameters: ClassVar[Sequence[Parameter]] = ()
    underactuated: bool = False
    preview_steps: int = 0  # > 0: ``ref.preview`` carries that many steps of the reference

    @classmethod
    def from_parameters(cls, params: ActuatorParams, dt: float, values: Mapping[str, Any], *,
                        underactuated: bool = False, warn: Callable[[str], None] | None = None) -> Any:
        return cls(params, dt, underactuated=underactuated, warn=warn, **values)  # type: ignore[call-arg]

    def on_switch(self, old: Clutch, new: Clutch, t: float) -> None:
        """Nothing to do by default: the built-ins schedule their gains by ``clutch.bits`` in update."""

    def reset(self) -> None:
        """Nothing to forget by default."""

    def describe(self) -> list[str]:
        """Lines for the node's log at start (the design: gains, poles, horizon)."""
        return []

    def diagnostics(self) -> dict[str, object]:
        """Counters for ``/diagnostics`` (e.g. integrator frozen steps, solver fallbacks)."""
        return {}


class ReferenceHolder:
    """The reference in force: the latest valid trajectory from its start time, else a hold.

    Before any trajectory the reference holds the first measured position. A trajectory with
    start ``None`` starts at the next sample's time (a stamp of zero on the ``reference`` topic).
    A trajectory takes over at its start time (until then the one before stays in force), from
    the state measured then when its first waypoint is later than its start
    (:meth:`CubicTrajectory.starting_from`): as in JointTrajectoryController, one point is a move.

    ``trajectory`` and ``start`` are the latest received; the one in force is :attr:`active`.
    """

    def __init__(self) -> None:
        self.trajectory: CubicTrajectory | None = None
        self.start: float | None = None
        self._pending = False
        self._active: CubicTrajectory | None = None
        self._active_start = 0.0
        self._hold: np.ndarray | None = None

    def set(self, trajectory: CubicTrajectory, start: float | None) -> None:
        """Replace the trajectory; ``start`` [s, graph clock] or None for 'at the next sample'."""
        self.trajectory, self.start, self._pending = trajectory, start, True

    @property
    def active(self) -> CubicTrajectory | None:
        """The trajectory in force (with the measured start point if one was prepended), or None."""
        return self._active

    def sample(self, t: float, q: ArrayLike, preview_steps: int = 0, dt: float = 1e-3) -> Reference:
        """The reference at ``t`` [s] given the measured state ``q`` = [theta_m, theta_m', theta_L, theta_L'].

        ``preview_steps`` > 0 (a controller's ``preview_steps``) also fills ``Reference.preview``
        with the next ``preview_steps`` steps of ``dt`` [s].
        """
        q = np.asarray(q, dtype=float)
        if self._hold is None:
            self._hold = q[[0, 2]].copy()
        if self._pending and self.trajectory is not None and (self.start is None or t >= self.start):
            if self.start is None:
                self.start = t
            self._active = self.trajectory.starting_from(q[[0, 2]], q[[1, 3]], at=t - self.start)
            self._active_start, self._pending = self.start, False
        if self._active is None:
            return Reference.hold(self._hold, preview_steps, dt)
        s = t - self._active_start
        ref = self._active.reference(s)
        if preview_steps > 0:
            ref = replace(ref, preview=self._active.preview(s, preview_steps, dt))
        return ref
