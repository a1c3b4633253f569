"""``config/scenarios.yaml``: one schema, read here only; errors name the key and the line."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dvsa_common.config import Lined, config_dir, read_yaml
from dvsa_common.errors import ConfigError
from dvsa_sim.clutch import validate_schedule
from dvsa_sim.errors import DvsaInputError
from dvsa_control import registry
from dvsa_sim.model import JOINTS, check_bits

MODES = ("lockstep", "realtime")


class ScenarioError(ValueError):
    """A scenario file or name that cannot be used; the message says where and why."""


@dataclass(frozen=True)
class Waypoint:
    """One waypoint, converted: the file gives degrees (``motor_deg``, ``load_deg``), this holds radians."""

    time: float                      # s from the trajectory start
    position: tuple[float, float]    # rad [motor, load]
    velocity: tuple[float, float]    # rad/s


@dataclass(frozen=True)
class Scenario:
    name: str
    controller: str
    mode: str
    duration: float
    bits: int
    schedule: tuple[tuple[float, int], ...]
    trajectory: tuple[Waypoint, ...]
    description: str = ""
    section: str = ""
    extra_parameters: dict[str, Any] = field(default_factory=dict)


def default_scenario_file() -> Path:
    return config_dir() / "scenarios.yaml"


def load_file(path: str | Path | None = None) -> tuple[dict[str, Scenario], list[str]]:
    """All scenarios of ``path`` by name, and the list the paper job runs."""
    path = Path(path or default_scenario_file())
    try:
        data = read_yaml(path, lined=True)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None
    if not isinstance(data, Lined) or not isinstance(data.get("scenarios"), Lined):
        raise ScenarioError(f"{path}: needs a top-level 'scenarios' mapping")
    defaults = data.get("defaults") or {}
    scenarios = {}
    for name, body in data["scenarios"].items():
        where = f"{path} line {data['scenarios'].lines[name]}, scenario {name!r}"
        scenarios[name] = _scenario(str(name), body, defaults, where)
    paper = data.get("paper") or []
    unknown = [n for n in paper if n not in scenarios]
    if unknown:
        raise ScenarioError(f"{path} line {data.lines.get('paper', 0)}: 'paper' lists unknown scenarios {unknown}")
    return scenarios, list(paper)


def get(name: str, path: str | Path | None = None) -> Scenario:
    return lookup(load_file(path)[0], name)


def lookup(scenarios: dict[str, Scenario], name: str) -> Scenario:
    """``scenarios[name]``, or one derived for a registered controller the file does not name.

    ``paper-<kind>-bits7``, for a registered ``<kind>``, is the file's ``paper-lqr-bits7`` (the first sibling
    of another registered controller, in sorted order) run with ``<kind>``: :func:`for_controller`.
    """
    if name in scenarios:
        return scenarios[name]
    parts = name.split("-")
    kinds = registry.names()
    for i, kind in enumerate(parts):
        if kind not in kinds:
            continue
        for other in kinds:
            sibling = "-".join([*parts[:i], other, *parts[i + 1:]])
            if sibling in scenarios and scenarios[sibling].controller == other:
                return for_controller(scenarios[sibling], kind)
    raise ScenarioError(f"unknown scenario {name!r}; valid: {', '.join(sorted(scenarios))} (and, for any "
                        f"registered controller of {', '.join(kinds)}, the name of one of these with its own "
                        "name in place of the controller's)")


def for_controller(scenario: Scenario, kind: str) -> Scenario:
    """``scenario`` run by the registered controller ``kind`` instead of its own.

    Its name has ``kind`` in place of its controller's name (``paper-lqr-bits7`` -> ``paper-<kind>-bits7``),
    else ``-kind`` appended; its ``parameters`` belong to its own controller and are dropped.
    """
    if kind not in registry.names():
        raise ScenarioError(f"controller {kind!r}; registered: {', '.join(registry.names())}")
    if kind == scenario.controller:
        return scenario
    parts = scenario.name.split("-")
    name = "-".join(kind if p == scenario.controller else p for p in parts)
    if name == scenario.name:
        name = f"{scenario.name}-{kind}"
    description = f"{scenario.description} [run with {kind} instead of {scenario.controller}]".lstrip()
    return replace(scenario, name=name, controller=kind, description=description, extra_parameters={})


def _scenario(name: str, body: Any, defaults: dict, where: str) -> Scenario:
    if not isinstance(body, Lined):
        raise ScenarioError(f"{where}: must be a mapping")

    def at(key: str) -> str:
        return f"{where}, key {key!r} (line {body.line_of(key)})"

    allowed = {"controller", "mode", "duration", "stiffness", "trajectory", "description", "section", "parameters"}
    for key in body:
        if key not in allowed:
            raise ScenarioError(f"{at(key)}: unknown key; valid keys: {', '.join(sorted(allowed))}")
    merged = {**defaults, **body}
    controller = merged.get("controller")
    if controller not in registry.names():
        raise ScenarioError(f"{at('controller')}: controller {controller!r}; registered: {', '.join(registry.names())}")
    mode = merged.get("mode", "lockstep")
    if mode not in MODES:
        raise ScenarioError(f"{at('mode')}: mode {mode!r}; valid: {', '.join(MODES)}")
    duration = _number(merged.get("duration"), at("duration"))
    if duration <= 0:
        raise ScenarioError(f"{at('duration')}: must be > 0 s, got {duration}")
    stiffness = body.get("stiffness")
    if not isinstance(stiffness, dict) or "bits" not in stiffness:
        raise ScenarioError(f"{at('stiffness')}: needs a mapping with 'bits' (and optionally 'schedule')")
    try:
        bits = check_bits(stiffness["bits"])
        raw = stiffness.get("schedule") or []
        schedule = validate_schedule([float(t) for t, _ in raw], [int(b) for _, b in raw], now=0.0) if raw else ()
    except (DvsaInputError, TypeError, ValueError) as exc:
        raise ScenarioError(f"{at('stiffness')}: {exc}") from None
    trajectory = _trajectory(body.get("trajectory"), at("trajectory"))
    params = body.get("parameters") or {}
    if not isinstance(params, dict):
        raise ScenarioError(f"{at('parameters')}: must map controller parameter names to values")
    return Scenario(name, controller, mode, duration, bits, schedule, trajectory,
                    str(body.get("description", "")), str(body.get("section", "")), dict(params))


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


# Waypoint keys of scenario files: degrees only where the key says so (the topic takes radians).
POSITION_KEYS = tuple(f"{j}_deg" for j in JOINTS)               # deg
VELOCITY_KEYS = tuple(f"{j}_velocity_deg_s" for j in JOINTS)    # deg/s
WAYPOINT_KEYS = ("time", *POSITION_KEYS, *VELOCITY_KEYS)
_RENAMED = {**{j: f"{j}_deg" for j in JOINTS}, **{f"{j}_velocity": f"{j}_velocity_deg_s" for j in JOINTS}}


def parse_waypoints(points: Any, where: str) -> tuple[Waypoint, ...]:
    """Waypoints of a scenario file (the rule of the ``reference`` topic: at least one, times increasing).

    Each is ``{time: s, motor_deg: deg, load_deg: deg}`` with optional ``motor_velocity_deg_s`` and
    ``load_velocity_deg_s`` [deg/s, default 0]; ``time`` is from the trajectory's start, >= 0. A
    first waypoint later than 0 is reached by a cubic from the measured state (as on the topic).
    Returned in rad and rad/s; errors (:class:`ScenarioError`) name ``where`` and the waypoint.
    """
    if not isinstance(points, list) or len(points) < 1:
        raise ScenarioError(f"{where}: needs a list of at least 1 waypoint "
                            "({time: s, motor_deg: deg, load_deg: deg})")
    out: list[Waypoint] = []
    for i, p in enumerate(points):
        here = f"{where}, waypoint {i}"
        if not isinstance(p, dict):
            raise ScenarioError(f"{here}: must be a mapping {{time, motor_deg, load_deg}}")
        old = [k for k in p if k in _RENAMED]
        if old:
            raise ScenarioError(f"{here}: {', '.join(map(repr, old))} renamed to "
                                f"{', '.join(repr(_RENAMED[k]) for k in old)} (angles in degrees, named so)")
        unknown = [k for k in p if k not in WAYPOINT_KEYS]
        if unknown:
            raise ScenarioError(f"{here}: unknown keys {unknown}; valid: {', '.join(WAYPOINT_KEYS)}")
        missing = [k for k in ("time", *POSITION_KEYS) if k not in p]
        if missing:
            raise ScenarioError(f"{here}: needs {', '.join(missing)} (time in s, angles in degrees)")
        t = _number(p["time"], here + " time")
        if t < 0:
            raise ScenarioError(f"{here}: time {t} s is negative (times are from the trajectory's start)")
        if out and t <= out[-1].time:
            raise ScenarioError(f"{here}: times must increase ({t} after {out[-1].time})")
        pos = tuple(math.radians(_number(p[k], f"{here} {k}")) for k in POSITION_KEYS)
        vel = tuple(math.radians(_number(p.get(k, 0.0), f"{here} {k}")) for k in VELOCITY_KEYS)
        out.append(Waypoint(t, pos, vel))  # type: ignore[arg-type]
    return tuple(out)


_trajectory = parse_waypoints
