"""Named exceptions of the controllers and the trajectory planner: each message says what was wrong."""


class ControlError(ValueError):
    """Base class: an input the controllers cannot use; nothing was changed."""


class TrajectoryError(ControlError):
    """A reference trajectory that cannot be planned (base of the trajectory errors)."""


class MismatchedLengthError(TrajectoryError):
    """Waypoint arrays whose lengths do not match the joints or each other."""


class NonIncreasingTimeError(TrajectoryError):
    """Waypoint times that are not strictly increasing (or negative)."""


class UnknownJointError(TrajectoryError):
    """A joint other than ``motor`` and ``load``, a duplicate, or a missing one."""


class NonFiniteError(TrajectoryError):
    """A NaN or infinite time, position or velocity."""


class DesignError(ControlError):
    """A controller design that cannot be made: bad weights or gains, uncontrollable or unstable."""


class WeightError(DesignError):
    """LQR weights Q or R of the wrong size, not symmetric or not (semi-)definite."""


class GainError(DesignError):
    """CTC gains kp, kd of the wrong size, not finite or not positive."""
