"""Analyse a recorded run: metrics (``metrics.json``, ``metrics.md``) and figures like the paper's 4–11.

``analyze(bag)`` reads the bag, computes :func:`dvsa_bringup.summary.summarize`, and draws, as PNG:

- ``response.png``: reference (desired) and response of θm (top) and θL (bottom) [deg];
- ``inputs.png``: the input torques T_in and T_ext [N·m], applied and commanded, with the limit;
- ``error.png``: response minus desired [deg] for both joints (when a desired signal was recorded).

Every figure marks the stiffness switches with vertical lines labelled with the new bits.
Output folder: ``out_dir``, else the run folder when the bag folder is ``<run>/bag``, else
``<bag>-analysis`` beside it (never inside the bag folder). Plain matplotlib ``Figure`` objects
(Agg canvas): no pyplot state, no display needed.

Command line: ``python -m dvsa_bringup.analysis BAG [--out DIR]`` prints the Markdown summary.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from dvsa_sim.model import bits_label

from .bag import Run, read_run
from .errors import BagError
from .metrics import align, switches
from .report import to_markdown
from .summary import summarize


def default_out_dir(bag_folder: Path) -> Path:
    """The run folder for ``<run>/bag``, else ``<bag>-analysis`` next to the bag folder."""
    return bag_folder.parent if bag_folder.name == "bag" else bag_folder.with_name(bag_folder.name + "-analysis")


def stiffness_label(bits: int) -> str:
    """``5`` -> ``"101 (5K0)"``: the clutch pattern (bit 2 first, as in the paper's Table 1) and K_eq."""
    return f"{bits_label(bits)} ({bits}K0)"


def _mark_switches(ax: Any, run: Run, label: bool) -> None:
    """Dotted vertical lines at the stiffness switches; with ``label``, the bits written at the top."""
    act = run.actuator_state
    if not len(act):
        return
    ax.margins(y=0.18)  # room at the top for the labels
    style = {"xycoords": ("data", "axes fraction"), "xytext": (3, -11), "textcoords": "offset points",
             "fontsize": 7, "color": "0.25", "bbox": {"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.8}}
    if label:
        ax.annotate(f"bits {stiffness_label(int(act.bits[0]))}", xy=(float(act.t[0]), 1.0), **style)
    for s in switches(act.t, act.bits):
        ax.axvline(s.t, color="0.4", linestyle=":", linewidth=1.0)
        if label:
            ax.annotate(f"→ {stiffness_label(s.new)}", xy=(s.t, 1.0), **style)


def _title(run: Run, what: str) -> str:
    return f"{what} — {run.path.parent.name}/{run.path.name}" + ("  [TRUNCATED BAG]" if run.truncated else "")


def plot_response(run: Run, path: Path) -> Path:
    """θm and θL: reference (desired, dashed) and response (solid) [deg] against time [s]."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 6), dpi=120, layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    js, des = run.joint_states, run.desired
    for k, (ax, name) in enumerate(zip(axes, ("θm (motor)", "θL (load)"))):
        if len(des):
            ax.plot(des.t, np.degrees(des.position[:, k]), "--", color="tab:orange", label="reference")
        if len(js):
            ax.plot(js.t, np.degrees(js.position[:, k]), color="tab:blue", label="response")
        ax.set_ylabel(f"{name} [deg]")
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower right", fontsize=8)
        _mark_switches(ax, run, label=k == 0)
    axes[0].set_title(_title(run, "Input trajectory response (top), output response (bottom)"), fontsize=9)
    axes[-1].set_xlabel("t [s]")
    fig.savefig(path)
    return path


def plot_inputs(run: Run, path: Path, torque_limit: float) -> Path:
    """T_in and T_ext [N·m]: applied (joint_states effort) and commanded (torque_command), limits dashed."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 6), dpi=120, layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    js, cmd = run.joint_states, run.torque_command
    for k, (ax, name) in enumerate(zip(axes, ("T_in", "T_ext"))):
        if len(cmd):
            ax.plot(cmd.t, cmd.effort[:, k], color="0.6", linewidth=0.8, label="commanded")
        if len(js):
            ax.plot(js.t, js.effort[:, k], color="tab:red", label="applied")
        peak = max((float(np.nanmax(np.abs(x.effort[:, k]))) for x in (js, cmd) if len(x)), default=0.0)
        if peak >= 0.5 * torque_limit:  # else the limit lines would flatten the signal
            for sign in (-1, 1):
                ax.axhline(sign * torque_limit, color="k", linestyle="--", linewidth=0.7)
        ax.set_ylabel(f"{name} [N·m]")
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower right", fontsize=8)
        _mark_switches(ax, run, label=k == 0)
    axes[0].set_title(_title(run, f"Input signals (limit ±{torque_limit:g} N·m)"), fontsize=9)
    axes[-1].set_xlabel("t [s]")
    fig.savefig(path)
    return path


def plot_error(run: Run, path: Path) -> Path | None:
    """Response minus desired [deg] at common stamps, both joints; None without a desired signal."""
    from matplotlib.figure import Figure

    js, des = run.joint_states, run.desired
    if not len(js) or not len(des):
        return None
    i, j = align(js.t, des.t)
    if i.size == 0:
        return None
    fig = Figure(figsize=(8, 3.5), dpi=120, layout="constrained")
    ax = fig.subplots()
    err = np.degrees(js.position[i] - des.position[j])
    ax.plot(js.t[i], err[:, 0], label="θm error")
    ax.plot(js.t[i], err[:, 1], label="θL error")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("response − reference [deg]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _mark_switches(ax, run, label=True)
    ax.set_title(_title(run, "Tracking error"), fontsize=9)
    fig.savefig(path)
    return path


def analyze(bag_path: str | Path, out_dir: str | Path | None = None, *, torque_limit: float = 35.0,
            band_fraction: float = 0.02, title: str | None = None) -> dict[str, Any]:
    """Read a run, write ``metrics.json``, ``metrics.md`` and the figures; return the summary.

    Parameters
    ----------
    bag_path : the bag (folder, run folder, or storage file; see :func:`dvsa_bringup.bag.read_run`).
    out_dir : where to write (created); default: see the module docstring.
    torque_limit : saturation of the torques [N*m], for the saturation time and the figures.
    band_fraction : settling band as a fraction of each joint's move.
    title : heading of ``metrics.md`` (default: the run folder's name).

    Returns
    -------
    dict : :func:`~dvsa_bringup.summary.summarize`'s dict plus ``files`` (what was written) and
        ``truncated`` (True when the recorder did not close the bag: the numbers cover what was saved).
    """
    run = read_run(bag_path)
    out = Path(out_dir) if out_dir is not None else default_out_dir(run.path)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(run, torque_limit=torque_limit, band_fraction=band_fraction)
    files: dict[str, str] = {}
    for name, draw in (("response", lambda p: plot_response(run, p)),
                       ("inputs", lambda p: plot_inputs(run, p, torque_limit)),
                       ("error", lambda p: plot_error(run, p))):
        written = draw(out / f"{name}.png")
        if written is not None:
            files[name] = str(written)
    summary["truncated"] = run.truncated
    if run.truncated:
        summary["warning"] = ("the bag was truncated (recorder killed): metrics cover the complete chunks only; "
                              + "; ".join(run.truncation_reasons))
    metrics_json, metrics_md = out / "metrics.json", out / "metrics.md"
    files["metrics_json"], files["metrics_md"] = str(metrics_json), str(metrics_md)
    summary["files"] = files
    metrics_json.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    metrics_md.write_text(to_markdown(summary, title or f"Run {run.path.parent.name}"), encoding="utf-8")
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dvsa_bringup.analysis", description=__doc__.split("\n")[0])
    parser.add_argument("bag", help="bag folder, run folder or .mcap/.db3 file")
    parser.add_argument("--out", help="output folder (default: the run folder)")
    parser.add_argument("--torque-limit", type=float, default=35.0, help="torque saturation [N*m]")
    parser.add_argument("--band", type=float, default=0.02, help="settling band, fraction of the move")
    args = parser.parse_args(argv)
    try:
        summary = analyze(args.bag, args.out, torque_limit=args.torque_limit, band_fraction=args.band)
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(Path(summary["files"]["metrics_md"]).read_text(encoding="utf-8"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
