"""Named exceptions of the actuator emulator: each message says what was wrong."""
from dvsa_common.errors import ConfigError  # noqa: F401  (the shared one: model and nodes raise the same class)


class DvsaInputError(ValueError):
    """Base class: an input was refused and the emulator's state is untouched."""


class InvalidBitsError(DvsaInputError):
    """A stiffness bit pattern outside 0..7."""


class UnknownJointError(DvsaInputError):
    """A joint name other than the actuator's ``motor`` and ``load``."""


class InvalidStateError(DvsaInputError):
    """A reset with wrong lengths or non-finite values."""


class InvalidCommandError(DvsaInputError):
    """A torque command with non-finite values, wrong length or unknown joint names."""


class InvalidScheduleError(DvsaInputError):
    """A stiffness schedule that is empty, unsorted, mismatched or in the past."""



class InvalidSignalError(DvsaInputError):
    """Sampled signals handed to :mod:`dvsa_sim.power` with mismatched shapes or decreasing times."""
