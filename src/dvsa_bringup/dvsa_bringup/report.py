"""Markdown of runs: ``metrics.md`` of one run (:func:`to_markdown`) and ``report.md`` of a paper run.

:func:`to_markdown` formats :func:`dvsa_bringup.summary.summarize`'s dict (a per-axis table like the
paper's Table 4, timing, events); :func:`write_report` puts Tables 2-4 beside the paper's, the
tracking table, the figures and what differs from the paper. Formatting only: no metric is computed here.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from dvsa_control import registry
from dvsa_ident.experiment import aggregate
from dvsa_ident.report import identification_tables, profile_table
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


def _work(summary: Mapping[str, Any]) -> list[float]:
    p = summary.get("power", {})
    return [(p.get(a) or {}).get("signed_work_J", math.nan) for a in ("motor", "load", "total")]


def _released(summary: Mapping[str, Any]) -> float:
    return sum(r["released_J"] for r in (summary.get("stiffness") or {}).get("released", []))


def _track(summary: Mapping[str, Any], axis: str, key: str) -> float:
    return (summary.get("tracking", {}).get(axis) or {}).get(key, math.nan)


def table4(summaries: Mapping[str, Mapping[str, Any]], table: Mapping[str, Scenario], prefix: str,
           profile: Mapping[str, Mapping[str, Any]] | None = None, label: str = "") -> str:
    """Table 4 of a scenario set: ours (and the profile's rows, tagged) beside the paper's."""
    lines = ["| scenario | section | mean power θm / θL / 2DOF [W] | paper [W] | energy θm / θL / 2DOF [J] | paper [J] "
             "| signed work θm / θL / 2DOF [J] | released at switches [J] |",
             "|---|---|---|---|---|---|---|---|"]
    rows = [("", summaries)] + ([(f"{label}: ", profile)] if profile else [])
    for name in summaries:
        if not name.startswith(prefix):
            continue
        for tag, runs in rows:
            s = runs.get(name)
            if s is None:
                continue
            sec = table[name].section
            paper = PAPER_TABLE4.get(sec) if not tag else None
            power, energy = _power(s)
            lines.append(f"| {tag}{name} | {sec} | {' / '.join(_g(v) for v in power)} | "
                         f"{' / '.join(_g(v) for v in paper['power']) if paper else '–'} | "
                         f"{' / '.join(_g(v) for v in energy)} | "
                         f"{' / '.join(_g(v) for v in paper['energy']) if paper else '–'} | "
                         f"{' / '.join(_g(v) for v in _work(s))} | {_g(_released(s))} |")
    return "\n".join(lines)


def tracking_table(summaries: Mapping[str, Mapping[str, Any]], profile: Mapping[str, Mapping[str, Any]] | None = None,
                   label: str = "", only: str = "") -> str:
    lines = ["| scenario | RMS θm [deg] | max θm [deg] | RMS θL [deg] | max θL [deg] | peak T_in [N·m] | peak T_ext [N·m] | saturated T_in [s] | switches |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name in summaries:
        if not name.startswith(only):
            continue
        for tag, runs in [("", summaries)] + ([(f"{label}: ", profile)] if profile else []):
            s = runs.get(name)
            if s is None:
                continue
            tq = s.get("torque", {})
            peak, sat = tq.get("applied_peak_Nm") or {}, tq.get("applied_saturated_s") or {}
            sw = ", ".join(f"{w['from']}→{w['to']} at {w['t_s']:.3f} s" for w in s.get("stiffness", {}).get("switches", []))
            lines.append(f"| {tag}{name} | {_g(_track(s, 'motor', 'rms_error_deg'))} | {_g(_track(s, 'motor', 'max_error_deg'))} | "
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


def _worst_rms(s: Mapping[str, Any]) -> float:
    return max(_track(s, "motor", "rms_error_deg"), _track(s, "load", "rms_error_deg"))


def findings(summaries: Mapping[str, Mapping[str, Any]], table: Mapping[str, Scenario]) -> list[str]:
    """The paper's qualitative claims, checked on every registered controller that ran; said as found."""
    out = []
    for prefix in ("paper-", "deflection-", "saturation-"):
        for case in ("bits7", "switching"):
            ran = {k: summaries[f"{prefix}{k}-{case}"] for k in registry.names() if f"{prefix}{k}-{case}" in summaries}
            if len(ran) < 2:
                continue
            rms = {k: _worst_rms(v) for k, v in ran.items()}
            energy = {k: _power(v)[1][2] for k, v in ran.items()}
            closest, cheapest = min(rms, key=rms.get), min(energy, key=energy.get)
            each = "; ".join(f"{k.upper()} {_g(rms[k])}°, {_g(energy[k])} J" for k in ran)
            line = (f"- `{prefix}*-{case}` (worst-axis RMS, energy: {each}): {closest.upper()} tracks most closely, "
                    f"{cheapest.upper()} spends least.")
            if "lqr" in ran and "ctc" in ran and prefix != "saturation-":
                agrees = rms["ctc"] < rms["lqr"] and energy["lqr"] < energy["ctc"]
                line += f" Paper (LQR vs CTC): CTC closer, LQR cheaper — {'agrees' if agrees else 'differs'}."
            out.append(line)
    return out


def lqr_energy(summaries: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Why the LQR spends more than CTC on the unloaded move: signed work per axis, measured."""
    lqr, ctc = summaries.get("paper-lqr-bits7"), summaries.get("paper-ctc-bits7")
    if not lqr or not ctc:
        return []
    el, ec, wl, wc = _power(lqr)[1], _power(ctc)[1], _work(lqr), _work(ctc)
    lag = {a: _track(lqr, a, "max_error_deg") for a in ("motor", "load")}
    return [
        f"- Energy of `paper-lqr-bits7` vs `paper-ctc-bits7`: ∫|T·ω| {_g(el[2])} J vs {_g(ec[2])} J, but the net "
        f"signed work ∫T·ω is {_g(wl[2])} J vs {_g(wc[2])} J (θm {_g(wl[0])} / θL {_g(wl[1])} J for LQR, "
        f"{_g(wc[0])} / {_g(wc[1])} J for CTC). The servo's motor and load lag by different amounts (max "
        f"{_g(lag['motor'])}° vs {_g(lag['load'])}°), so the spring stays deflected and the two inputs fight "
        "through it: one drives, the other brakes (negative work), and |T·ω| counts both. For this fully "
        "actuated linear plant any exact tracker does the net work CTC does, so \"LQR is cheaper\" can only be "
        "an accuracy-for-energy trade.",
        "- Option: penalise the spring deflection (θm − θL)² in Q. `Q` accepts 36 row-major entries, so add "
        "w·[1, 0, −1, 0, 0, 0]ᵀ[1, 0, −1, 0, 0, 0] to the diagonal default (e.g. "
        "`dvsa scenario paper-lqr-bits7` with `-p Q:=[...]` in a parameter file); the issue's check measured the "
        "LQR's energy falling from 10.4 mJ to ~2.5 mJ at the same error with such a term (not rerun by `dvsa paper`).",
    ]


def _ident_rows(results: Sequence[Any], method: str, truth: Any) -> list[str]:
    rows = ["| parameter | truth | identified (mean) | spread (std) | relative error [%] |", "|---|---|---|---|---|"]
    for name, a in aggregate(results, method).items():
        t = getattr(truth, name)
        rows.append(f"| {name} | {t:g} | {a.mean:.6g} | {a.std:.2g} | {100 * abs(a.mean - t) / t:.2g} |")
    return rows


def write_report(run_dir: Path, results: Sequence[Any], summaries: Mapping[str, Mapping[str, Any]],
                 table: Mapping[str, Scenario], identified: Path, wall_time: float, profile: Any = None) -> Path:
    """report.md of a paper run; ``profile`` (a paper.Pass) adds its rows beside the ideal ones."""
    truth = load_actuator_params()
    ident_rows = _ident_rows(results, "log_decrement", truth)
    paper_gap, deflection_gap = (magnitude_gap(summaries, table, p) for p in ("paper-", "deflection-"))
    closer = "deflection-*" if deflection_gap < paper_gap else "paper-*"
    figures = [f"![{n}]({n}/{f.name})" for n in summaries for f in sorted((run_dir / n).glob("*.png"))]
    label = profile.label if profile is not None else ""
    other = profile.summaries if profile is not None else None
    window = next((s["power"].get("window_s") for s in summaries.values() if s.get("power", {}).get("window_s")), None)
    ran = [k for k in registry.names() if any(n.split("-")[1:2] == [k] for n in summaries)]
    text = [
        "# dvsa: reproduction of the paper's results", "",
        f"Run folder `{run_dir.name}`; wall time of `dvsa paper`: **{wall_time:.0f} s** (lockstep, this machine"
        + (f"; the ideal pass and the `{label}` profile's" if profile is not None else "") + ").",
        f"Controllers compared (registry): {', '.join(ran) or 'none'}.",
        f"True parameters (config/dvsa.yaml): N = {truth.gear_ratio:g}, K0 = {truth.k0:g} N·m/rad, "
        f"I_m = {truth.motor_inertia:g}, I_L = {truth.load_inertia:g} kg·m², B_m = {truth.motor_damping:g}, "
        f"B_L = {truth.load_damping:g} N·m·s/rad, torque limit {truth.torque_limit:g} N·m.", "",
        "## Identification (paper Section 5.1, Tables 2 and 3)", "",
        identification_tables(results), "",
    ]
    if profile is not None:
        text += [f"### Tables 2 and 3: ideal plant, `{label}` profile and the paper", "",
                 f"The `{label}` plant (config/profiles/{label}.yaml) has Coulomb friction, lossy gears and a "
                 "quantised, noisy encoder: the log decrement reads the friction as damping; "
                 f"`{profile.method}` identifies F_c too (F_c error against the profile's value).", ""]
        for side, no in (("motor", 2), ("load", 3)):
            text += [f"Table {no}:", "", profile_table(results, profile.results, side, label, profile.method), ""]
    text += [
        f"Identified parameters (log decrement, averaged over the configurations), written to `{identified.name}` "
        "and loaded by the controllers below:", "", *ident_rows, "",
    ]
    if profile is not None:
        text += [f"`{label}` profile: `{profile.method}` estimates, written to `{label}/{profile.identified.name}` "
                 "and loaded by its controllers (as on hardware):", "",
                 *_ident_rows(profile.results, profile.method, truth), ""]
    text += [
        "## Tracking (paper Sections 5.2 and 5.3)", "",
        (f"Rows tagged `{label}:` ran on the `{label}` plant with its identified parameters loaded." if profile is not None
         else ""), "",
        tracking_table(summaries, other, label), "",
        "### At the torque limit (saturation-*: CTC's demand exceeds 35 N·m)", "",
        tracking_table(summaries, other, label, only="saturation-"), "",
        "## Table 4: power and energy", "",
        "Energy is ∫|T·ω| dt per axis over the recorded run (as in Table 4); mean power is that energy over the "
        f"trajectory's duration ({_g(window)} s: the reference's move, Table 4's window, not the recorded run with its "
        "hold). Signed work is ∫T·ω dt (negative: the input brakes). *Released at switches* is the energy the "
        "disengaging springs held at the switch, ½·N·k_n·(θm − θL − φ_n)², which leaves the model there "
        "(a real clutch would dissipate or return it).", "",
        "### paper-* (both joints on the same 0 → 10° cubic, as the paper's text reads)", "",
        table4(summaries, table, "paper-", other, label), "",
        "### deflection-* (θm to 10°, θL to 5°: the springs carry the load)", "",
        table4(summaries, table, "deflection-", other, label), "",
        f"Closer to Table 4's magnitudes: **{closer}** (mean |log10(ours/paper)| of the 2DOF energy: "
        f"paper-* {_g(paper_gap)}, deflection-* {_g(deflection_gap)}).", "",
        "## The paper's qualitative findings, checked", "", *findings(summaries, table), "",
        *([f"On the `{label}` plant:", "", *findings(other, table), ""] if other else []),
        "## What differs from the paper, and why", "",
        "- The paper prints no parameter values; ours are assumed (DESIGN.md), so absolute numbers cannot match.",
        "- With both joints on the same cubic the springs hardly deflect: the torques only accelerate two small "
        "inertias and overcome damping, so powers and energies come out orders of magnitude below Table 4. "
        "Table 4's magnitudes (~1 W at ~0.06 rad/s, i.e. 10–16 N·m) need deflected springs, which is what "
        "the deflection-* set does.",
        "- Our ideal identification is noise-free and refines peaks to sub-sample accuracy, so its errors are far "
        "below the paper's (up to 0.56 %); the paper's Tables 2–3 also label a row with bits 000, which has "
        "no spring and therefore no ringdown.",
        "- The LQR here is a discrete design (dlqr at the 1 kHz step the plant holds each command for).",
        "- Energy with loaded springs (deflection-*) is almost all the work of deflecting them, which any "
        "controller tracking the same reference must do, so the controllers come out close. Without load:",
        *lqr_energy(summaries),
        "- The paper's \"LQR spends less\" depends on its unpublished Q, R, kp, kd; with our tuning (high Q, as "
        "the paper says) it does not hold.", "",
        "## Figures (like the paper's Figures 4–11)", "", *figures, "",
    ]
    path = run_dir / "report.md"
    path.write_text("\n".join(text))
    return path
