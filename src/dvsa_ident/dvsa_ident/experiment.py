"""The identification experiments of paper Section 3 / 5.1 as plain values (pure: no ROS).

One experiment clamps one joint, releases the other from an initial deflection with zero torque
and identifies the free side's inertia and damping from its ringdown:

- ``motor`` side: load clamped, identifies I_m and B_m (the paper's first test, Table 2);
- ``load`` side: motor clamped, identifies I_L and B_L (the second test, Table 3).

Three estimators run on every trace: the paper's log decrement, a sine fit, and ``coulomb_fit``
(:mod:`dvsa_ident.friction_fit`), which also identifies the Coulomb friction F_c and gives
confidence intervals; it is told the gear efficiency and the encoder count when they are known.

This module plans the experiments (sides x stiffness bits x initial conditions) and validates
them, runs both estimators on a recorded trace, computes relative errors against the truth,
aggregates the successful results over the configurations and writes them as a ROS parameter
file the controllers load with ``--params-file``.

Relative errors are signed fractions, ``estimate / truth - 1`` (NaN when no truth is known);
reports show their magnitude in percent, as the paper's Tables 2 and 3 do.
"""
from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from dvsa_sim import model
from dvsa_sim.model import MAX_BITS, bits_label
from numpy.typing import ArrayLike

from .errors import IdentificationError, OutputError, PlanError
from .estimator import RingdownEstimate, estimate_log_decrement, estimate_sine_fit
from .friction_fit import CoulombRingdownEstimate, estimate_coulomb_ringdown

SIDES = ("motor", "load")
CLAMPED = {"motor": "load", "load": "motor"}  # the joint held during each side's experiment
PARAMETERS = {"motor": ("motor_inertia", "motor_damping"), "load": ("load_inertia", "load_damping")}
SYMBOLS = {"motor": ("I_m", "B_m"), "load": ("I_L", "B_L")}
METHODS = ("log_decrement", "sine_fit", "coulomb_fit")
FRICTION_METHOD = "coulomb_fit"  # the one estimator that identifies F_c (and gives intervals)
DEFAULT_BITS = (1, 2, 3, 4, 5, 6, 7)
MAX_INITIAL_CONDITION = 0.3  # [rad] paper 5.1: "various values of ICs (less than 0.3 rad)"
NO_SPRING = ("bits 0 engages no spring: no ringdown, I and B cannot be identified this way "
             "(K_eq = 0; use bits 1..7)")


# -- the plan ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Experiment:
    """One planned ringdown.

    Attributes
    ----------
    index : int
        1-based position in the plan.
    side : str
        ``"motor"`` or ``"load"``: the joint released (the other one is clamped).
    bits : int
        Stiffness bits 1..7 (K_eq = bits * K0).
    initial_condition : float
        Deflection the free joint is released from [rad], 0 < |IC| < 0.3.
    problem : str or None
        Why this experiment cannot be run, or None when it can.
    """

    index: int
    side: str
    bits: int
    initial_condition: float
    problem: str | None = None

    @property
    def runnable(self) -> bool:
        return self.problem is None

    @property
    def clamp(self) -> str:
        """The joint to clamp: the other one."""
        return CLAMPED[self.side]

    @property
    def reset_position(self) -> tuple[float, float]:
        """[theta_m, theta_L] to reset to: the free joint at the IC, the clamped one at 0 [rad]."""
        return (self.initial_condition, 0.0) if self.side == "motor" else (0.0, self.initial_condition)

    def describe(self) -> str:
        return (f"experiment {self.index} ({self.side} side, bits {bits_label(self.bits)}, "
                f"IC {self.initial_condition:g} rad)")


def check_experiment(side: str, bits: int, initial_condition: float) -> None:
    """Raise PlanError saying what is wrong with one experiment's settings, or return None.

    Parameters
    ----------
    side : ``"motor"`` or ``"load"``.
    bits : stiffness bits; 1..7 ring down, 0 engages no spring.
    initial_condition : release deflection [rad]; finite, nonzero, |IC| < 0.3 rad.
    """
    if side not in SIDES:
        raise PlanError(f"unknown side {side!r}: expected one of {', '.join(SIDES)}")
    if isinstance(bits, bool) or not isinstance(bits, (int, np.integer)):
        raise PlanError(f"bits must be an integer 1..{MAX_BITS}, got {bits!r}")
    if bits == 0:
        raise PlanError(NO_SPRING)
    if not 1 <= bits <= MAX_BITS:
        raise PlanError(f"bits {bits} outside 1..{MAX_BITS} (3 springs; bits 0 has no spring)")
    try:
        ic = float(initial_condition)
    except (TypeError, ValueError):
        raise PlanError(f"initial condition must be a number [rad], got {initial_condition!r}") from None
    if not math.isfinite(ic):
        raise PlanError(f"initial condition {ic} rad is not finite")
    if ic == 0.0:
        raise PlanError("initial condition 0 rad: the springs are not deflected, nothing rings down")
    if abs(ic) >= MAX_INITIAL_CONDITION:
        raise PlanError(f"initial condition {ic:g} rad is at or above the {MAX_INITIAL_CONDITION:g} rad "
                        "limit of the paper's experiments (Section 5.1: ICs less than 0.3 rad)")


def plan_experiments(sides: Sequence[str] = SIDES, bits_levels: Sequence[int] = DEFAULT_BITS,
                     initial_conditions: Sequence[float] = (0.1, 0.2),
                     all_combinations: bool = False) -> list[Experiment]:
    """The experiments in the order they run: each side, then each bits level.

    Parameters
    ----------
    sides, bits_levels : the experiments are ``sides x bits_levels`` (sides outer).
    initial_conditions : [rad]; by default cycled over the experiments (experiment i uses
        ``initial_conditions[i % len]``), so two sides x 7 bits are the paper's 14 ringdowns.
    all_combinations : run every initial condition for every (side, bits) instead.

    Returns
    -------
    list of Experiment
        Invalid entries are kept, with ``problem`` saying why, so a run reports them in place
        and carries on with the next one. Raises PlanError only for an empty plan.
    """
    sides, bits_levels, ics = list(sides), list(bits_levels), list(initial_conditions)
    for what, values in (("sides", sides), ("bits_levels", bits_levels), ("initial_conditions", ics)):
        if not values:
            raise PlanError(f"{what} is empty: nothing to identify")
    combos = [(s, b) for s in sides for b in bits_levels]
    if all_combinations:
        settings = [(s, b, ic) for s, b in combos for ic in ics]
    else:
        settings = [(s, b, ics[i % len(ics)]) for i, (s, b) in enumerate(combos)]
    plan = []
    for i, (side, bits, ic) in enumerate(settings, start=1):
        try:
            check_experiment(side, bits, ic)
            problem = None
        except PlanError as exc:
            problem = str(exc)
        try:
            ic_value = float(ic)
        except (TypeError, ValueError):
            ic_value = math.nan
        plan.append(Experiment(i, str(side), int(bits) if isinstance(bits, (int, np.integer)) else -1,
                               ic_value, problem))
    return plan


# -- one experiment's results -----------------------------------------------------------------
def relative_error(estimate: float, truth: float | None) -> float:
    """``estimate / truth - 1`` (signed fraction), or NaN without a usable truth."""
    if truth is None or not math.isfinite(truth) or truth == 0 or not math.isfinite(estimate):
        return math.nan
    return estimate / truth - 1.0


@dataclass(frozen=True)
class Outcome:
    """One estimator's result of one experiment (the content of an IdentificationResult).

    ``estimate`` is None when the experiment or the estimator failed; ``message`` says why,
    or summarises the numbers. ``stiffness`` is N*K_eq [N*m/rad], ``k_eq`` = bits*K0.
    ``coulomb_friction_error`` is F_c's signed relative error (NaN unless ``coulomb_fit`` ran
    with a known, nonzero friction truth).
    """

    experiment: Experiment
    method: str
    k_eq: float
    stiffness: float
    estimate: RingdownEstimate | CoulombRingdownEstimate | None
    inertia_error: float = math.nan
    damping_error: float = math.nan
    message: str = ""
    coulomb_friction_error: float = math.nan

    @property
    def success(self) -> bool:
        return self.estimate is not None

    @property
    def side(self) -> str:
        return self.experiment.side

    @property
    def bits(self) -> int:
        return self.experiment.bits

    @property
    def initial_condition(self) -> float:
        return self.experiment.initial_condition

    def _est(self, name: str) -> float:
        # NaN for what this estimator does not give (the log decrement has no F_c, the fit no
        # measured period): every Outcome has the same fields.
        return float(getattr(self.estimate, name, math.nan)) if self.estimate is not None else math.nan

    @property
    def inertia(self) -> float:
        return self._est("inertia")

    @property
    def damping(self) -> float:
        return self._est("damping")

    @property
    def coulomb_friction(self) -> float:
        """F_c [N*m] (``coulomb_fit`` only; NaN otherwise)."""
        return self._est("coulomb_friction")

    @property
    def cycles(self) -> int:
        """Complete cycles used (``coulomb_fit``: half cycles fitted // 2)."""
        if self.estimate is None:
            return 0
        if isinstance(self.estimate, CoulombRingdownEstimate):
            return int(self.estimate.half_cycles) // 2
        return int(self.estimate.cycles)

    def as_dict(self) -> dict[str, Any]:
        """The fields of dvsa_interfaces/IdentificationResult (without the header) plus ``index``."""
        e = self.estimate
        return {
            "index": self.experiment.index, "side": self.side, "bits": self.bits, "k_eq": self.k_eq,
            "method": self.method, "initial_condition": self.initial_condition,
            "damped_period": self._est("damped_period"), "damped_frequency": self._est("damped_frequency"),
            "natural_frequency": self._est("natural_frequency"), "damping_ratio": self._est("damping_ratio"),
            "log_decrement": self._est("log_decrement"), "cycles": self.cycles,
            "inertia": self.inertia, "damping": self.damping,
            "inertia_error": self.inertia_error, "damping_error": self.damping_error,
            "coulomb_friction": self.coulomb_friction, "coulomb_friction_error": self.coulomb_friction_error,
            "inertia_ci": self._est("inertia_ci"), "damping_ci": self._est("damping_ci"),
            "coulomb_friction_ci": self._est("coulomb_friction_ci"),
            "success": e is not None, "message": self.message,
        }


def stiffness_of(bits: int, gear_ratio: float, k0: float) -> tuple[float, float]:
    """(K_eq, N*K_eq) [N*m/rad] of ``bits`` (eq. 6 and the stiffness of eq. 9)."""
    k_eq = model.k_eq(bits, k0) if 0 <= bits <= MAX_BITS else math.nan
    return k_eq, float(gear_ratio) * k_eq


def failed(experiment: Experiment, reason: str, gear_ratio: float, k0: float,
           methods: Sequence[str] = METHODS) -> list[Outcome]:
    """One failed Outcome per estimator, the message naming the experiment and the reason."""
    k_eq, stiffness = stiffness_of(experiment.bits, gear_ratio, k0)
    message = f"{experiment.describe()}: {reason}"
    return [Outcome(experiment, m, k_eq, stiffness, None, message=message) for m in methods]


def identify(experiment: Experiment, t: ArrayLike, x: ArrayLike, gear_ratio: float, k0: float,
             truth: tuple[float, float] | None = None, *, min_cycles: int = 3, efficiency: float = 1.0,
             resolution: float = 0.0, friction_truth: float | None = None) -> list[Outcome]:
    """Run the three estimators on one recorded ringdown; an estimator that fails says why.

    Parameters
    ----------
    experiment : the experiment the trace belongs to.
    t, x : sample times [s] and angle of the free joint [rad].
    gear_ratio, k0 : N [-] and K0 [N*m/rad]: the free joint sees N * bits * K0 (eq. 9).
    truth : (I, B) of the free side to compute relative errors against, or None.
    min_cycles : fewest usable complete cycles the estimators accept (3: eq. 10 needs m >= 1,
        and a few cycles keep noise and quantisation at bay).
    efficiency : gear efficiency eta in (0, 1] the ``coulomb_fit`` assumes (1: no gear loss).
    resolution : encoder count [rad] (2 pi / counts) the ``coulomb_fit`` models, 0 if none.
    friction_truth : F_c of the free side [N*m] for ``coulomb_fit``'s F_c error, or None.

    Returns
    -------
    list of Outcome
        ``[log_decrement, sine_fit, coulomb_fit]``. Never raises IdentificationError: a trace
        with NaN, too few cycles or K_eq = 0 gives ``success = False`` and the estimator's message.
    """
    k_eq, stiffness = stiffness_of(experiment.bits, gear_ratio, k0)
    if not experiment.runnable:
        return failed(experiment, str(experiment.problem), gear_ratio, k0)
    inertia_true, damping_true = truth if truth is not None else (None, None)
    outcomes: list[Outcome] = []
    log_dec: RingdownEstimate | None = None
    sym_i, sym_b = SYMBOLS[experiment.side]
    for method in METHODS:
        try:
            if method == "log_decrement":
                est = log_dec = estimate_log_decrement(t, x, stiffness, min_cycles=min_cycles)
            elif method == "sine_fit":
                est = estimate_sine_fit(t, x, stiffness, initial=log_dec)
            else:
                est = estimate_coulomb_ringdown(t, x, stiffness, efficiency=efficiency, resolution=resolution)
        except IdentificationError as exc:
            outcomes.append(Outcome(experiment, method, k_eq, stiffness, None,
                                    message=f"{experiment.describe()}: {method}: {exc}"))
            continue
        ei, eb = relative_error(est.inertia, inertia_true), relative_error(est.damping, damping_true)
        errs = "" if math.isnan(ei) else f" (errors {100 * ei:+.2g} %, {100 * eb:+.2g} %)"
        if isinstance(est, CoulombRingdownEstimate):
            ef = relative_error(est.coulomb_friction, friction_truth)
            ferr = "" if math.isnan(ef) else f" ({100 * ef:+.2g} %)"
            outcomes.append(Outcome(
                experiment, method, k_eq, stiffness, est, ei, eb,
                f"{method}: {sym_i} = {est.inertia:.6g} +- {est.inertia_ci:.2g} kg*m^2, {sym_b} = "
                f"{est.damping:.6g} +- {est.damping_ci:.2g} N*m*s/rad{errs}, F_c = {est.coulomb_friction:.4g} "
                f"+- {est.coulomb_friction_ci:.2g} N*m{ferr} ({100 * est.confidence:g} % CI, eta "
                f"{est.efficiency:g}, {est.half_cycles} half cycles)", ef))
            continue
        outcomes.append(Outcome(
            experiment, method, k_eq, stiffness, est, ei, eb,
            f"{method}: {sym_i} = {est.inertia:.6g} kg*m^2, {sym_b} = {est.damping:.6g} N*m*s/rad "
            f"from {est.cycles} cycles{errs}"))
    return outcomes


# -- aggregation over configurations ----------------------------------------------------------
@dataclass(frozen=True)
class Aggregate:
    """Mean and spread of one identified parameter over the successful configurations."""

    name: str
    method: str
    mean: float
    std: float        # sample standard deviation (ddof = 1; 0 for a single value)
    minimum: float
    maximum: float
    count: int
    bits: tuple[int, ...] = field(default=())
    initial_conditions: tuple[float, ...] = field(default=())

    @property
    def relative_spread(self) -> float:
        """(max - min) / mean [-]."""
        return (self.maximum - self.minimum) / self.mean if self.mean else math.nan


def _record(result: Any) -> Mapping[str, Any]:
    if hasattr(result, "as_dict"):
        return result.as_dict()
    if isinstance(result, Mapping):
        return result
    return {k: getattr(result, k) for k in ("side", "bits", "method", "initial_condition", "inertia",
                                            "damping", "success")}


def aggregate(results: Iterable[Any], method: str = "log_decrement") -> dict[str, Aggregate]:
    """Mean, std, min and max of I and B per side over the successful results of ``method``.

    Parameters
    ----------
    results : Outcome objects, dicts or IdentificationResult-like objects (``side``, ``bits``,
        ``method``, ``initial_condition``, ``inertia``, ``damping``, ``success``).
    method : the estimator whose numbers are averaged.

    Returns
    -------
    dict
        Parameter name (``motor_inertia``, ...) -> Aggregate; a side without a successful,
        finite result is absent.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}: expected one of {', '.join(METHODS)}")
    out: dict[str, Aggregate] = {}
    records = [_record(r) for r in results]
    for side in SIDES:
        chosen = [r for r in records if r["side"] == side and r["method"] == method and r["success"]
                  and math.isfinite(r["inertia"]) and math.isfinite(r["damping"])]
        if not chosen:
            continue
        bits = tuple(sorted({int(r["bits"]) for r in chosen}))
        ics = tuple(sorted({float(r["initial_condition"]) for r in chosen}))
        for key, name in zip(("inertia", "damping"), PARAMETERS[side]):
            v = np.array([float(r[key]) for r in chosen])
            out[name] = Aggregate(name, method, float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0,
                                  float(v.min()), float(v.max()), int(v.size), bits, ics)
    return out


# -- the parameter file -----------------------------------------------------------------------
def yaml_float(value: float) -> str:
    """A float literal every YAML reader takes as a float (PyYAML needs a '.' and a signed exponent)."""
    if not math.isfinite(value):
        raise ValueError(f"cannot write a non-finite parameter value {value!r}")
    text = repr(float(value))
    mantissa, _, exponent = text.partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    if exponent and exponent[0] not in "+-":
        exponent = "+" + exponent
    return mantissa + ("e" + exponent if exponent else "")


def _ranges(values: Sequence[float]) -> str:
    return ", ".join(f"{v:g}" for v in values)


def parameter_yaml(aggregates: Mapping[str, Aggregate], nodes: Sequence[str], method: str,
                   when: datetime | None = None, note: str = "") -> str:
    """The identified parameters as a ROS parameter file: one ``/**/<node>`` section per node.

    Each section holds ``ros__parameters`` with motor_inertia, motor_damping, load_inertia and
    load_damping (those identified); comments give the method, count, std/min/max and the date.
    Raises ValueError if nothing was identified.
    """
    if not aggregates:
        raise ValueError("no parameter was identified: nothing to write")
    when = when or datetime.now(timezone.utc)
    lines = [
        "# DVSA parameters identified from clamped ringdowns (paper Section 3, eqs. 9-15).",
        f"# Written by dvsa_ident's identifier on {when.isoformat(timespec='seconds')}.",
        f"# Method: {method}; each value is the mean over the successful experiments (stiffness bits",
        "# x initial conditions), with the sample std, min and max over them in the comment.",
        "# Load after config/dvsa.yaml so these override the nominal values, e.g.",
        "#   lqr_controller --ros-args --params-file config/dvsa.yaml --params-file <this file>",
    ]
    if note:
        lines += [f"# {line}" for line in note.splitlines()]
    missing = [name for side in SIDES for name in PARAMETERS[side] if name not in aggregates]
    if missing:
        lines.append(f"# Not identified (no successful experiment): {', '.join(missing)}; "
                     "the controllers keep their nominal values for these.")
    for node in nodes:
        lines += [f"/**/{node}:", "  ros__parameters:"]
        for side in SIDES:
            for name in PARAMETERS[side]:
                a = aggregates.get(name)
                if a is None:
                    continue
                lines.append(
                    f"    {name}: {yaml_float(a.mean)}  # {a.method}, mean of {a.count} (bits "
                    f"{_ranges(a.bits)}; IC {_ranges(a.initial_conditions)} rad): std {a.std:.3g}, "
                    f"min {a.minimum:.10g}, max {a.maximum:.10g}")
    return "\n".join(lines) + "\n"


def write_parameter_file(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, then rename).

    The folder is created if needed. Raises OutputError naming the path and the reason when it
    cannot be written; an existing file is then left as it was.
    """
    path = Path(path).expanduser()
    tmp: str | None = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():
            raise IsADirectoryError(21, "is a directory")
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise OutputError(f"cannot write the identified parameters to {path}: "
                          f"{exc.strerror or exc}") from None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
    return path.resolve()
