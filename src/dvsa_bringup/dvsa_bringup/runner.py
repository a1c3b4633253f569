"""Running the graph: one scenario, the identification, or an open-ended ``dvsa up`` session."""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Collection, Iterator, Sequence

from dvsa_common import names
from dvsa_common.config import default_parameter_file

from dvsa_control import registry

from . import trust

from .graph import Graph, NodeStartError, dds_environment, executable
from .scenarios import Scenario
from .supervisor import Supervisor, wall_bound

class TrustWatch:
    """Says once, live, when a run stops being trustworthy (the verdict ``dvsa analyze`` gives afterwards).

    Reads the plant's ``/diagnostics`` counts (steps, watchdog steps, late and skipped steps).
    """

    def __init__(self, sup: Supervisor, say: Callable[[str], None]) -> None:
        self.sup, self.say, self.warned = sup, say, False

    def __call__(self) -> bool:
        if self.warned:
            return False
        plant = self.sup.diagnostics.get(f"{names.NAMESPACE}/{names.PLANT}")
        if not plant or "watchdog_steps" not in plant:
            return False
        got = {k: int(float(plant[k])) for k in ("step", "watchdog_steps", "late_steps", "skipped_steps")}
        if got["step"] + got["skipped_steps"] == 0:
            return False  # nothing stepped yet (a lockstep plant waits for its first answer): no verdict
        v = trust.verdict(trust.Counts(got["step"] + got["skipped_steps"], min(got["watchdog_steps"], got["step"]),
                                       got["late_steps"], got["skipped_steps"]))
        if not v.trustworthy:
            self.warned = True
            self.say(f"WARNING: this run is no longer trustworthy: {v.summary()}")
        return False


def composed_nodes(option: str | None) -> tuple[str, ...]:
    """The nodes ``--compose [nodes|all]`` loads into one container (none for None): plant, clutch
    manager, identifier and every registered controller; with ``all`` the recorder too (by default
    it keeps its own process: docs/realtime.md has the measured choice)."""
    if option is None:
        return ()
    if option not in ("nodes", "all"):
        raise ValueError(f"compose must be 'nodes' or 'all', got {option!r}")
    return ("plant", "clutch_manager", "identifier", *registry.node_names(), *(("recorder",) if option == "all" else ()))


class Session:
    """One graph for several runs (``dvsa paper``): one container process with every node composed
    and one supervisor; each run loads its nodes with its own parameters and unloads them at its end,
    so no run pays for process start-up and discovery, and each starts from a fresh plant at t = 0
    (a lockstep run is bit-identical to one on a fresh graph)."""

    def __init__(self, log_dir: Path, network: bool = False) -> None:
        self.graph = Graph(log_dir, network, compose=composed_nodes("all"), persistent=True)
        try:
            self.sup = Supervisor(self.graph)
        except BaseException:
            self.graph.close()
            raise

    def close(self) -> None:
        self.sup.close()
        self.graph.close()

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@contextmanager
def graph_for(run_dir: Path, session: Session | None, network: bool = False, external: Collection[str] = (),
              compose: Collection[str] = ()) -> Iterator[tuple[Graph, Supervisor]]:
    """A fresh graph and supervisor for one run, or the session's: its run's nodes are stopped at
    the end, and awaited gone (their bags closed) before the next run loads its own."""
    if session is None:
        with Graph(run_dir / "logs", network, compose=compose) as graph, Supervisor(graph, external) as sup:
            yield graph, sup
        return
    try:
        yield session.graph, session.sup
    finally:
        session.graph.stop(STOP_ORDER)
        session.sup.wait_gone(list(session.graph.nodes))
        session.sup.reset()


def start_controller(graph: Graph, kind: str, params: dict[str, Any], params_files: Sequence[Path]) -> str:
    """Start the controller of ``kind``: its own executable if it has one, else the generic ``controller``
    (always so when composed: the container builds every controller from the one component)."""
    node = registry.node_name(kind)
    try:
        if node in graph.compose:
            raise NodeStartError("composed")
        executable(node)
    except NodeStartError:  # a plugin: the generic node, named as the built-ins are
        graph.start(node, "controller", {"kind": kind, **params}, params_files, ("-r", f"__node:={node}"))
    else:
        graph.start(node, node, params, params_files)
    return node


# Stop order: whoever commands first, the recorder last so it keeps every message.
STOP_ORDER = (("identifier", *registry.node_names()), ("clutch_manager", "plant"), ("recorder",))


@dataclass
class RunResult:
    bag: Path
    codes: dict[str, int | None]


class Stop(Exception):
    """Ctrl-C or SIGTERM reached the orchestrator."""


def on_signals(flag: threading.Event) -> Callable[[], None]:
    """Route SIGINT/SIGTERM to ``flag``; returns a function restoring the old handlers."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def handler(signum: int, _frame: Any) -> None:
        flag.set()

    for s in old:
        signal.signal(s, handler)
    return lambda: [signal.signal(s, h) for s, h in old.items()]  # type: ignore[func-returns-value]


def sim_params(mode: str) -> dict[str, Any]:
    return {"use_sim_time": mode == "lockstep"}


def start_base(graph: Graph, sup: Supervisor, mode: str, bits: int, bag: Path | None,
               params_files: Sequence[Path], storage: str = "mcap", external: Collection[str] = (),
               compression: str | None = None) -> None:
    """plant, clutch_manager and recorder, each waited for; those in ``external`` run elsewhere.

    ``bag`` None: no recorder (the test kit's graphs that record nothing). ``compression``: the
    recorder's parameter of that name; None leaves it to the parameter files (config/dvsa.yaml).
    """
    files = [default_parameter_file(), *params_files]
    if bag is not None and "recorder" not in external:
        chosen = {} if compression is None else {"compression": compression}
        graph.start("recorder", "recorder", {"output": str(bag), "storage": storage, **chosen, **sim_params(mode)},
                    files)
    if "plant" not in external:
        # Lockstep outruns discovery: the plant waits for its two listeners (commander and recorder).
        graph.start("plant", "plant", {"mode": mode, "initial_bits": bits, "min_subscribers": 1 + (bag is not None)},
                    files)
    if "clutch_manager" not in external:
        graph.start("clutch_manager", "clutch_manager", {"initial_bits": bits, **sim_params(mode)}, files)
    base = ["recorder", "plant", "clutch_manager"] if bag is not None else ["plant", "clutch_manager"]
    sup.wait_nodes(base)
    check_external(sup, [n for n in base if n in external], mode)
    if bag is not None:
        sup.wait(lambda: sup.node_subscribes("recorder", ("joint_states", "reference", "torque_command")), 30.0,
                 "the recorder's subscriptions")
    sup.wait(lambda: sup.sim_time >= 0.0, 30.0, "the plant's first state")


def check_external(sup: Supervisor, nodes: Sequence[str], mode: str) -> None:
    """An external node must run in this run's time mode: say how to start it if it does not."""
    for name in nodes:
        if name == "plant":
            actual, wanted, fix = sup.parameter(name, "mode"), mode, f"-p mode:={mode}"
        else:
            actual, wanted = sup.parameter(name, "use_sim_time"), sim_params(mode)["use_sim_time"]
            fix = f"-p use_sim_time:={'true' if wanted else 'false'}"
        if actual != wanted:
            raise NodeStartError(f"external node /dvsa/{name} does not run in {mode} mode "
                                 f"({'mode' if name == 'plant' else 'use_sim_time'} is {actual!r}): "
                                 f"start it with {fix}")


def run_scenario(scenario: Scenario, run_dir: Path, params_files: Sequence[Path] = (),
                 stop_flag: threading.Event | None = None, progress: Callable[[float], None] | None = None,
                 network: bool = False, external: Collection[str] = (),
                 during: Callable[[Graph, float], None] | None = None, compose: Collection[str] = (),
                 session: Session | None = None, compression: str | None = None) -> RunResult:
    """Run ``scenario`` to its end, recording ``run_dir/bag``; every process is stopped on return.

    ``external``: nodes running elsewhere (not the recorder: the bag must be here to analyze).
    ``during(graph, t)``: called every wait slice with the graph time ``t`` [s] from the scenario's
    start (tests and benchmarks inject faults with it). ``compose``: nodes to run in one container
    process (``composed_nodes()``). ``session``: run on that persistent graph instead of a fresh one.
    ``compression``: as :func:`start_base`.
    """
    if "recorder" in external:
        raise ValueError("run_scenario records its own bag: the recorder cannot be external")
    bag = run_dir / "bag"
    ctrl = registry.node_name(scenario.controller)
    with graph_for(run_dir, session, network, external, compose) as (graph, sup):
        start_base(graph, sup, scenario.mode, scenario.bits, bag, params_files, external=external,
                   compression=compression)
        files = [default_parameter_file(), *params_files]
        realtime = scenario.mode != "lockstep"
        if not realtime:
            # A local plant starts at 0; an external one holds where it stopped (0 when fresh).
            start = max(0.0, sup.sim_time) if "plant" in external else 0.0
            sup.prepare(scenario, start)
        if ctrl not in external:
            # min_subscribers: answer only once plant and recorder both hear the commands. Lockstep: answer
            # no state before the reference (the plant waits for it); realtime: hold position until then.
            start_controller(graph, scenario.controller, {"min_subscribers": 2, "require_reference": not realtime,
                                                          **scenario.extra_parameters, **sim_params(scenario.mode)}, files)
        else:
            sup.wait_nodes([ctrl])
            check_external(sup, [ctrl], scenario.mode)
        if realtime:
            # The wall clock runs: start the move only once the controller answers (its start-up takes seconds).
            sup.wait(lambda: sup.diagnostic(ctrl, "commands_sent") > 0, 60.0, f"{ctrl} to answer the plant")
            start = sup.sim_time + 1.0
            sup.prepare(scenario, start)
        end = start + scenario.duration
        watch = TrustWatch(sup, lambda line: print(line, file=sys.stderr, flush=True))

        def done() -> bool:
            watch()
            if stop_flag is not None and stop_flag.is_set():
                raise Stop()
            if progress is not None:
                progress(max(0.0, min(1.0, (sup.sim_time - start) / scenario.duration)))
            if during is not None:
                during(graph, sup.sim_time - start)
            # 1 us below: a lockstep plant holds exactly at its lockstep_end, whose stamp * 1e-9 may
            # round a bit below start + duration (it then never steps past it)
            return sup.sim_time >= end - 1e-6

        sup.wait(done, wall_bound(scenario.duration), f"{scenario.name} to reach t = {end:g} s")
        codes = graph.stop(STOP_ORDER)
    return RunResult(bag, codes)


IDENTIFICATION_STALL_S = 180.0  # wall s without a finished experiment before the run is called stuck


def run_identification(run_dir: Path, output: Path, params: dict[str, Any] | None = None,
                       progress: Callable[[float], None] | None = None, expected: int = 14,
                       stop_flag: threading.Event | None = None,
                       params_files: Sequence[Path] = (), compose: Collection[str] = (),
                       session: Session | None = None) -> tuple[RunResult, list[Any]]:
    """Plant (lockstep), clutch manager, recorder and the identifier until it wrote ``output``.

    ``params_files`` (e.g. a profile) load after config/dvsa.yaml for every node."""
    bag = run_dir / "bag"
    with graph_for(run_dir, session, compose=compose) as (graph, sup):
        start_base(graph, sup, "lockstep", 0, bag, params_files)
        graph.start("identifier", "identifier", {"output": str(output), **sim_params("lockstep"), **(params or {})},
                    [default_parameter_file(), *params_files])

        # Bounded by progress, not by a total: a loaded host (or a profile's slower plant) may take
        # minutes, but an identifier that finishes no experiment for STALL_S has stopped.
        last = {"count": 0, "at": time.monotonic()}

        def done() -> bool:
            if stop_flag is not None and stop_flag.is_set():
                raise Stop()
            experiments = {(r.side, r.bits, r.initial_condition) for r in sup.results}
            if progress is not None:
                progress(min(1.0, len(experiments) / max(expected, 1)))
            if len(experiments) > last["count"]:
                last.update(count=len(experiments), at=time.monotonic())
            elif time.monotonic() - last["at"] > IDENTIFICATION_STALL_S:
                raise NodeStartError(f"the identifier finished no experiment for {IDENTIFICATION_STALL_S:g} s "
                                     f"({last['count']} of {expected} done); see {run_dir / 'logs'}")
            return output.exists() and len(experiments) >= expected

        sup.wait(done, float("inf"), f"the identifier to write {output}")
        results = list(sup.results)
        codes = graph.stop(STOP_ORDER)
    return RunResult(bag, codes), results


def run_up(controller: str, mode: str, run_dir: Path, params_files: Sequence[Path], network: bool,
           say: Callable[[str], None], external: Collection[str] = (), compose: Collection[str] = (),
           compression: str | None = None) -> int:
    """``dvsa up``: the graph until Ctrl-C or SIGTERM; a node that dies (or an external one that leaves)
    stops the rest."""
    flag = threading.Event()
    restore = on_signals(flag)
    bag = run_dir / "bag"
    try:
        with Graph(run_dir / "logs", network, compose=compose) as graph, Supervisor(graph, external) as sup:
            start_base(graph, sup, mode, 0, bag, params_files, external=external, compression=compression)
            ctrl = registry.node_name(controller)
            if ctrl not in external:
                # Commands start once plant and recorder both hear them, so the bag has them all.
                listeners = {"min_subscribers": 1 if "recorder" in external else 2}
                start_controller(graph, controller, {**listeners, **sim_params(mode)},
                                 [default_parameter_file(), *params_files])
            sup.wait_nodes([ctrl])
            if ctrl in external:
                check_external(sup, [ctrl], mode)
            # "up" means controlled: a loaded host can take seconds to match the controller.
            sup.wait(lambda: sup.diagnostic(ctrl, "commands_sent") > 0, 60.0, f"{ctrl} to answer the plant")
            where = external_bag(sup) if "recorder" in external else str(bag)
            elsewhere = f"; external: {', '.join(sorted(external))}" if external else ""
            say(f"graph up ({mode}, {controller}); ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID') or 0}, "
                f"discovery {dds_environment(network)['ROS_AUTOMATIC_DISCOVERY_RANGE']}; recording to {where}; logs in {run_dir / 'logs'}{elsewhere}. "
                "Ctrl-C stops.")
            watch = TrustWatch(sup, say)
            sup.wait(lambda: watch() or flag.is_set(), float("inf"), "Ctrl-C")
            say("stopping: " + ", ".join(n for stage in STOP_ORDER for n in stage if n in graph.nodes))
            codes = graph.stop(STOP_ORDER)
            closed = "" if "recorder" in external else f"; bag closed: {bag}"
            say("stopped: " + ", ".join(f"{n} ({c})" for n, c in codes.items()) + closed)
    finally:
        restore()
    return 0


def external_bag(sup: Supervisor) -> str:
    """Where an external recorder writes, as its parameters say (a path on its own host)."""
    output = sup.parameter("recorder", "output")
    if output:
        return f"{output} on the recorder's host"
    return f"a new folder under {sup.parameter('recorder', 'runs_dir')!r} on the recorder's host"
