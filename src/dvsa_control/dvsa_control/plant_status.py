"""What the plant reports about itself that an integrating controller must know (pure, no ROS).

The plant's watchdog applies zero torque when the newest command is too old, and a clamped joint
holds still whatever it is commanded: in both cases the tracking error a controller sees is not
the answer to its commands, so an integrator must not accumulate it (anti-windup, issue 14).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PlantStatus:
    """The plant's status at one state's stamp (``dvsa_interfaces/ActuatorState`` and the watchdog).

    Attributes
    ----------
    watchdog_tripped : the plant is applying zero torque because no fresh command arrived.
    motor_clamped, load_clamped : the joint is held at its angle with zero velocity.
    applied : torques [T_in, T_ext] [N*m] the plant applies now, or None if not reported; a
        controller that re-enters after a gap starts from these (zero while the watchdog trips).
    """

    watchdog_tripped: bool = False
    motor_clamped: bool = False
    load_clamped: bool = False
    applied: np.ndarray | None = None

    @property
    def frozen(self) -> bool:
        """True when the plant is not applying our commands: integrate nothing."""
        return self.watchdog_tripped or self.motor_clamped or self.load_clamped


NOMINAL = PlantStatus()
"""The status of a lockstep plant: commands applied, nothing clamped (today's behaviour)."""
