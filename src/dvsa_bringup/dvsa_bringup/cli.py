"""``dvsa``: bring the graph up, run a scenario, reproduce the paper, analyze a bag, drive a running graph."""
from __future__ import annotations

import argparse
import contextlib
import sys
import threading
from pathlib import Path
from typing import Sequence

from dvsa_common import names
from dvsa_common.config import config_dir
from dvsa_common.rosutil import keep_dds_local
from dvsa_control import registry

from . import runner, scenarios, shell
from .analysis import add_window_options, analyze, trust_line, window_options
from .errors import BagError, RunFolderError
from .graph import NodeDied, NodeLost, NodeStartError
from .paper import run_paper
from .report import to_markdown
from .runs import new_run_dir
from .scenarios import MODES, ScenarioError
from .study import add_parser as add_study_parser
from .study import run as run_study

# Nodes that --external may name: started elsewhere (another host or namespace), waited for here.
EXTERNAL_NODES = (names.PLANT, names.CLUTCH_MANAGER, names.RECORDER, *registry.node_names())


class UsageError(ValueError):
    """Bad command-line input: the message says what is valid."""


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dvsa", description=__doc__)
    shell.add_runs_option(p)
    sub = p.add_subparsers(dest="command", required=True)
    up = sub.add_parser("up", help="start plant, clutch_manager, a controller and the recorder until Ctrl-C")
    up.add_argument("--controller", default="lqr", help=f"a registered controller: {', '.join(registry.names())}")
    up.add_argument("--mode", default="realtime", help=f"one of {', '.join(MODES)}")
    up.add_argument("--params-file", type=Path, action="append", default=[],
                    help="extra ROS parameter file(s), e.g. the identifier's output")
    add_profile_option(up)
    add_graph_options(up)
    add_compose_option(up)
    shell.add_compression_option(up)
    sc = sub.add_parser("scenario", help="run scenarios of config/scenarios.yaml, record each, analyze it")
    sc.add_argument("name", nargs="+", help="one or more scenarios; several lockstep ones run on one graph "
                                            "(its nodes loaded per scenario, as dvsa paper does)")
    sc.add_argument("--scenarios", type=Path, default=None, help="scenario file (default: config/scenarios.yaml)")
    sc.add_argument("--params-file", type=Path, action="append", default=[])
    add_profile_option(sc)
    sc.add_argument("--controller", default=None,
                    help="run it with this registered controller instead of its own (the scenario's own "
                         f"controller parameters are dropped): {', '.join(registry.names())}")
    add_graph_options(sc)
    add_compose_option(sc)
    shell.add_compression_option(sc)
    pa = sub.add_parser("paper", help="the main job: identification, the control scenarios, figures, report.md")
    pa.add_argument("--scenarios", type=Path, default=None)
    pa.add_argument("--only", nargs="*", default=None, help="run only these scenarios of the paper list")
    pa.add_argument("--record-duration", type=float, default=None, help="ringdown length per experiment [s]")
    pa.add_argument("--bits", type=int, nargs="*", default=None, help="bits levels to identify (default 1..7)")
    add_profile_option(pa, " (the report then shows the ideal run beside it)")
    pa.add_argument("--fresh-graphs", action="store_true",
                    help="a fresh graph (a process per node, or one container with --compose) per run instead "
                         "of one graph for the whole reproduction; the results are the same, bit for bit")
    add_compose_option(pa)
    an = sub.add_parser("analyze", help="metrics and figures of a bag recorded by the graph")
    an.add_argument("bag", type=Path)
    an.add_argument("--out", type=Path, default=None, help="where to write metrics.json and figures")
    add_window_options(an)
    add_study_parser(sub)
    shell.add_parsers(sub)  # the verbs on a running graph (dvsa_bringup.command runs them without this module)
    return p


def profiles() -> tuple[str, ...]:
    """The profiles of ``config/profiles/`` (file stems), sorted."""
    return tuple(sorted(f.stem for f in (config_dir() / "profiles").glob("*.yaml")))


def add_profile_option(p: argparse.ArgumentParser, more: str = "") -> None:
    p.add_argument("--profile", default=None, metavar="NAME",
                   help="load config/profiles/NAME.yaml after config/dvsa.yaml for every node, e.g. realistic"
                        f" (non-ideal plant){more}")


def profile_file(name: str | None) -> list[Path]:
    """``[config/profiles/NAME.yaml]`` (empty for no profile); an unknown NAME is refused with the list."""
    if name is None:
        return []
    path = config_dir() / "profiles" / f"{name}.yaml"
    if not path.is_file():
        raise UsageError(f"unknown profile {name!r}; valid: {', '.join(profiles()) or 'none in ' + str(path.parent)}")
    return [path.resolve()]


def add_compose_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--compose", nargs="?", const="auto", choices=("auto", "all", "nodes"), default=None,
                   help="run the nodes in one process on one executor, as a component container would. 'all': "
                        "plant, clutch_manager, the controller, the identifier and the recorder; 'nodes': all but "
                        "the recorder; 'auto' (the option alone): 'all' in lockstep, 'nodes' in realtime (measured: "
                        "a composed lockstep run outruns a recorder in its own process, and in realtime a recorder "
                        "in its own process keeps every message of a loaded host). Without it: a process per node")


def check_compose(compose: str | None, mode: str) -> tuple[str, ...]:
    """The nodes to compose; ``nodes`` (recorder apart) is refused for lockstep, which would lose messages."""
    if compose == "auto":
        compose = "all" if mode == "lockstep" else "nodes"
    if compose == "nodes" and mode == "lockstep":
        raise UsageError("--compose nodes is for realtime runs: in lockstep the composed nodes step faster than a "
                         "recorder in its own process can take the messages, and the bag would miss steps; "
                         "use --compose (the recorder composed too)")
    return runner.composed_nodes(compose)


def add_graph_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--network", action="store_true",
                   help="let DDS discover beyond this host (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, for the nodes "
                        "and dvsa's own node; default: loopback only)")
    p.add_argument("--external", metavar="NODE", action="append", default=[],
                   help="this node runs elsewhere (another host or namespace): do not start it, wait for it on "
                        f"the graph and use it; repeatable; one of {', '.join(EXTERNAL_NODES)}")


def check_compression(compression: str | None, external: Sequence[str]) -> str | None:
    """``--compression``, unless the recorder is external (its own parameters decide there)."""
    if compression is not None and names.RECORDER in external:
        raise UsageError(f"--compression sets the recorder dvsa starts; with --external recorder start that "
                         f"recorder with -p compression:={compression}")
    return compression


def check_external(nodes: Sequence[str], controller: str, command: str) -> tuple[str, ...]:
    """The ``--external`` names, validated and de-duplicated (in order)."""
    unknown = [n for n in nodes if n not in EXTERNAL_NODES]
    if unknown:
        raise UsageError(f"--external {unknown[0]!r} is not a node dvsa starts; valid: {', '.join(EXTERNAL_NODES)}")
    ctrl = f"{controller}_controller"
    other = [n for n in nodes if n.endswith("_controller") and n != ctrl]
    if other:
        raise UsageError(f"--external {other[0]} but this run's controller is {controller} ({ctrl})")
    if command == "scenario" and names.RECORDER in nodes:
        raise UsageError("--external recorder is for `dvsa up` only: `dvsa scenario` analyzes the bag it records "
                         "here; record locally, or run `dvsa up --external recorder` and `dvsa analyze` the bag "
                         "on the recorder's host")
    return tuple(dict.fromkeys(nodes))


def main(argv: Sequence[str] | None = None) -> int:
    keep_dds_local()
    args = parser().parse_args(argv)
    try:
        return dispatch(args)
    except (UsageError, ScenarioError, RunFolderError, NodeStartError, NodeDied, NodeLost) as exc:
        print(f"dvsa {args.command}: error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, (UsageError, ScenarioError, RunFolderError)) else 1
    except KeyboardInterrupt:
        print(f"dvsa {args.command}: interrupted; every node was stopped", file=sys.stderr)
        return 130


def dispatch(args: argparse.Namespace) -> int:
    if args.command in shell.VERBS:
        return shell.run(args)
    if args.command == "up":
        if args.controller not in registry.names():
            raise UsageError(f"unknown controller {args.controller!r}; registered: {', '.join(registry.names())}")
        if args.mode not in MODES:
            raise UsageError(f"unknown mode {args.mode!r}; valid: {', '.join(MODES)}")
        external = check_external(args.external, args.controller, "up")
        compression = check_compression(args.compression, external)
        files = [*profile_file(args.profile), *(check_file(f) for f in args.params_file)]
        run_dir = new_run_dir(args.runs, f"up-{args.controller}")
        return runner.run_up(args.controller, args.mode, run_dir, files, args.network, print, external,
                             check_compose(args.compose, args.mode), compression)
    if args.command == "scenario":
        return run_scenarios(args)
    if args.command == "paper":
        profile_file(args.profile)  # refuse an unknown one (or a lossy composition) before anything starts
        check_compose(args.compose, "lockstep")
        return run_paper(args)
    if args.command == "study":
        return run_study(args)
    if args.command == "analyze":
        try:
            summary = analyze(args.bag, args.out, **window_options(args))
        except BagError as exc:
            raise UsageError(str(exc)) from None
        print_summary(summary)
        print(trust_line(summary))
        return 0
    raise UsageError(f"unknown command {args.command!r}")


def run_scenarios(args: argparse.Namespace) -> int:
    """``dvsa scenario NAME...``: each recorded into its own run folder and analyzed. Several lockstep
    scenarios (nothing external) share one graph (runner.Session): the same bags, no start-up each."""
    chosen = [scenarios.get(name, args.scenarios) for name in args.name]  # every name checked first
    if args.controller is not None:
        chosen = [scenarios.for_controller(s, args.controller) for s in chosen]
    checked = []
    for scenario in chosen:
        external = check_external(args.external, scenario.controller, "scenario")
        checked.append((scenario, external, check_compose(args.compose, scenario.mode)))
    compression = check_compression(args.compression, tuple(args.external))
    files = [*profile_file(args.profile), *(check_file(f) for f in args.params_file)]
    shared = len(chosen) > 1 and not args.external and all(s.mode == "lockstep" for s in chosen)
    flag = threading.Event()
    restore = runner.on_signals(flag)
    try:
        run_dirs = [new_run_dir(args.runs, s.name) for s in chosen]
        with contextlib.ExitStack() as stack:
            # The shared graph's one log (its container) goes with the first scenario's run folder.
            session = stack.enter_context(runner.Session(run_dirs[0] / "logs", args.network)) if shared else None
            for (scenario, external, compose), run_dir in zip(checked, run_dirs):
                elsewhere = f"; external: {', '.join(external)}" if external else ""
                profile = f", profile {args.profile}" if args.profile else ""
                print(f"running {scenario.name} ({scenario.controller}, {scenario.mode}, {scenario.duration:g} s"
                      f"{profile}{elsewhere}) -> {run_dir}")
                try:
                    result = runner.run_scenario(scenario, run_dir, files, stop_flag=flag, network=args.network,
                                                 external=external, compose=compose, compression=compression,
                                                 session=session)
                except runner.Stop:
                    print(f"stopped by signal; partial bag in {run_dir / 'bag'}", file=sys.stderr)
                    return 130
                summary = analyze(result.bag, run_dir)
                print_summary(summary)
                print(f"{trust_line(summary)}\nbag: {result.bag}\nmetrics and figures: {run_dir}")
    finally:
        restore()
    return 0


def check_file(path: Path) -> Path:
    if not path.is_file():
        raise UsageError(f"parameter file {path} does not exist")
    return path.resolve()


def print_summary(summary: dict) -> None:
    print(to_markdown(summary))


if __name__ == "__main__":
    raise SystemExit(main())
