"""Named exceptions of the ringdown identification: each message says what was wrong."""


class IdentificationError(ValueError):
    """Base class: a ringdown trace or stiffness from which no parameters can be identified."""


class InvalidTraceError(IdentificationError):
    """A trace with non-finite values, mismatched lengths, too few samples or unsorted times."""


class TooFewCyclesError(IdentificationError):
    """Fewer complete, above-noise oscillation cycles than the estimator needs."""

    def __init__(self, found: int, minimum: int, detail: str = "") -> None:
        self.found = found
        self.minimum = minimum
        msg = (f"found {found} usable complete cycle(s) in the ringdown, need at least {minimum}")
        super().__init__(msg + (f": {detail}" if detail else ""))


class ZeroStiffnessError(IdentificationError):
    """A stiffness N*K_eq that is zero, negative or not finite."""

    def __init__(self, stiffness: float) -> None:
        self.stiffness = stiffness
        if stiffness == 0:
            msg = ("stiffness N*K_eq = 0 N*m/rad: bits 0 engages no spring, and with K_eq = 0 "
                   "there is no oscillation (a free mass has no ringdown); "
                   "identify with bits 1..7")
        else:
            msg = (f"stiffness N*K_eq must be finite and > 0 N*m/rad, got {stiffness!r}; "
                   "K_eq = 0 (bits 0) has no oscillation to identify")
        super().__init__(msg)



class ExperimentError(RuntimeError):
    """An experiment step on the graph failed: a service refused, timed out or is missing."""


class PlanError(ValueError):
    """An experiment that cannot be run as planned (bits 0, an initial condition out of range...)."""


class OutputError(OSError):
    """The identified parameters could not be written (folder not writable, path is a folder...)."""


class FitDivergedError(IdentificationError):
    """A nonlinear ringdown fit that did not converge, or whose parameters are not separable."""
