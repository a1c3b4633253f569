"""The controllers on this machine: every class registered in the entry-point group ``dvsa.controllers``.

The built-ins (``lqr``, ``ctc``, ``mpc``) register there like any third-party package does::

    [project.entry-points."dvsa.controllers"]
    pd = "my_pkg.pd:PdController"

The registry is read once, at first use. A plugin that fails to import, or whose class misses a
part of the protocol (:data:`dvsa_control.controller.REQUIRED`), is reported with its entry point
and the error; the others still work. Everything that lists controllers asks here.
"""
from __future__ import annotations

import functools
import logging
from importlib.metadata import entry_points
from typing import Any, Callable

from dvsa_sim.model import ActuatorParams

from .controller import REQUIRED, Controller, Parameter
from .errors import ControlError

GROUP = "dvsa.controllers"


class RegistryError(ControlError):
    """A controller name or class the registry cannot use."""


class UnknownControllerError(RegistryError):
    """A name no entry point registers (the message lists the registered ones)."""


class InvalidControllerError(RegistryError):
    """A registered class that does not implement the controller protocol."""


def check_class(cls: Any, name: str = "") -> type:
    """Return ``cls`` if it implements the protocol, else raise InvalidControllerError naming what is missing."""
    missing = [what for attr, what in REQUIRED if not hasattr(cls, attr)]
    if not missing and not all(isinstance(p, Parameter) for p in cls.parameters):
        missing = ["parameters must all be dvsa_control.controller.Parameter"]
    if missing:
        label = f"controller {name!r} ({getattr(cls, '__module__', '?')}.{getattr(cls, '__qualname__', cls)!s})"
        raise InvalidControllerError(f"{label} does not implement the controller protocol: missing "
                                     + "; ".join(missing))
    return cls


@functools.cache
def _load() -> tuple[dict[str, type], dict[str, str]]:
    found: dict[str, type] = {}
    broken: dict[str, str] = {}
    for ep in entry_points(group=GROUP):
        where = f"entry point {ep.name} = {ep.value}" + (f" (package {ep.dist.name})" if ep.dist else "")
        try:
            found[ep.name] = check_class(ep.load(), ep.name)
        except Exception as exc:  # noqa: BLE001 - one broken plugin must not take the others down
            broken[ep.name] = f"{where}: {type(exc).__name__}: {exc}"
            logging.getLogger(__name__).warning(f"controller plugin not loaded: {broken[ep.name]}")
    return found, broken


def refresh() -> None:
    """Read the entry points again (after installing a plugin into a running interpreter)."""
    _load.cache_clear()


def names() -> tuple[str, ...]:
    """The registered controllers that loaded, sorted."""
    return tuple(sorted(_load()[0]))


def broken() -> dict[str, str]:
    """Registered controllers that failed to load: name -> entry point and error."""
    return dict(_load()[1])


def get(name: str) -> type:
    """The class registered as ``name``, or UnknownControllerError listing what is registered."""
    found, failed = _load()
    if name in found:
        return found[name]
    if name in failed:
        raise UnknownControllerError(f"controller {name!r} is registered but failed to load: {failed[name]}")
    raise UnknownControllerError(f"unknown controller {name!r}; registered: {', '.join(sorted(found)) or 'none'}"
                                 + (f" (failed to load: {', '.join(sorted(failed))})" if failed else ""))


def node_name(kind: str) -> str:
    """The ROS node name of a controller of this kind (``lqr`` -> ``lqr_controller``)."""
    return f"{kind}_controller"


def node_names() -> tuple[str, ...]:
    """The node names of every registered controller (``<kind>_controller``), in registry order."""
    return tuple(node_name(k) for k in names())


def defaults(kind: str, realtime: bool = False) -> dict[str, Any]:
    """The design parameters of ``kind`` with their defaults (realtime ones if ``realtime``)."""
    return {p.name: p.default_for(realtime) for p in get(kind).parameters}


def make_controller(kind: str, params: ActuatorParams, dt: float, *, underactuated: bool = False,
                    realtime: bool = False, warn: Callable[[str], None] | None = None, **values: Any) -> Controller:
    """Build a controller of ``kind`` on the model ``params`` for step ``dt`` [s].

    ``values`` override its parameters' defaults (the realtime defaults if ``realtime``); an
    unknown name is refused with the valid ones.
    """
    cls = get(kind)
    chosen = defaults(kind, realtime)
    unknown = sorted(set(values) - set(chosen))
    if unknown:
        raise RegistryError(f"controller {kind!r} has no parameter {', '.join(map(repr, unknown))}; "
                            f"its parameters: {', '.join(chosen) or 'none'}")
    chosen.update(values)
    return cls.from_parameters(params, dt, chosen, underactuated=underactuated, warn=warn)
