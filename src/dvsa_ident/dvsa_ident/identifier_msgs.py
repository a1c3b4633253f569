"""The identifier's outcomes as ``dvsa_interfaces/IdentificationResult`` (pure: duck-typed, no rclpy import)."""
from __future__ import annotations

from typing import Any

from dvsa_common.stamps import set_ns

from .experiment import Outcome

# The float fields of the message, named as in Outcome.as_dict()
FLOAT_FIELDS = ("k_eq", "initial_condition", "damped_period", "damped_frequency", "natural_frequency",
                "damping_ratio", "log_decrement", "inertia", "damping", "inertia_error", "damping_error",
                "coulomb_friction", "coulomb_friction_error", "inertia_ci", "damping_ci", "coulomb_friction_ci")


def fill_result(msg: Any, outcome: Outcome, stamp_ns: int | None) -> Any:
    """Fill ``msg`` (an IdentificationResult) with ``outcome``, stamped ``stamp_ns`` (None: left as is); return it."""
    d = outcome.as_dict()
    if stamp_ns is not None:
        set_ns(msg.header.stamp, stamp_ns)
    msg.side, msg.bits, msg.method, msg.message, msg.success = d["side"], min(max(d["bits"], 0), 255), \
        d["method"], d["message"], d["success"]
    msg.cycles = int(d["cycles"])
    for key in FLOAT_FIELDS:
        if hasattr(msg, key):  # interfaces built before the coulomb_fit fields
            setattr(msg, key, float(d[key]))
    return msg
