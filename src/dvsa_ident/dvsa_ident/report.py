"""Markdown tables of identification results laid out like the paper's Tables 2 and 3 (pure).

Each table has one row per stiffness level: No., the three stiffness bits (2^2 2^1 2^0), the
relative errors of the identified inertia and damping in percent, and the paper's values for
the row with the same No. beside ours. Results are Outcome objects, dicts or
IdentificationResult-like objects (fields ``side``, ``bits``, ``method``, ``initial_condition``,
``cycles``, ``inertia_error``, ``damping_error`` (signed fractions), ``success``, ``message``).
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Mapping, Sequence

from dvsa_sim.model import bits_label

from .experiment import METHODS, SIDES, SYMBOLS

# The paper's own numbers (Tables 2 and 3, relative errors in %), to compare against: these are
# data from the publication, not results of this project. Rows: (No., bits as printed, I %, B %).
PAPER_TABLES: dict[str, tuple[tuple[int, int, float, float], ...]] = {
    "motor": (  # Table 2: first test, theta_L clamped, I_m and B_m
        (1, 0b000, 0.3938, 0.1075), (2, 0b001, 0.3584, 0.1160), (3, 0b010, 0.1986, 0.0445),
        (4, 0b011, 0.1562, 0.0451), (5, 0b100, 0.2444, 0.1348), (6, 0b101, 0.0278, 0.0235),
        (7, 0b110, 0.0111, 0.0035),
    ),
    "load": (  # Table 3: second test, theta_m clamped, I_L and B_L
        (1, 0b000, 0.0098, 0.0853), (2, 0b001, 0.5582, 0.2997), (3, 0b010, 0.1269, 0.1097),
        (4, 0b011, 0.2821, 0.1274), (5, 0b100, 0.4679, 0.2155), (6, 0b101, 0.3062, 0.1494),
        (7, 0b110, 0.2116, 0.1056),
    ),
}
PAPER_TABLE_NUMBER = {"motor": 2, "load": 3}
TEST_NAME = {"motor": "first test: theta_L clamped, theta_m free",
             "load": "second test: theta_m clamped, theta_L free"}
ALIGNMENT_NOTE = (
    "Note: the paper's Tables 2-3 label rows 1-7 with bits 000...110 - a row for bits 000, which "
    "engages no spring and has no ringdown to identify, and none for 111. We align rows by No. "
    "(our No. n is bits n) and show our bits explicitly; the paper's label for the row is in "
    "the 'paper bits' column.")
FIELDS = ("side", "bits", "method", "initial_condition", "cycles", "inertia_error", "damping_error",
          "success", "message")


def as_record(result: Any) -> dict[str, Any]:
    """A result (Outcome, dict or message-like object) as a plain dict of FIELDS."""
    if hasattr(result, "as_dict"):
        result = result.as_dict()
    if isinstance(result, Mapping):
        return {k: result.get(k) for k in FIELDS}
    return {k: getattr(result, k, None) for k in FIELDS}


def percent(value: float | None) -> str:
    """|value| in percent as the paper prints it (4 decimals), tiny values in scientific form."""
    if value is None or not math.isfinite(value):
        return "n/a"
    v = abs(value) * 100.0
    return f"{v:.4f}" if v >= 1e-3 or v == 0 else f"{v:.1e}"


def _worst(values: Iterable[float]) -> float:
    vals = [abs(v) for v in values if v is not None and math.isfinite(v)]
    return max(vals) if vals else math.nan


def side_table(results: Iterable[Any], side: str, method: str) -> str:
    """One Markdown table like the paper's Table 2 (``side="motor"``) or 3 (``"load"``).

    Rows 1..7 are bits 1..7; several results for one row (initial conditions, noise seeds) show
    the worst error, the initial conditions used and the range of cycles.
    Failed experiments and bits 0 are listed under the table with their messages.
    """
    if side not in SIDES:
        raise ValueError(f"unknown side {side!r}: expected one of {', '.join(SIDES)}")
    records = [r for r in map(as_record, results) if r["side"] == side and r["method"] == method]
    sym_i, sym_b = SYMBOLS[side]
    lines = [
        f"| No. | 2^2 (4K0) | 2^1 (2K0) | 2^0 (K0) | {sym_i} est. (%) | {sym_b} est. (%) | IC (rad) "
        f"| cycles | paper bits | paper {sym_i} (%) | paper {sym_b} (%) |",
        "|---:|:---:|:---:|:---:|---:|---:|---:|---:|:---:|---:|---:|",
    ]
    notes = []
    for no, paper_bits, paper_i, paper_b in PAPER_TABLES[side]:
        bits = no
        rows = [r for r in records if r["bits"] == bits]
        ok = [r for r in rows if r["success"]]
        b2, b1, b0 = bits_label(bits)
        if ok:
            err_i = percent(_worst(r["inertia_error"] for r in ok))
            err_b = percent(_worst(r["damping_error"] for r in ok))
            ics = ", ".join(f"{v:g}" for v in sorted({r["initial_condition"] for r in ok}))
            low, high = min(r["cycles"] for r in ok), max(r["cycles"] for r in ok)
            cycles = f"{low}" if low == high else f"{low}-{high}"
        else:
            err_i = err_b = "failed" if rows else "not run"
            ics = ", ".join(f"{v:g}" for v in sorted({r["initial_condition"] for r in rows})) or "-"
            cycles = "-"
        lines.append(f"| {no} | {b2} | {b1} | {b0} | {err_i} | {err_b} | {ics} | {cycles} | "
                     f"{bits_label(paper_bits)} | {paper_i:.4f} | {paper_b:.4f} |")
        notes += [f"- bits {bits_label(bits)}: {r['message']}" for r in rows if not r["success"]]
    others = [r for r in records if r["bits"] not in range(1, 8)]
    notes += [f"- bits {bits_label(r['bits'])}: {r['message']}" for r in others]
    if notes:
        lines += ["", "Not identified:", *notes]
    return "\n".join(lines)


def identification_tables(results: Sequence[Any], methods: Sequence[str] = METHODS,
                          conditions: str = "", heading_level: int = 3) -> str:
    """The paper's Tables 2 and 3 for each estimator, ours beside the paper's, in Markdown."""
    results = list(results)
    hashes = "#" * heading_level
    parts = []
    if conditions:
        parts.append(conditions)
    parts.append(ALIGNMENT_NOTE)
    for method in methods:
        for side in SIDES:
            sym_i, sym_b = SYMBOLS[side]
            parts.append(f"{hashes} Table {PAPER_TABLE_NUMBER[side]} ({TEST_NAME[side]}): relative errors "
                         f"of {sym_i} and {sym_b}, {method}")
            parts.append(side_table(results, side, method))
    return "\n\n".join(parts) + "\n"


def worst_errors(results: Iterable[Any]) -> dict[tuple[str, str], tuple[float, float, int, int]]:
    """(method, side) -> (worst |I error|, worst |B error| as fractions, successes, experiments)."""
    records = list(map(as_record, results))
    out = {}
    for method in METHODS:
        for side in SIDES:
            rows = [r for r in records if r["method"] == method and r["side"] == side]
            if not rows:
                continue
            ok = [r for r in rows if r["success"]]
            out[(method, side)] = (_worst(r["inertia_error"] for r in ok),
                                   _worst(r["damping_error"] for r in ok), len(ok), len(rows))
    return out


def error_growth_table(settings: Mapping[str, Iterable[Any]]) -> str:
    """Worst |error| per estimator and side under each measurement setting, side by side.

    ``settings`` maps a label (e.g. ``"noise-free"``, ``"4096 counts + 1e-4 rad"``) to its
    results; the last column is the ratio of the last setting's worst error to the first's.
    """
    labels = list(settings)
    worst = {label: worst_errors(res) for label, res in settings.items()}
    head = "| estimator | side | quantity | " + " | ".join(f"{label} (%)" for label in labels)
    ratio = len(labels) > 1
    lines = [head + (" | growth |" if ratio else " |"),
             "|---|---|---|" + "---:|" * (len(labels) + ratio)]
    for method in METHODS:
        for side in SIDES:
            for q, sym in enumerate(SYMBOLS[side]):
                vals = [worst[label].get((method, side), (math.nan,) * 4)[q] for label in labels]
                if all(math.isnan(v) for v in vals):
                    continue
                row = f"| {method} | {side} | {sym} | " + " | ".join(percent(v) for v in vals)
                if ratio:
                    a, b = vals[0], vals[-1]
                    row += f" | x{b / a:.3g}" if a and math.isfinite(a) and math.isfinite(b) else " | n/a"
                lines.append(row + " |")
    return "\n".join(lines)


def _row_errors(records: list[dict[str, Any]], side: str, method: str, bits: int, key: str) -> str:
    ok = [r for r in records if r["side"] == side and r["method"] == method and r["bits"] == bits and r["success"]]
    if not ok:
        return "failed" if any(r["side"] == side and r["method"] == method and r["bits"] == bits
                               for r in records) else "–"
    return percent(_worst(r.get(key) for r in ok))


def profile_table(ideal: Iterable[Any], profiled: Iterable[Any], side: str, label: str,
                  method: str = "coulomb_fit") -> str:
    """Table 2 (``motor``) or 3 (``load``) with the ideal plant's, the profile's and the paper's errors.

    Columns per row (bits 1..7): ideal log decrement I, B; the profile's log decrement I, B (its
    bias under friction and gear loss); the profile's ``method`` I, B and F_c; the paper's I, B.
    """
    keep = (*FIELDS, "coulomb_friction_error")

    def rec(r: Any) -> dict[str, Any]:
        d = r.as_dict() if hasattr(r, "as_dict") else r
        if isinstance(d, Mapping):
            return {k: d.get(k, math.nan) for k in keep}
        return {k: getattr(d, k, math.nan) for k in keep}

    a, b = [rec(r) for r in ideal], [rec(r) for r in profiled]
    sym_i, sym_b = SYMBOLS[side]
    lines = [f"| No. | bits | ideal log dec. {sym_i} / {sym_b} (%) | {label} log dec. {sym_i} / {sym_b} (%) | "
             f"{label} {method} {sym_i} / {sym_b} / F_c (%) | paper {sym_i} / {sym_b} (%) |",
             "|---:|:---:|---:|---:|---:|---:|"]
    for no, _paper_bits, paper_i, paper_b in PAPER_TABLES[side]:
        e = lambda recs, m, k: _row_errors(recs, side, m, no, k)  # noqa: E731
        lines.append(f"| {no} | {bits_label(no)} | {e(a, 'log_decrement', 'inertia_error')} / "
                     f"{e(a, 'log_decrement', 'damping_error')} | {e(b, 'log_decrement', 'inertia_error')} / "
                     f"{e(b, 'log_decrement', 'damping_error')} | {e(b, method, 'inertia_error')} / "
                     f"{e(b, method, 'damping_error')} / {e(b, method, 'coulomb_friction_error')} | "
                     f"{paper_i:.4f} / {paper_b:.4f} |")
    return "\n".join(lines)
