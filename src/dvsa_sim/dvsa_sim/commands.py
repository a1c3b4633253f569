"""Converting the plant's topic and service inputs into validated plain values (no rclpy import)."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .actuator import finite_vector
from .errors import InvalidCommandError
from .model import JOINTS


def order_by_joint(names: Sequence[str], values: Sequence[float], what: str) -> np.ndarray:
    """Return ``values`` reordered to [motor, load] by ``names``, or raise InvalidCommandError.

    ``names`` must be the two joints in any order; ``values`` finite, one per name.
    """
    names = list(names)
    if sorted(names) != sorted(JOINTS):
        unknown = [n for n in names if n not in JOINTS]
        detail = f"unknown joint names {unknown}" if unknown else f"names {names}"
        raise InvalidCommandError(f"{what}: {detail}; expected exactly {list(JOINTS)}")
    arr = finite_vector(values, len(names), what, InvalidCommandError)
    return np.array([arr[names.index(j)] for j in JOINTS])
