"""Analyse a recorded run: metrics (``metrics.json``, ``metrics.md``) and figures like the paper's 4–11.

``analyze(bag)`` reads the bag, computes :func:`dvsa_bringup.summary.summarize`, and draws, as PNG:

- ``response.png``: reference (desired) and response of the motor θm (top) and the load θL (bottom) [deg];
- ``inputs.png``: the input torques T_in (motor) and T_ext (load) [N·m], applied and commanded, with the limit;
- ``error.png``: response minus desired of both joints, signed [deg] (top) and its magnitude [rad] on a
  log scale with the tolerance band (bottom), when a desired signal was recorded.

A time window (``t_from``/``t_to`` [s of the bag: since its first joint state], or ``span="reference"``:
the span of the last reference, from its start to its last point) restricts the figures and every
metric to that window (:func:`window`, :func:`reference_span`). ``metrics.json`` holds the window and
the run's trust verdict (:mod:`dvsa_bringup.trust`).

Every figure marks the stiffness switches with vertical lines labelled with the new bits.
Output folder: ``out_dir``, else the run folder when the bag folder is ``<run>/bag``, else
``<bag>-analysis`` beside it (never inside the bag folder). Plain matplotlib ``Figure`` objects
(Agg canvas): no pyplot state, no display needed.

Command line: ``python -m dvsa_bringup.analysis BAG [--out DIR] [--from S] [--to S] [--span reference]
[--tolerance RAD]`` prints the Markdown summary (``dvsa analyze`` takes the same options).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from dvsa_sim.model import bits_label

from .bag import Run, read_run
from .errors import BagError
from .metrics import align, switches
from .report import to_markdown
from .summary import summarize

DEFAULT_TOLERANCE = 1e-3
"""Tolerance band of the error panel [rad] (0.057 deg: the paper's errors are below it when tracking)."""


class WindowError(BagError):
    """A time window that selects nothing, or a span that the bag cannot give (no reference)."""


def window(run: Run, t_from: float | None = None, t_to: float | None = None) -> Run:
    """``run`` restricted to ``t_from <= t <= t_to`` [s of the bag, the joint states' ``t``] (None: open).

    The time axis is unchanged (``t0_ns`` stays the first joint state's stamp), so the figures show
    the bag's seconds. Plans, references and identification results are kept whole (context).
    """
    lo = -np.inf if t_from is None else float(t_from)
    hi = np.inf if t_to is None else float(t_to)
    if not lo <= hi:
        raise WindowError(f"--from {t_from} s is after --to {t_to} s")

    def cut(series: Any) -> Any:
        keep = (series.t >= lo) & (series.t <= hi)
        return replace(series, **{f: getattr(series, f)[keep] for f in series.__dataclass_fields__})

    js = cut(run.joint_states)
    if len(run.joint_states) and not len(js):
        raise WindowError(f"no joint states in [{lo:g}, {hi:g}] s: the bag spans 0 to {run.duration:g} s")
    stamps, logs = run.raw_joint_states
    raw_t = (stamps - run.t0_ns) * 1e-9
    raw = (stamps[(raw_t >= lo) & (raw_t <= hi)], logs[(raw_t >= lo) & (raw_t <= hi)])
    return replace(run, joint_states=js, torque_command=cut(run.torque_command), desired=cut(run.desired),
                   actuator_state=cut(run.actuator_state), raw_joint_states=raw)


def reference_span(run: Run, index: int = -1) -> tuple[float, float]:
    """``(start, end)`` [s of the bag] of reference ``index`` (default the last one received).

    Start is its ``header.stamp`` on the graph clock, or for a stamp of 0 the first joint state
    received after it (the controller starts it there); end is start plus its last ``time_from_start``.
    """
    if not run.references:
        raise WindowError("--span reference: the bag holds no reference")
    try:
        ref = run.references[index]
    except IndexError:
        raise WindowError(f"reference {index}: the bag holds {len(run.references)}") from None
    js = run.joint_states
    if ref["stamp_ns"]:
        start = (ref["stamp_ns"] - run.t0_ns) * 1e-9
    else:
        after = np.flatnonzero(js.log_ns >= ref["log_ns"]) if len(js) else np.zeros(0, int)
        start = float(js.t[after[0]]) if after.size else 0.0
    last = max((p["time_from_start"] for p in ref["points"]), default=0.0)
    return start, start + last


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
    axes[0].set_title(_title(run, "Response: motor θm (top), load θL (bottom); reference dashed"), fontsize=9)
    axes[-1].set_xlabel("t [s]")
    fig.savefig(path)
    return path


def plot_inputs(run: Run, path: Path, torque_limit: float) -> Path:
    """T_in and T_ext [N·m]: applied (joint_states effort) and commanded (torque_command), limits dashed."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 6), dpi=120, layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    js, cmd = run.joint_states, run.torque_command
    for k, (ax, name) in enumerate(zip(axes, ("T_in (motor)", "T_ext (load)"))):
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
    axes[0].set_title(_title(run, f"Inputs: motor torque T_in (top), load torque T_ext (bottom); "
                                  f"limit ±{torque_limit:g} N·m"), fontsize=9)
    axes[-1].set_xlabel("t [s]")
    fig.savefig(path)
    return path


def plot_error(run: Run, path: Path, tolerance: float = DEFAULT_TOLERANCE) -> Path | None:
    """Response minus desired at common stamps, both joints: signed [deg] (top), |error| [rad] on a
    log scale with the tolerance band shaded (bottom); None without a desired signal."""
    from matplotlib.figure import Figure

    js, des = run.joint_states, run.desired
    if not len(js) or not len(des):
        return None
    i, j = align(js.t, des.t)
    if i.size == 0:
        return None
    fig = Figure(figsize=(8, 6), dpi=120, layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    err = js.position[i] - des.position[j]
    t = js.t[i]
    for k, name in enumerate(("θm (motor)", "θL (load)")):
        top.plot(t, np.degrees(err[:, k]), label=f"{name} error")
        # Exact zeros have no place on a log axis: drawn at a floor three decades under the band.
        bottom.plot(t, np.maximum(np.abs(err[:, k]), tolerance * 1e-3), label=f"|{name} error|")
    top.set_ylabel("response − reference [deg]")
    bottom.set_yscale("log")
    positive = np.abs(err)[np.abs(err) > 0]
    floor = max(tolerance * 1e-3, 0.3 * float(positive.min())) if positive.size else tolerance * 1e-3
    bottom.axhspan(floor, tolerance, color="tab:green", alpha=0.12, label=f"within {tolerance:g} rad")
    bottom.set_ylim(bottom=min(floor, 0.3 * tolerance))
    bottom.axhline(tolerance, color="tab:green", linestyle="--", linewidth=0.8)
    bottom.set_ylabel("|response − reference| [rad]")
    bottom.set_xlabel("t [s]")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3, which="both" if ax is bottom else "major")
        ax.legend(fontsize=8, loc="upper right")
        _mark_switches(ax, run, label=ax is top)
    top.set_title(_title(run, f"Tracking error of motor θm and load θL\nsigned (top); magnitude on a log "
                              f"scale, band {tolerance:g} rad (bottom)"), fontsize=9)
    fig.savefig(path)
    return path


def analyze(bag_path: str | Path, out_dir: str | Path | None = None, *, torque_limit: float = 35.0,
            band_fraction: float = 0.02, title: str | None = None, t_from: float | None = None,
            t_to: float | None = None, span: str | None = None,
            tolerance: float = DEFAULT_TOLERANCE) -> dict[str, Any]:
    """Read a run, write ``metrics.json``, ``metrics.md`` and the figures; return the summary.

    Parameters
    ----------
    bag_path : the bag (folder, run folder, or storage file; see :func:`dvsa_bringup.bag.read_run`).
    out_dir : where to write (created); default: see the module docstring.
    torque_limit : saturation of the torques [N*m], for the saturation time and the figures.
    band_fraction : settling band as a fraction of each joint's move.
    title : heading of ``metrics.md`` (default: the run folder's name).
    t_from, t_to : the window [s of the bag] the metrics and figures cover (None: open).
    span : ``"reference"`` (the last reference) or ``"reference:N"`` (the N-th, from 0): the window
        is that reference's span; ``t_from``/``t_to``, if given, override either end.
    tolerance : the error panel's band [rad], > 0.

    Returns
    -------
    dict : :func:`~dvsa_bringup.summary.summarize`'s dict plus ``files`` (what was written) and
        ``truncated`` (True when the recorder did not close the bag: the numbers cover what was saved).
    """
    if not (tolerance > 0 and np.isfinite(tolerance)):
        raise WindowError(f"--tolerance must be a positive number of rad, got {tolerance}")
    run = read_run(bag_path)
    out = Path(out_dir) if out_dir is not None else default_out_dir(run.path)
    if span is not None:
        kind, _, number = span.partition(":")
        if kind != "reference" or (number and not number.lstrip("-").isdigit()):
            raise WindowError(f"--span {span!r}: give 'reference' (the last one) or 'reference:N' (the N-th, from 0)")
        start, end = reference_span(run, int(number) if number else -1)
        t_from = start if t_from is None else t_from
        t_to = end if t_to is None else t_to
    if t_from is not None or t_to is not None:
        run = window(run, t_from, t_to)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(run, torque_limit=torque_limit, band_fraction=band_fraction)
    summary["window_s"] = {"from": t_from, "to": t_to, "span": span}
    summary["tolerance_rad"] = tolerance
    files: dict[str, str] = {}
    for name, draw in (("response", lambda p: plot_response(run, p)),
                       ("inputs", lambda p: plot_inputs(run, p, torque_limit)),
                       ("error", lambda p: plot_error(run, p, tolerance))):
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
    add_window_options(parser)
    args = parser.parse_args(argv)
    try:
        summary = analyze(args.bag, args.out, torque_limit=args.torque_limit, band_fraction=args.band,
                          **window_options(args))
    except BagError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(Path(summary["files"]["metrics_md"]).read_text(encoding="utf-8"))
    print(trust_line(summary))
    return 0


def add_window_options(parser: argparse.ArgumentParser) -> None:
    """``--from``, ``--to``, ``--span``, ``--tolerance``: the options of ``dvsa analyze`` too."""
    parser.add_argument("--from", dest="t_from", type=float, default=None, metavar="S",
                        help="start of the window [s of the bag, since its first joint state]")
    parser.add_argument("--to", dest="t_to", type=float, default=None, metavar="S", help="end of the window [s]")
    parser.add_argument("--span", default=None, metavar="reference[:N]",
                        help="window = the span of the last (or N-th) reference; --from/--to override an end")
    parser.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE, metavar="RAD",
                        help=f"tolerance band of the error panel [rad] (default {DEFAULT_TOLERANCE:g})")


def window_options(args: argparse.Namespace) -> dict[str, Any]:
    return {"t_from": args.t_from, "t_to": args.t_to, "span": args.span, "tolerance": args.tolerance}


def trust_line(summary: dict[str, Any]) -> str:
    """``trust: ...`` for the console, from ``summary["trust"]``."""
    trust = summary.get("trust")
    return f"trust: {trust['summary']}" if trust else "trust: no actuator_state recorded, no verdict"


if __name__ == "__main__":
    raise SystemExit(main())
