"""report.md of a study: one paragraph per controller on how wrong each parameter may be."""
from __future__ import annotations

import math
from pathlib import Path

from . import summary as summ
from .spec import MODEL_PARAMETERS, Study


def _range(name: str, t: dict) -> str:
    if math.isnan(t["low"]):
        return f"{name}: fails even near its exact value"
    if name in MODEL_PARAMETERS:
        lo, hi = 100 * (t["low"] - 1), 100 * (t["high"] - 1)
        text = f"{name} from {lo:+.0f} % to {hi:+.0f} %"
    else:
        text = f"{name} up to {t['high']:.3g}"
    return text + (" (the whole sampled range)" if t["whole_range"] else "")


def paragraph(name: str, entry: dict, sobol: dict | None, bound_deg: float) -> str:
    text = (f"**{name}** ({entry['kind']}) tracks within {bound_deg:g} deg in {100 * entry['success_rate']:.1f} % "
            f"of {entry['runs']} runs ({100 * entry['stable_rate']:.1f} % stable). ")
    if entry.get("alone"):
        text += ("Alone (every other input exact), tracking holds for "
                 + "; ".join(_range(p, t) for p, t in entry["alone"].items()) + ". ")
    if entry["tolerated"]:
        text += ("With the other inputs as sampled, success stays >= 95 % for "
                 + "; ".join(_range(p, t) for p, t in entry["tolerated"].items()) + ". ")
    if sobol and "constant" not in sobol.get("max_error", {"constant": 0}):
        idx = sobol["max_error"]
        top = sorted(idx, key=lambda p: -idx[p]["ST"])
        text += ("The max error depends most on " + ", ".join(
            f"{p} (S_T {idx[p]['ST']:.2f} +- {idx[p]['ST_conf']:.2f}, S_1 {idx[p]['S1']:.2f})" for p in top[:3]) + ".")
    q = entry["quantiles"].get("max_error", {})
    if q:
        text += (f" Median max error {math.degrees(q['q50']):.3g} deg, 95th percentile "
                 f"{math.degrees(q['q95']):.3g} deg.")
    return text


def write(study: Study, summary: dict, figures: list[Path], out: Path) -> Path:
    lines = [f"# Study {study.name}", "", study.description, "",
             f"Scenario **{study.scenario.name}** ({study.scenario.duration:g} s, bits {study.scenario.bits}"
             + (f", switches {list(study.scenario.schedule)}" if study.scenario.schedule else "") + f"); design "
             f"**{study.design}** with {summary['runs_per_controller']} runs per controller; inputs: "
             + ", ".join(f"{n} {d.kind}({d.a:g}{', ' + format(d.b, 'g') if d.kind != 'fixed' else ''})"
                         for n, d in study.parameters.items()) + ".", "",
             "Model parameters are ratios *controller's value / true value*. Criteria:", "", summ.CRITERIA, "",
             "## How far the model may be wrong", ""]
    bound = math.degrees(study.max_error)
    for name, entry in summary["controllers"].items():
        lines += [paragraph(name, entry, summary.get("sobol", {}).get(name), bound), ""]
    lines += ["## Metrics (5 / 50 / 95 % quantiles)", "", "| controller | metric | q05 | q50 | q95 |", "|---|---|---|---|---|"]
    for name, entry in summary["controllers"].items():
        for m, q in entry["quantiles"].items():
            if q:
                scale, unit = (math.degrees(1), " deg") if "error" in m else (1.0, "")
                lines.append(f"| {name} | {m}{unit} | {scale * q['q05']:.4g} | {scale * q['q50']:.4g} | "
                             f"{scale * q['q95']:.4g} |")
    if "verify" in summary:
        lines += verify_section(summary["verify"])
    lines += [""] + [f"![{f.stem}]({f.name})" for f in figures] + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def verify_section(v: dict) -> list[str]:
    """The ``--verify`` replays on the ROS graph: one row per run, the verdict first."""
    lines = ["", "## The ROS graph replays the runs (--verify)", "",
             f"{v['replayed']} runs replayed in lockstep on the graph (plant with the sample's truth and sensors, "
             f"controller with its mismatched model): largest difference of the joint_states angles from the "
             f"study's runs **{v['max_angle_diff_rad']:.3g} rad** (target <= {v['target_rad']:g} rad): "
             f"{'agrees' if v['ok'] else 'DOES NOT AGREE'}." + (f" {v['note']}." if "note" in v else ""), "",
             "| controller | sample | path | stamps | max angle diff [rad] | max velocity diff [rad/s] | |",
             "|---|---|---|---|---|---|---|"]
    for r in v["runs"]:
        lines.append(f"| {r['controller']} | {r['sample']} | {r['path']} | {r['stamps']}"
                     + (f" ({r['missing_stamps']} missing)" if r["missing_stamps"] else "")
                     + f" | {r['max_angle_diff_rad']:.3g} | {r['max_velocity_diff_rad_s']:.3g} | "
                     f"{'ok' if r['ok'] else 'FAILS'} |")
    return lines
