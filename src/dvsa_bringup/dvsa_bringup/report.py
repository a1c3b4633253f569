"""Markdown of runs: ``metrics.md`` of one run (:func:`to_markdown`) and ``report.md`` of a paper run.

:func:`to_markdown` formats :func:`dvsa_bringup.summary.summarize`'s dict (a per-axis table like the
paper's Table 4, timing, events); :func:`write_report` puts Tables 2-4 beside the paper's, the
tracking table, the figures and what differs from the paper. Formatting only: no metric is computed here.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from dvsa_ident.experiment import aggregate
from dvsa_ident.report import identification_tables
from dvsa_sim.config import load_actuator_params

from .scenarios import Scenario

# -- one run: metrics.md --------------------------------------------------------------------------
def _f(x: Any, digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}g}" if abs(x) < 1e4 else f"{x:.0f}"
    return str(x)


def to_markdown(summary: dict[str, Any], title: str = "Run metrics") -> str:
    """The summary as Markdown: a per-axis table like the paper's Table 4, then timing and events."""
    lines = [f"## {title}", ""]
    b = summary.get("bag", {})
    if b.get("truncated"):
        lines += [f"**Bag truncated** (recorder did not close it): {'; '.join(b.get('truncation_reasons', []))}", ""]
    lines += [f"Bag `{b.get('path')}` ({b.get('storage')}), {_f(b.get('duration_s'))} s of joint states.", ""]
    tr, po, tq = summary.get("tracking", {}), summary.get("power", {}), summary.get("torque", {})

    def err(name: str, key: str) -> str:
        return _f((tr.get(name) or {}).get(key))

    def settle(name: str, key: str) -> str:
        s = (tr.get(name) or {}).get("settling")
        return _f(s.get(key)) if s else "–"

    rows = [
        ("RMS tracking error [deg]", err("motor", "rms_error_deg"), err("load", "rms_error_deg"), ""),
        ("max tracking error [deg]", err("motor", "max_error_deg"), err("load", "max_error_deg"), ""),
        (f"settling time, {100 * summary.get('band_fraction', 0.02):g} % band [s]", settle("motor", "settling_time_s"),
         settle("load", "settling_time_s"), ""),
        ("peak applied torque [N·m]", _f((tq.get("applied_peak_Nm") or {}).get("T_in")),
         _f((tq.get("applied_peak_Nm") or {}).get("T_ext")), ""),
        (f"time at the {_f(summary.get('torque_limit_Nm'))} N·m limit [s]", _f((tq.get("applied_saturated_s") or {}).get("T_in")),
         _f((tq.get("applied_saturated_s") or {}).get("T_ext")), ""),
        ("mean power [W]", _f((po.get("motor") or {}).get("mean_power_W")), _f((po.get("load") or {}).get("mean_power_W")),
         _f((po.get("total") or {}).get("mean_power_W"))),
        ("energy [J]", _f((po.get("motor") or {}).get("energy_J")), _f((po.get("load") or {}).get("energy_J")),
         _f((po.get("total") or {}).get("energy_J"))),
    ]
    lines += ["| quantity | θm (motor) | θL (load) | 2 DOF |", "|---|---|---|---|"]
    lines += [f"| {a} | {m} | {l_} | {t} |" for a, m, l_, t in rows]
    tm = summary.get("timing", {})
    if tm:
        lines += ["", "| timing | p50 [ms] | p99 [ms] | max [ms] | other |", "|---|---|---|---|---|"]
        j = tm.get("joint_states")
        if j:
            for src in ("log", "stamp"):
                s = j[src]
                lines.append(f"| joint_states gaps ({'arrival' if src == 'log' else 'stamp'}) | {_f(s['gap_p50_ms'])} | "
                             f"{_f(s['gap_p99_ms'])} | {_f(s['gap_max_ms'])} | {_f(s['rate_hz'], 5)} Hz, {s['count']} msgs |")
            lines.append(f"| joint_states missing steps | | | | {j['missing_steps']} |")
        lat = tm.get("command_latency")
        if lat:
            for key, label in (("from_state_stamp", "command latency (from state stamp)"),
                               ("from_state_arrival", "command latency (from state arrival)")):
                s = lat.get(key)
                if s:
                    lines.append(f"| {label} | {_f(s['p50_ms'])} | {_f(s['p99_ms'])} | {_f(s['max_ms'])} | n = {s['n']} |")
    st = summary.get("stiffness")
    if st:
        sw = ", ".join(f"{s['from']}→{s['to']} at {s['t_s']:.3f} s" for s in st["switches"]) or "none"
        lines += ["", f"Stiffness bits {st['initial_bits']} → {st['final_bits']}; switches: {sw}. "
                      f"Watchdog tripped {100 * st['watchdog_tripped_fraction']:.1f} % of steps; "
                      f"late {st['late_steps']}, skipped {st['skipped_steps']} steps."]
    return "\n".join(lines) + "\n"


# -- the paper run: report.md ---------------------------------------------------------------------
# The paper's Table 4 (mean power [W] and energy [J] per axis and for both DOFs), by section.
PAPER_TABLE4 = {
    "5.2.1": {"label": "LQR, K_eq = 7 K0", "power": (0.96, 0.63, 1.59), "energy": (2.90, 1.90, 4.8)},
    "5.2.2": {"label": "LQR, clutches switched", "power": (0.82, 0.52, 1.34), "energy": (2.47, 1.55, 4.02)},
    "5.3.1": {"label": "CTC, K_eq = 7 K0", "power": (0.77, 0.96, 1.73), "energy": (2.32, 2.88, 5.2)},
    "5.3.2": {"label": "CTC, clutches switched", "power": (0.63, 0.80, 1.43), "energy": (1.88, 2.40, 4.28)},
}


def _g(x: Any, digits: int = 3) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def _power(summary: Mapping[str, Any]) -> tuple[list[float], list[float]]:
    p = summary.get("power", {})
    axes = ("motor", "load", "total")
    return ([p.get(a, {}).get("mean_power_W", math.nan) for a in axes],
            [p.get(a, {}).get("energy_J", math.nan) for a in axes])


def _track(summary: Mapping[str, Any], axis: str, key: str) -> float:
    return (summary.get("tracking", {}).get(axis) or {}).get(key, math.nan)


def table4(summaries: Mapping[str, Mapping[str, Any]], table: Mapping[str, Scenario], prefix: str) -> str:
    lines = [f"| scenario | section | mean power θm / θL / 2DOF [W] (ours) | paper [W] | energy θm / θL / 2DOF [J] (ours) | paper [J] |",
             "|---|---|---|---|---|---|"]
    for name, s in summaries.items():
        if not name.startswith(prefix):
            continue
        sec = table[name].section
        paper = PAPER_TABLE4.get(sec)
        power, energy = _power(s)
        lines.append(f"| {name} | {sec} | {' / '.join(_g(v) for v in power)} | "
                     f"{' / '.join(_g(v) for v in paper['power']) if paper else '–'} | "
                     f"{' / '.join(_g(v) for v in energy)} | {' / '.join(_g(v) for v in paper['energy']) if paper else '–'} |")
    return "\n".join(lines)


def tracking_table(summaries: Mapping[str, Mapping[str, Any]]) -> str:
    lines = ["| scenario | RMS θm [deg] | max θm [deg] | RMS θL [deg] | max θL [deg] | peak T_in [N·m] | peak T_ext [N·m] | saturated T_in [s] | switches |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, s in summaries.items():
        tq = s.get("torque", {})
        peak, sat = tq.get("applied_peak_Nm") or {}, tq.get("applied_saturated_s") or {}
        sw = ", ".join(f"{w['from']}→{w['to']} at {w['t_s']:.3f} s" for w in s.get("stiffness", {}).get("switches", []))
        lines.append(f"| {name} | {_g(_track(s, 'motor', 'rms_error_deg'))} | {_g(_track(s, 'motor', 'max_error_deg'))} | "
                     f"{_g(_track(s, 'load', 'rms_error_deg'))} | {_g(_track(s, 'load', 'max_error_deg'))} | "
                     f"{_g(peak.get('T_in'))} | {_g(peak.get('T_ext'))} | {_g(sat.get('T_in'))} | {sw or '–'} |")
    return "\n".join(lines)


def magnitude_gap(summaries: Mapping[str, Mapping[str, Any]], table: Mapping[str, Scenario], prefix: str) -> float:
    """Mean |log10(ours / paper)| of the 2DOF energies: how far a scenario set is from Table 4."""
    gaps = []
    for name, s in summaries.items():
        paper = PAPER_TABLE4.get(table[name].section)
        total = _power(s)[1][2]
        if name.startswith(prefix) and paper and total > 0:
            gaps.append(abs(math.log10(total / paper["energy"][2])))
    return sum(gaps) / len(gaps) if gaps else math.nan


def findings(summaries: Mapping[str, Mapping[str, Any]], table: Mapping[str, Scenario]) -> list[str]:
    """The paper's qualitative claims, checked on our runs; said as found, whichever way."""
    out = []
    for prefix in ("paper-", "deflection-"):
        for case in ("bits7", "switching"):
            lqr, ctc = summaries.get(f"{prefix}lqr-{case}"), summaries.get(f"{prefix}ctc-{case}")
            if not lqr or not ctc:
                continue
            rms = {k: max(_track(v, "motor", "rms_error_deg"), _track(v, "load", "rms_error_deg")) for k, v in
                   (("lqr", lqr), ("ctc", ctc))}
            energy = {k: _power(v)[1][2] for k, v in (("lqr", lqr), ("ctc", ctc))}
            closer = "CTC" if rms["ctc"] < rms["lqr"] else "LQR"
            cheaper = "LQR" if energy["lqr"] < energy["ctc"] else "CTC"
            out.append(f"- `{prefix}*-{case}`: {closer} tracks more closely (worst-axis RMS LQR {_g(rms['lqr'])}°, "
                       f"CTC {_g(rms['ctc'])}°); {cheaper} spends less energy (LQR {_g(energy['lqr'])} J, "
                       f"CTC {_g(energy['ctc'])} J). Paper: CTC closer, LQR cheaper — "
                       f"{'agrees' if closer == 'CTC' and cheaper == 'LQR' else 'differs'}.")
    return out


def write_report(run_dir: Path, results: Sequence[Any], summaries: Mapping[str, Mapping[str, Any]],
                 table: Mapping[str, Scenario], identified: Path, wall_time: float) -> Path:
    truth = load_actuator_params()
    agg = aggregate(results, "log_decrement")
    ident_rows = ["| parameter | truth | identified (mean) | spread (std) | relative error [%] |", "|---|---|---|---|---|"]
    for name, a in agg.items():
        t = getattr(truth, name)
        ident_rows.append(f"| {name} | {t:g} | {a.mean:.6g} | {a.std:.2g} | {100 * abs(a.mean - t) / t:.2g} |")
    paper_gap, deflection_gap = (magnitude_gap(summaries, table, p) for p in ("paper-", "deflection-"))
    closer = "deflection-*" if deflection_gap < paper_gap else "paper-*"
    figures = [f"![{n}]({n}/{f.name})" for n in summaries for f in sorted((run_dir / n).glob("*.png"))]
    text = [
        "# dvsa: reproduction of the paper's results", "",
        f"Run folder `{run_dir.name}`; wall time of `dvsa paper`: **{wall_time:.0f} s** (lockstep, this machine).",
        f"True parameters (config/dvsa.yaml): N = {truth.gear_ratio:g}, K0 = {truth.k0:g} N·m/rad, "
        f"I_m = {truth.motor_inertia:g}, I_L = {truth.load_inertia:g} kg·m², B_m = {truth.motor_damping:g}, "
        f"B_L = {truth.load_damping:g} N·m·s/rad, torque limit {truth.torque_limit:g} N·m.", "",
        "## Identification (paper Section 5.1, Tables 2 and 3)", "",
        identification_tables(results), "",
        f"Identified parameters (log decrement, averaged over the configurations), written to `{identified.name}` "
        "and loaded by the controllers below:", "", *ident_rows, "",
        "## Tracking (paper Sections 5.2 and 5.3)", "", tracking_table(summaries), "",
        "## Table 4: power and energy", "",
        "Mean power is the mean of |T·ω| per axis over the run; energy is its integral (as in Table 4).", "",
        "### paper-* (both joints on the same 0 → 10° cubic, as the paper's text reads)", "",
        table4(summaries, table, "paper-"), "",
        "### deflection-* (θm to 10°, θL to 5°: the springs carry the load)", "",
        table4(summaries, table, "deflection-"), "",
        f"Closer to Table 4's magnitudes: **{closer}** (mean |log10(ours/paper)| of the 2DOF energy: "
        f"paper-* {_g(paper_gap)}, deflection-* {_g(deflection_gap)}).", "",
        "## The paper's qualitative findings, checked", "", *findings(summaries, table), "",
        "## What differs from the paper, and why", "",
        "- The paper prints no parameter values; ours are assumed (DESIGN.md), so absolute numbers cannot match.",
        "- With both joints on the same cubic the springs hardly deflect: the torques only accelerate two small "
        "inertias and overcome damping, so powers and energies come out orders of magnitude below Table 4. "
        "Table 4's magnitudes (~1 W at ~0.06 rad/s, i.e. 10–16 N·m) need deflected springs, which is what "
        "the deflection-* set does.",
        "- Our identification is noise-free and refines peaks to sub-sample accuracy, so its errors are far "
        "below the paper's (up to 0.56 %); the paper's Tables 2–3 also label a row with bits 000, which has "
        "no spring and therefore no ringdown.",
        "- The LQR here is a discrete design (dlqr at the 1 kHz step the plant holds each command for).",
        "- Energy: with loaded springs the energy is almost all the work of deflecting them, which any controller "
        "that tracks the same reference must do, so LQR and CTC come out within a few percent of each other; "
        "without load the exact-model CTC needs only the feedforward torque while the LQR servo, which has no "
        "feedforward, spends extra torque correcting its lag. The paper's \"LQR spends less\" depends on its "
        "unpublished Q, R, kp, kd; with our tuning (high Q, as the paper says) it does not hold.", "",
        "## Figures (like the paper's Figures 4–11)", "", *figures, "",
    ]
    path = run_dir / "report.md"
    path.write_text("\n".join(text))
    return path
