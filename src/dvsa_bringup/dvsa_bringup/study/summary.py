"""From the table of runs: per-controller summary, Sobol' indices, tolerated ranges, figures, report.md.

The criteria are :data:`CRITERIA` (written into every report.md).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from . import sampling
from .spec import MODEL_PARAMETERS, Study

CRITERIA = """\
* **stable**: the linear closed loop (the controller's gains on the true plant, saturation aside) has
  every pole inside the unit circle at every bits level the plan uses, and the run stays bounded
  (finite, error below 1 rad, `dvsa_control.batch.DIVERGED_ERROR`). A law without a linear form
  (the scalar path) is judged by the run alone.
* **success**: stable and worst-axis max error at most the study's `success.max_error_deg`.
* **alone**: each parameter swept over its range (41 points) with every other input exact (model
  ratios 1, no noise); the interval around the exact value where every point succeeds.
* **as sampled**: the parameter's sampled values in equal-count bins; the bins around the exact value
  whose success rate is at least 95 % with the other inputs as sampled."""
SWEEP_POINTS = 41
QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
TOLERATED = 0.95
SOBOL_METRICS = ("max_error", "rms_error", "energy", "success")
REPORTED = ("rms_error", "max_error", "energy", "peak_torque", "time_at_limit", "settling_time")


def _finite(y: np.ndarray, cap: float | None = None) -> np.ndarray:
    """Y for SALib: non-finite (diverged) runs at the largest finite value (or ``cap``)."""
    y = np.asarray(y, dtype=float)
    good = np.isfinite(y)
    top = cap if cap is not None else (y[good].max() if good.any() else 0.0)
    return np.where(good, np.minimum(y, top) if cap is not None else y, top)


def sobol_indices(study: Study, df) -> dict[str, Any]:
    """First- and total-order Sobol' indices with 95 % confidence half-widths, per controller and metric."""
    from SALib.analyze import sobol

    from dvsa_control.batch import DIVERGED_ERROR

    prob = sampling.problem(study)
    out: dict[str, Any] = {}
    for name, part in df.groupby("controller", sort=False):
        part = part.sort_values("sample")
        out[name] = {}
        for metric in SOBOL_METRICS:
            y = _finite(part[metric].to_numpy(dtype=float), DIVERGED_ERROR if "error" in metric else None)
            if np.var(y) == 0:
                out[name][metric] = {"constant": float(y[0])}
                continue
            res = sobol.analyze(prob, y, calc_second_order=False, conf_level=0.95, seed=study.seed)
            out[name][metric] = {p: {k: float(res[k][i]) for k in ("S1", "S1_conf", "ST", "ST_conf")}
                                 for i, p in enumerate(prob["names"])}
    return out


def tolerated(study: Study, part) -> dict[str, dict[str, float | bool]]:
    """Per varied parameter: the range around the exact value where success >= TOLERATED."""
    out = {}
    ok = part["success"].to_numpy(dtype=bool)
    for name in study.varied:
        x = part[name].to_numpy(dtype=float)
        bins = max(2, min(20, len(x) // 25))
        edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)))
        idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
        rate = np.array([ok[idx == b].mean() if np.any(idx == b) else np.nan for b in range(len(edges) - 1)])
        exact = 1.0 if name in MODEL_PARAMETERS else float(x.min())
        home = int(np.clip(np.searchsorted(edges, exact, side="right") - 1, 0, len(rate) - 1))
        entry: dict[str, float | bool] = {"sampled_low": float(x.min()), "sampled_high": float(x.max())}
        if not rate[home] >= TOLERATED:
            entry.update(low=math.nan, high=math.nan, whole_range=False)
        else:
            lo = hi = home
            while lo > 0 and rate[lo - 1] >= TOLERATED:
                lo -= 1
            while hi < len(rate) - 1 and rate[hi + 1] >= TOLERATED:
                hi += 1
            entry.update(low=float(edges[lo]), high=float(edges[hi + 1]), whole_range=bool(lo == 0 and hi == len(rate) - 1))
        out[name] = entry
    return out


def sweeps(study: Study, controller: int) -> dict[str, dict[str, float | bool]]:
    """One parameter at a time over its span, the others exact: the interval of success around exact."""
    import dataclasses

    from .runs import run_chunk
    from .spec import Distribution

    exact = {n: Distribution("fixed", 1.0 if n in MODEL_PARAMETERS else 0.0) for n in study.parameters}
    for n, d in study.parameters.items():
        if n == "encoder_counts" and not d.varied:
            exact[n] = d  # a fixed encoder is part of the setup, not an error
    out = {}
    for name in study.varied:
        lo, hi = sampling.span(study.parameters[name])
        line = dataclasses.replace(study, parameters={**exact, name: Distribution("uniform", lo, hi)},
                                   design="line", size=SWEEP_POINTS)
        rows = run_chunk(line, controller, 0, SWEEP_POINTS)
        x, ok = rows[name], rows["success"].astype(bool)
        home = int(np.argmin(np.abs(x - exact[name].a)))
        entry: dict[str, float | bool] = {"sampled_low": lo, "sampled_high": hi}
        if not ok[home]:
            entry.update(low=math.nan, high=math.nan, whole_range=False)
        else:
            a = b = home
            while a > 0 and ok[a - 1]:
                a -= 1
            while b < len(x) - 1 and ok[b + 1]:
                b += 1
            entry.update(low=float(x[a]), high=float(x[b]), whole_range=bool(a == 0 and b == len(x) - 1))
        out[name] = entry
    return out


def summarize(study: Study, df) -> dict[str, Any]:
    """The summary.json content: per controller success rate, metric quantiles, tolerated ranges, Sobol'."""
    summary: dict[str, Any] = {"study": study.name, "digest": study.digest(), "design": study.design,
                               "runs_per_controller": sampling.count(study), "scenario": study.scenario.name,
                               "success_max_error_deg": math.degrees(study.max_error), "controllers": {}}
    for name, part in df.groupby("controller", sort=False):
        entry = {"kind": str(part["kind"].iloc[0]), "runs": int(len(part)),
                 "success_rate": float(part["success"].mean()), "stable_rate": float(part["stable"].mean()),
                 "paths": {str(k): int(v) for k, v in part["path"].value_counts().items()},
                 "quantiles": {m: dict(zip([f"q{int(100 * q):02d}" for q in QUANTILES],
                                           [float(v) for v in np.nanquantile(part[m].to_numpy(float), QUANTILES)]))
                               if part[m].notna().any() else {} for m in REPORTED},
                 "tolerated": tolerated(study, part),
                 "alone": sweeps(study, [c.name for c in study.controllers].index(name))}
        summary["controllers"][name] = entry
    if study.design == "sobol":
        summary["sobol"] = sobol_indices(study, df)
    return summary


def write_summary(path: Path, summary: dict) -> None:
    path.write_text(json.dumps(summary, indent=1, default=float, allow_nan=True))


def _label(name: str) -> str:
    return f"{name} (ratio)" if name in MODEL_PARAMETERS else name


def figures(study: Study, df, summary: dict, out: Path) -> list[Path]:
    """indices.png (Sobol'), success_map.png (two parameters), distributions.png; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary["controllers"])
    made = []
    if "sobol" in summary:
        fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 3.6), squeeze=False)
        for ax, name in zip(axes[0], names):
            idx = summary["sobol"][name]["max_error"]
            if "constant" in idx:
                ax.set_title(f"{name}: max error constant")
                continue
            p = list(idx)
            x = np.arange(len(p))
            for off, key, label in ((-0.2, "S1", "first order"), (0.2, "ST", "total order")):
                ax.bar(x + off, [idx[k][key] for k in p], 0.4, yerr=[idx[k][key + "_conf"] for k in p], label=label,
                       capsize=3)
            ax.set_xticks(x, p)
            ax.set_ylim(bottom=min(0.0, ax.get_ylim()[0]))
            ax.set_title(f"{name}: Sobol' indices of max error")
            ax.legend(fontsize=8)
        made.append(_save(fig, out / "indices.png"))
    pair = _pair(study, summary)
    if pair:
        fig, axes = plt.subplots(1, len(names), figsize=(5 * len(names), 4), squeeze=False)
        for ax, name in zip(axes[0], names):
            part = df[df["controller"] == name]
            ok = part["success"].to_numpy(bool)
            a, b = part[pair[0]].to_numpy(float), part[pair[1]].to_numpy(float)
            ax.scatter(a[~ok], b[~ok], s=6, c="tab:red", label="fails", linewidths=0)
            ax.scatter(a[ok], b[ok], s=6, c="tab:green", label="tracks", linewidths=0)
            ax.set_xlabel(_label(pair[0]))
            ax.set_ylabel(_label(pair[1]))
            ax.set_title(f"{name}: success {100 * ok.mean():.1f} %")
            ax.legend(fontsize=8, loc="upper right")
        made.append(_save(fig, out / "success_map.png"))
    metrics = (("max_error", "worst-axis max error [deg]", True), ("rms_error", "worst-axis RMS error [deg]", True),
               ("energy", "energy [J]", False), ("peak_torque", "peak torque [N*m]", False))
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.4))
    for ax, (m, label, angle) in zip(axes, metrics):
        for name in names:
            v = df.loc[df["controller"] == name, m].to_numpy(float)
            v = np.degrees(v) if angle else v
            v = v[np.isfinite(v) & (v > 0)]
            if v.size:
                ax.hist(v, bins=np.geomspace(v.min(), v.max() * 1.0001, 40) if v.max() > v.min() else 10,
                        histtype="step", label=name)
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.legend(fontsize=8)
    made.append(_save(fig, out / "distributions.png"))
    return made


def _pair(study: Study, summary: dict) -> tuple[str, str] | None:
    """The two parameters of the success map: the grid's, else the two of largest total order."""
    v = study.varied
    if len(v) < 2:
        return None
    if "sobol" in summary:
        st = {p: 0.0 for p in v}
        for per in summary["sobol"].values():
            idx = per.get("success") if "constant" not in per.get("success", {"constant": 0}) else per["max_error"]
            if "constant" not in idx:
                for p in v:
                    st[p] = max(st[p], idx[p]["ST"])
        v = sorted(v, key=lambda p: -st[p])
    return v[0], v[1]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
