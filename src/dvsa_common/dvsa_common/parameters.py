"""Node parameters written as dataclass fields (pure: no rclpy).

A field made with :func:`parameter` carries its description, range and choices in its
``metadata``; :func:`dvsa_common.rosutil.declare_dataclass` declares one node parameter per field
from them, so a parameter's default, unit and range have one source: the dataclass. The pure
cores keep their own dataclasses this way (``dvsa_sim.model.ActuatorParams``), and each node's
other settings are one such dataclass next to it (``*_params.py``).
"""
from __future__ import annotations

from dataclasses import field
from typing import Any, Sequence


def parameter(default: Any, description: str, minimum: float | None = None, maximum: float | None = None, *,
              choices: Sequence[str] | None = None, read_only: bool = True) -> Any:
    """A dataclass field that also describes itself as a node parameter.

    Parameters
    ----------
    default : the value without a parameter file; a tuple is declared as a ROS array.
    description : what it means, with its unit in brackets.
    minimum, maximum : the range a number must lie in (None: open).
    choices : the only values a string may take.
    read_only : False for a parameter that may be set while the node runs.
    """
    return field(default=default, metadata={"description": description, "minimum": minimum, "maximum": maximum,
                                            "choices": tuple(choices) if choices else None, "read_only": read_only})
