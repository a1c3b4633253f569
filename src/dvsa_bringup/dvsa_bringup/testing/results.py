"""What ``run_scenario`` returns: the recorded run's metrics (pure: no ROS)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dvsa_sim.model import JOINTS

from ..report import tracking_table
from ..scenarios import Scenario
from ..summary import TORQUES


@dataclass(frozen=True)
class ScenarioResult:
    """One recorded scenario run.

    Attributes
    ----------
    scenario : the scenario as run (its controller and parameters included).
    run_dir : the run folder (``bag/``, ``logs/``, ``metrics.json``, figures if asked).
    bag : the bag folder.
    metrics : :func:`dvsa_bringup.summary.summarize`'s dict, as ``dvsa scenario`` writes to metrics.json.
    codes : exit code per node process (empty for an in-process run).
    """

    scenario: Scenario
    run_dir: Path
    bag: Path
    metrics: dict[str, Any]
    codes: dict[str, int | None]

    def _tracking(self, key: str) -> dict[str, float]:
        tr = self.metrics.get("tracking", {})
        return {axis: _num((tr.get(axis) or {}).get(key)) for axis in JOINTS}

    @property
    def rms_error_deg(self) -> dict[str, float]:
        """RMS tracking error per axis (``motor``, ``load``) [deg]; NaN if not recorded."""
        return self._tracking("rms_error_deg")

    @property
    def max_error_deg(self) -> dict[str, float]:
        """Largest absolute tracking error per axis [deg]."""
        return self._tracking("max_error_deg")

    @property
    def worst_rms_deg(self) -> float:
        """The larger of the two axes' RMS errors [deg] (the issue's "worst-axis RMS")."""
        return max(self.rms_error_deg.values())

    @property
    def energy_J(self) -> dict[str, float]:
        """Energy per axis and ``total`` [J] (integral of |T w|, as the paper's Table 4)."""
        po = self.metrics.get("power", {})
        return {k: _num((po.get(k) or {}).get("energy_J")) for k in (*JOINTS, "total")}

    @property
    def peak_torque_Nm(self) -> dict[str, float]:
        """Largest applied |T_in| and |T_ext| [N*m]."""
        peak = (self.metrics.get("torque") or {}).get("applied_peak_Nm") or {}
        return {k: _num(peak.get(k)) for k in TORQUES}

    @property
    def samples(self) -> int:
        """Joint states paired with a desired sample (the tracking metrics' sample count)."""
        return int(self.metrics.get("tracking", {}).get("samples") or 0)

    def table(self) -> str:
        """This run as a row of the paper report's tracking table (Markdown, with its header)."""
        return tracking_table({self.scenario.name: self.metrics})


def _num(x: Any) -> float:
    return math.nan if x is None else float(x)
