"""A study file (``config/studies/*.yaml``): one schema, read here only, refused with key and line.

Everything is checked before any run starts: each error names the file, the key, its line and
what is valid. Angles in the file are degrees (like ``config/scenarios.yaml``); model
parameters are ratios ``controller's value / plant's true value`` (1 = exact model).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dvsa_common.config import Lined, read_yaml
from dvsa_common.errors import ConfigError
from dvsa_control import registry
from dvsa_control.registry import make_controller
from dvsa_sim.config import load_actuator_params
from dvsa_sim.model import ActuatorParams

from ..errors import DvsaBringupError

FORMAT = 2  # bump when rows computed from the same study file would change
MODEL_PARAMETERS = {"I_m": "motor_inertia", "I_L": "load_inertia", "B_m": "motor_damping",
                    "B_L": "load_damping", "K0": "k0"}
"""Study name -> ActuatorParams field of the controller's model (value: ratio to the truth)."""
SENSOR_PARAMETERS = {"angle_noise": "std of white noise on measured angles [rad]",
                     "encoder_counts": "encoder counts per revolution, 0 = exact (rounded to an integer)"}
NONIDEAL_PARAMETERS = ("coulomb_friction", "gear_efficiency", "torque_lag")
"""Effects of the true plant only (the controller does not know them), when dvsa_sim has them."""
DISTRIBUTIONS = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("median", "sigma")}
DESIGNS = {"montecarlo": ("samples",), "sobol": ("base_samples",), "grid": ("steps",)}
TOP_KEYS = ("name", "description", "seed", "scenario", "controllers", "plant", "parameters", "design",
            "success", "settle_band_deg", "chunk_size")


class StudyError(DvsaBringupError, ValueError):
    """A study file or option that cannot be used; the message says where and what is valid."""


@dataclass(frozen=True)
class Distribution:
    """``uniform`` (low, high), ``normal`` (mean, std), ``lognormal`` (median, sigma of ln) or ``fixed`` (value)."""

    kind: str
    a: float
    b: float = 0.0

    @property
    def varied(self) -> bool:
        return self.kind != "fixed"


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    kind: str
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ScenarioSpec:
    """Reference and stiffness plan: waypoints (s, rad, rad/s), bits, schedule ((s, bits), ...), duration [s]."""

    name: str
    duration: float
    bits: int
    schedule: tuple[tuple[float, int], ...]
    times: tuple[float, ...]
    positions: tuple[tuple[float, float], ...]
    velocities: tuple[tuple[float, float], ...]
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Study:
    name: str
    seed: int
    scenario: ScenarioSpec
    controllers: tuple[ControllerSpec, ...]
    plant: ActuatorParams
    parameters: dict[str, Distribution]
    design: str
    size: int                    # samples (montecarlo), base samples (sobol), steps per axis (grid)
    max_error: float             # [rad] worst-axis max error for success
    settle_band: float           # [rad]
    chunk_size: int
    description: str = ""
    dt: float = 1e-3

    @property
    def varied(self) -> list[str]:
        return [n for n, d in self.parameters.items() if d.varied]

    def digest(self) -> str:
        """Hash of everything that determines the rows (keys chunk files; a changed study never resumes)."""
        data = dataclasses.asdict(self)
        data.pop("description")
        data["format"] = FORMAT
        return hashlib.sha256(json.dumps(data, sort_keys=True, default=repr).encode()).hexdigest()[:16]


class _Where:
    def __init__(self, path: Path) -> None:
        self.path = path

    def __call__(self, mapping: Any, key: str, what: str) -> StudyError:
        line = mapping.line_of(key) if isinstance(mapping, Lined) else 0
        return StudyError(f"{self.path} line {line}, key {key!r}: {what}")


def load(path: str | Path) -> Study:
    """Parse and validate a study file; raise StudyError naming key, line and what is valid."""
    path = Path(path)
    try:
        data = read_yaml(path, lined=True, what="study file")
    except ConfigError as exc:
        raise StudyError(str(exc)) from None
    at = _Where(path)
    if not isinstance(data, Lined):
        raise StudyError(f"{path}: a study file is a mapping with keys {', '.join(TOP_KEYS)}")
    for key in data:
        if key not in TOP_KEYS:
            raise at(data, key, f"unknown key; valid: {', '.join(TOP_KEYS)}")
    for key in ("controllers", "parameters", "design"):
        if key not in data:
            raise StudyError(f"{path}: missing key {key!r}")
    name = str(data.get("name", path.stem))
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise at(data, "seed", f"must be an integer >= 0, got {seed!r}")
    plant = _plant(data, at)
    scenario = _scenario(data, at, path)
    controllers = _controllers(data, at, plant, scenario)
    parameters = _parameters(data, at)
    design, size = _design(data, at, parameters)
    success = data.get("success", {"max_error_deg": 0.5})
    if not isinstance(success, dict) or set(success) - {"max_error_deg"}:
        raise at(data, "success", "must be a mapping with max_error_deg (worst-axis max error [deg])")
    max_error = _positive(success.get("max_error_deg", 0.5), success, "max_error_deg", at)
    band = _positive(data.get("settle_band_deg", 0.05), data, "settle_band_deg", at)
    chunk = data.get("chunk_size", 256)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise at(data, "chunk_size", f"must be an integer >= 1 (samples per chunk), got {chunk!r}")
    return Study(name, seed, scenario, controllers, plant, parameters, design, size, math.radians(max_error),
                 math.radians(band), chunk, str(data.get("description", "")))


def _positive(value: Any, mapping: Any, key: str, at: _Where) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise at(mapping, key, f"must be a number > 0, got {value!r}")
    return float(value)


def _plant(data: Lined, at: _Where) -> ActuatorParams:
    base = load_actuator_params()
    over = data.get("plant") or {}
    if not isinstance(over, dict):
        raise at(data, "plant", "must map ActuatorParams fields to true values")
    for key in over:
        if key not in ActuatorParams.field_names():
            raise at(over, key, f"unknown plant parameter; valid: {', '.join(ActuatorParams.field_names())}")
    try:
        return dataclasses.replace(base, **{k: float(v) for k, v in over.items()})
    except (TypeError, ValueError) as exc:
        raise at(data, "plant", str(exc)) from None


def _scenario(data: Lined, at: _Where, path: Path) -> ScenarioSpec:
    from .. import scenarios

    raw = data.get("scenario", "paper-lqr-switching")
    if isinstance(raw, str):
        try:
            sc = scenarios.get(raw)
        except scenarios.ScenarioError as exc:
            raise at(data, "scenario", str(exc)) from None
        return ScenarioSpec(sc.name, sc.duration, sc.bits, sc.schedule, tuple(w.time for w in sc.trajectory),
                            tuple(w.position for w in sc.trajectory), tuple(w.velocity for w in sc.trajectory),
                            dict(sc.extra_parameters))
    if not isinstance(raw, dict):
        raise at(data, "scenario", "a scenario name of config/scenarios.yaml, or a mapping with duration, "
                                   "stiffness {bits, schedule} and trajectory ({time, motor_deg, load_deg} waypoints)")
    from dvsa_control.trajectory import CubicTrajectory
    from dvsa_sim.clutch import validate_schedule
    from dvsa_sim.model import check_bits

    for key in raw:
        if key not in ("duration", "stiffness", "trajectory"):
            raise at(raw, key, "unknown key; valid: duration, stiffness, trajectory")
    duration = _positive(raw.get("duration", 3.5), raw, "duration", at)
    stiff = raw.get("stiffness", {})
    try:
        bits = check_bits(stiff.get("bits"))
        sched = stiff.get("schedule") or []
        schedule = validate_schedule([float(t) for t, _ in sched], [int(b) for _, b in sched], 0.0) if sched else ()
    except Exception as exc:  # noqa: BLE001 - reworded with the key and line
        raise at(raw, "stiffness", f"{exc}; give {{bits: 0..7, schedule: [[t, bits], ...]}}") from None
    try:  # the waypoint rule of config/scenarios.yaml (motor_deg, load_deg; at least one)
        waypoints = scenarios.parse_waypoints(raw.get("trajectory"), "trajectory")
        times = tuple(w.time for w in waypoints)
        pos = tuple(w.position for w in waypoints)
        vel = tuple(w.velocity for w in waypoints)
        CubicTrajectory(times, pos, vel)
    except Exception as exc:  # noqa: BLE001 - reworded with the key and line
        raise at(raw, "trajectory", f"{exc}") from None
    return ScenarioSpec(f"{path.stem}-inline", duration, bits, schedule, times, pos, vel)


def _controllers(data: Lined, at: _Where, plant: ActuatorParams, scenario: ScenarioSpec) -> tuple[ControllerSpec, ...]:
    raw = data["controllers"]
    if not isinstance(raw, list) or not raw:
        raise at(data, "controllers", f"needs a list of controller kinds ({', '.join(registry.names())}) or "
                                      "{name, kind, options} mappings")
    out: list[ControllerSpec] = []
    for entry in raw:
        body = {"kind": entry} if isinstance(entry, str) else entry
        if not isinstance(body, dict) or body.get("kind") not in registry.names():
            kind = body.get("kind") if isinstance(body, dict) else entry
            raise at(data, "controllers", f"unknown controller kind {kind!r}; registered: {', '.join(registry.names())}")
        # The kind's own parameters (the registry's), and whether it commands T_in only.
        allowed = ["underactuated", *registry.defaults(body["kind"])]
        options = dict(body.get("options") or {})
        for key in options:
            if key not in allowed:
                raise at(body.get("options"), key, f"unknown {body['kind']} option; valid: {', '.join(allowed)}")
        merged = {**{k: v for k, v in scenario.options.items() if k in allowed}, **options}
        try:  # build it once on the truth: bad gains or weights stop the study here
            make_controller(body["kind"], plant, 1e-3, **merged)
        except Exception as exc:  # noqa: BLE001 - any design error, with the key
            raise at(data, "controllers", f"{body['kind']} options {options}: {exc}") from None
        name = str(body.get("name", body["kind"]))
        if any(c.name == name for c in out):
            raise at(data, "controllers", f"controller name {name!r} given twice: give each a distinct 'name'")
        out.append(ControllerSpec(name, body["kind"], merged))
    return tuple(out)


def valid_parameters() -> list[str]:
    return [*MODEL_PARAMETERS, *SENSOR_PARAMETERS, *NONIDEAL_PARAMETERS]


def _parameters(data: Lined, at: _Where) -> dict[str, Distribution]:
    raw = data["parameters"]
    if not isinstance(raw, dict) or not raw:
        raise at(data, "parameters", f"needs a mapping of uncertain inputs; valid: {', '.join(valid_parameters())}")
    out: dict[str, Distribution] = {}
    for name, body in raw.items():
        if name in NONIDEAL_PARAMETERS and name not in ActuatorParams.field_names():
            raise at(raw, name, f"the plant has no {name} yet (dvsa_sim.model.ActuatorParams has no such field; "
                                "the non-ideal effects arrive with their own work); valid now: "
                                f"{', '.join([*MODEL_PARAMETERS, *SENSOR_PARAMETERS])}")
        if name not in valid_parameters():
            raise at(raw, name, f"unknown parameter; valid: {', '.join(valid_parameters())} (model parameters are "
                                "ratios controller/truth)")
        out[name] = _distribution(name, body, raw, at)
    return out


def _distribution(name: str, body: Any, parent: Any, at: _Where) -> Distribution:
    if isinstance(body, (int, float)) and not isinstance(body, bool):
        dist = Distribution("fixed", float(body))
    elif isinstance(body, dict):
        kind = body.get("dist")
        if "dist" not in body:
            raise at(body, name, f"{name} needs dist: one of {', '.join(DISTRIBUTIONS)} (or a plain number for a "
                                 "fixed value)")
        if kind not in DISTRIBUTIONS:
            raise at(body, "dist", f"unknown distribution {kind!r} for {name}; valid: {', '.join(DISTRIBUTIONS)} "
                                   "(or a plain number for a fixed value)")
        keys = DISTRIBUTIONS[kind]
        for key in body:
            if key not in ("dist", *keys):
                raise at(body, key, f"unknown key for a {kind} distribution; valid: dist, {', '.join(keys)}")
        values = []
        for key in keys:
            v = body.get(key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise at(body, key if key in body else "dist", f"{kind} needs {key} (a finite number), got {v!r}")
            values.append(float(v))
        a, b = values
        if kind == "uniform" and a > b:
            raise at(body, "low", f"{name}: low = {a:g} > high = {b:g}; give low <= high")
        if kind in ("normal", "lognormal") and b <= 0:
            raise at(body, keys[1], f"{name}: {keys[1]} must be > 0, got {b:g}")
        if kind == "lognormal" and a <= 0:
            raise at(body, "median", f"{name}: median must be > 0, got {a:g}")
        dist = Distribution(kind, a, b)
        if kind == "uniform" and a == b:
            dist = Distribution("fixed", a)
    else:
        raise at(parent, name, f"give a number (fixed) or {{dist: {'|'.join(DISTRIBUTIONS)}, ...}}")
    _check_support(name, dist, parent, at)
    return dist


def _check_support(name: str, d: Distribution, parent: Any, at: _Where) -> None:
    """Model ratios must stay > 0, sensor values >= 0: a normal must keep 6 std inside."""
    low = {"uniform": d.a, "normal": d.a - 6 * d.b, "lognormal": 1.0, "fixed": d.a}[d.kind]
    strict = name in MODEL_PARAMETERS
    if (strict and low <= 0) or (not strict and low < 0):
        what = "> 0 (a ratio controller/truth)" if strict else ">= 0"
        hint = "; use a lognormal or a narrower normal" if d.kind == "normal" else ""
        raise at(parent, name, f"{name} must stay {what}: its {d.kind} reaches {low:g}{hint}")


def _design(data: Lined, at: _Where, parameters: dict[str, Distribution]) -> tuple[str, int]:
    raw = data["design"]
    if not isinstance(raw, dict) or raw.get("type") not in DESIGNS:
        kind = raw.get("type") if isinstance(raw, dict) else raw
        raise at(data, "design", f"unknown design {kind!r}; valid: " +
                 ", ".join(f"{{type: {k}, {v[0]}: N}}" for k, v in DESIGNS.items()))
    kind = raw["type"]
    key = DESIGNS[kind][0]
    for k in raw:
        if k not in ("type", key):
            raise at(raw, k, f"unknown key for a {kind} design; valid: type, {key}")
    size = raw.get(key)
    if isinstance(size, bool) or not isinstance(size, int) or size < (2 if kind == "grid" else 1):
        raise at(raw, key if key in raw else "type", f"{kind} needs {key}: an integer >= {2 if kind == 'grid' else 1}")
    varied = [n for n, d in parameters.items() if d.varied]
    if kind == "sobol" and (len(varied) < 2 or size & (size - 1)):
        raise at(raw, key, f"sobol needs >= 2 varied parameters (got {len(varied)}) and base_samples a power "
                           f"of 2 (Saltelli/Sobol' sequence), got {size}")
    if kind == "grid":
        if len(varied) != 2 or any(parameters[n].kind != "uniform" for n in varied):
            raise at(raw, "type", f"grid needs exactly 2 varied parameters with uniform ranges, got "
                                  f"{ {n: parameters[n].kind for n in varied} }")
    if kind == "montecarlo" and not varied:
        raise at(data, "parameters", "montecarlo needs at least one varied parameter")
    return kind, size
