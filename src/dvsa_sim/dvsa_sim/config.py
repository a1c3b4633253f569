"""The actuator's physical parameters from a ROS parameter file (ActuatorParams is the schema)."""
from __future__ import annotations

import os
from typing import Any, Mapping

from dvsa_common.config import default_parameter_file, node_parameters

from .errors import ConfigError
from .model import ActuatorParams


def actuator_params(values: Mapping[str, Any]) -> ActuatorParams:
    """ActuatorParams from a parameter mapping; unknown keys are ignored, missing ones default."""
    chosen: dict[str, float] = {}
    for key in ActuatorParams.field_names():
        if key in values:
            try:
                chosen[key] = float(values[key])
            except (TypeError, ValueError):
                raise ConfigError(f"{key} must be a number, got {values[key]!r}") from None
    return ActuatorParams(**chosen)


def load_actuator_params(path: str | os.PathLike[str] | None = None, node: str = "plant") -> ActuatorParams:
    return actuator_params(node_parameters(path or default_parameter_file(), node))
