"""``dvsa paper``: identification, the control scenarios, figures and ``report.md`` in one run."""
from __future__ import annotations

import argparse
import contextlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dvsa_common.config import config_dir

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from . import runner, scenarios
from .analysis import analyze
from .report import write_report
from .runs import new_run_dir


@dataclass
class Pass:
    """One pass of the paper job on one plant: identification results, scenario summaries, the file."""

    label: str
    results: list[Any] = field(default_factory=list)
    summaries: dict[str, dict[str, Any]] = field(default_factory=dict)
    identified: Path | None = None
    method: str = "log_decrement"


def run_paper(args: argparse.Namespace) -> int:
    """The ideal pass; with ``--profile NAME`` also a pass on that plant (its own folder), reported beside it.

    Both passes run because the report's point with a profile is the degradation, ideal vs profile,
    per table row; the ideal pass is today's ``dvsa paper`` unchanged.
    """
    started = time.monotonic()
    console = Console(stderr=True)
    table, paper_list = scenarios.load_file(args.scenarios)
    names = args.only if args.only else paper_list
    # --only may name derived scenarios too (paper-<kind>-bits7 for any registered kind: scenarios.lookup).
    table = {**table, **{n: scenarios.lookup(table, n) for n in names}}
    profile = getattr(args, "profile", None)
    fresh = bool(getattr(args, "fresh_graphs", False))
    # Every run is lockstep: composed, the recorder too. (A session always composes every node.)
    compose = runner.composed_nodes("all" if getattr(args, "compose", None) else None)
    run_dir = new_run_dir(args.runs, "paper" if profile is None else f"paper-{profile}")
    console.print(f"[bold]dvsa paper[/] -> {run_dir}" + (f" (ideal, then profile {profile})" if profile else ""))
    # 2 s of ringdown still gives 11-63 cycles per configuration (bits 1 load side is the fewest).
    record = float(args.record_duration or 2.0)
    ident_params: dict[str, Any] = {"record_duration": record}
    if args.bits:
        ident_params["bits_levels"] = list(args.bits)
    expected = 2 * len(args.bits or range(1, 8))
    passes = [("ideal", run_dir, [], "log_decrement")]
    if profile is not None:
        # On a non-ideal plant the controllers get what hardware would: the friction-aware estimates.
        passes.append((profile, run_dir / profile, [config_dir() / "profiles" / f"{profile}.yaml"], "coulomb_fit"))
    # Progress weights in seconds of graph time; lockstep runs them at a roughly constant rate.
    weights: dict[str, float] = {}
    for label, *_ in passes:
        weights[f"{label}/identification"] = expected * record
        weights.update({f"{label}/{n}": table[n].duration for n in names})
    done_passes: list[Pass] = []
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=console, transient=False) as progress:
        overall = progress.add_task("paper", total=sum(weights.values()))
        done = 0.0

        def stage(name: str) -> Any:
            task = progress.add_task(f"  {name}", total=1.0)

            def update(fraction: float) -> None:
                progress.update(task, completed=fraction)
                progress.update(overall, completed=done + fraction * weights[name])
            return update

        with contextlib.ExitStack() as stack:
            # One graph for every run (nodes loaded per run), unless --fresh-graphs asks for the old way.
            session = None if fresh else stack.enter_context(runner.Session(run_dir / "logs"))
            for label, folder, files, method in passes:
                one = Pass(label, method=method, identified=folder / "identified_params.yaml")
                _, one.results = runner.run_identification(folder / "identification", one.identified,
                                                           {**ident_params, "method": method},
                                                           stage(f"{label}/identification"), expected,
                                                           params_files=files, compose=compose, session=session)
                done += weights[f"{label}/identification"]
                for name in names:
                    result = runner.run_scenario(table[name], folder / name, [*files, one.identified],
                                                 progress=stage(f"{label}/{name}"), compose=compose,
                                                 session=session)
                    one.summaries[name] = analyze(result.bag, folder / name)
                    done += weights[f"{label}/{name}"]
                    progress.update(overall, completed=done)
                done_passes.append(one)
    wall = time.monotonic() - started
    ideal = done_passes[0]
    report = write_report(run_dir, ideal.results, ideal.summaries, table, ideal.identified, wall,
                          profile=done_passes[1] if len(done_passes) > 1 else None)
    out = {"wall_time_s": wall, "scenarios": ideal.summaries}
    if len(done_passes) > 1:
        out[done_passes[1].label] = done_passes[1].summaries
    (run_dir / "summary.json").write_text(json.dumps(out, indent=1))
    console.print(f"[bold green]done[/] in {wall:.0f} s: {report}")
    return 0
