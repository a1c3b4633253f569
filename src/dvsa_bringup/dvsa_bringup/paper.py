"""``dvsa paper``: identification, the control scenarios, figures and ``report.md`` in one run."""
from __future__ import annotations

import argparse
import json
import time
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from . import runner, scenarios
from .analysis import analyze
from .report import write_report
from .runs import new_run_dir


def run_paper(args: argparse.Namespace) -> int:
    started = time.monotonic()
    console = Console(stderr=True)
    table, paper_list = scenarios.load_file(args.scenarios)
    names = args.only if args.only else paper_list
    # --only may name derived scenarios too (paper-<kind>-bits7 for any registered kind: scenarios.lookup).
    table = {**table, **{n: scenarios.lookup(table, n) for n in names}}
    run_dir = new_run_dir(args.runs, "paper")
    console.print(f"[bold]dvsa paper[/] -> {run_dir}")
    # 2 s of ringdown still gives 11-63 cycles per configuration (bits 1 load side is the fewest).
    record = float(args.record_duration or 2.0)
    ident_params: dict[str, Any] = {"record_duration": record}
    if args.bits:
        ident_params["bits_levels"] = list(args.bits)
    expected = 2 * len(args.bits or range(1, 8))
    # Progress weights in seconds of graph time; lockstep runs them at a roughly constant rate.
    weights = {"identification": expected * record, **{n: table[n].duration for n in names}}
    summaries: dict[str, dict[str, Any]] = {}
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

        identified = run_dir / "identified_params.yaml"
        _, results = runner.run_identification(run_dir / "identification", identified, ident_params,
                                               stage("identification"), expected)
        done += weights["identification"]
        for name in names:
            scen = table[name]
            result = runner.run_scenario(scen, run_dir / name, [identified], progress=stage(name))
            summaries[name] = analyze(result.bag, run_dir / name)
            done += weights[name]
            progress.update(overall, completed=done)
    wall = time.monotonic() - started
    report = write_report(run_dir, results, summaries, table, identified, wall)
    (run_dir / "summary.json").write_text(json.dumps({"wall_time_s": wall, "scenarios": summaries}, indent=1))
    console.print(f"[bold green]done[/] in {wall:.0f} s: {report}")
    return 0
