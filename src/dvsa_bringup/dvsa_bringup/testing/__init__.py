"""The dvsa test kit: a pytest plugin (entry point ``pytest11``) to test a controller on the emulated actuator.

Installed with the project, it gives every pytest run in that environment these fixtures:

``dvsa_domain_id`` (session)
    The ROS_DOMAIN_ID of this test run, DDS discovery on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=
    LOCALHOST``), both set in ``os.environ`` for the session (the nodes started as processes inherit
    them) and restored afterwards. ``--dvsa-domain-id N`` chooses it, else ROS_DOMAIN_ID if set,
    else ``20 + pid % 80`` (so parallel runs on one host do not cross-talk).
``dvsa_ros_context``
    An initialised ``rclpy.Context`` on that domain, shut down afterwards.
``dvsa_graph``
    A factory: ``dvsa_graph()`` -> :class:`~.inprocess.InProcessGraph` (plant, clutch manager,
    controllers, recorder as nodes of this process on one EventsExecutor), ``dvsa_graph(processes=True)``
    -> :class:`~.processes.ProcessGraph` (the ``dvsa`` command's processes). Each is closed after the test.
``run_scenario``
    ``run_scenario(scenario, controller=None, *, in_process=False, figures=False, params_files=(), **params)``
    runs a scenario (a name of ``config/scenarios.yaml`` or a :class:`~dvsa_bringup.scenarios.Scenario`)
    in lockstep against any registered controller, with ``params`` for it, records the bag and returns a
    :class:`ScenarioResult`: the metrics of ``dvsa scenario`` (RMS and max error per axis, energy, peak
    torque, ...) and the bag's path.

Every wait is bounded, and every process or node started is ended when the fixture ends.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

import pytest

if TYPE_CHECKING:
    from .results import ScenarioResult

__all__ = ["ScenarioResult", "NODE_PARAMETERS"]


def __getattr__(name: str) -> Any:
    # Lazy: pytest loads this plugin in every run of the environment; the project loads when a fixture runs.
    if name == "ScenarioResult":
        from .results import ScenarioResult

        return ScenarioResult
    raise AttributeError(name)

# Parameters of the generic controller node a test may set beside the controller's own.
NODE_PARAMETERS = ("underactuated", "ramp_time", "dt")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--dvsa-domain-id", type=int, default=None,
                     help="ROS_DOMAIN_ID of the dvsa test kit's graphs (default: ROS_DOMAIN_ID, else 20 + pid % 80)")


@pytest.fixture(scope="session")
def dvsa_domain_id(request: pytest.FixtureRequest) -> Iterator[int]:
    """This run's ROS domain, with DDS on loopback, in os.environ for the session."""
    chosen = request.config.getoption("--dvsa-domain-id")
    domain = int(chosen if chosen is not None else os.environ.get("ROS_DOMAIN_ID", 20 + os.getpid() % 80))
    if not 0 <= domain <= 101:
        raise pytest.UsageError(f"--dvsa-domain-id / ROS_DOMAIN_ID must be 0..101 (Fast DDS's ports), got {domain}")
    values = {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield domain
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture
def dvsa_ros_context(dvsa_domain_id: int) -> Iterator[Any]:
    """An initialised rclpy Context on the kit's domain, shut down afterwards."""
    rclpy = pytest.importorskip("rclpy")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=dvsa_domain_id)
    try:
        yield context
    finally:
        if context.ok():
            rclpy.shutdown(context=context)


@pytest.fixture
def dvsa_graph(dvsa_ros_context: Any, tmp_path: Path) -> Iterator[Callable[..., Any]]:
    """``dvsa_graph(processes=False, wait=60.0, params_files=())``: a graph to build, closed after the test."""
    # The context is a static dependency: it must outlive every graph built on it (teardown order).
    made: list[Any] = []

    def make(processes: bool = False, wait: float = 60.0, params_files: Sequence[Path] = ()) -> Any:
        if processes:
            from .processes import ProcessGraph

            graph: Any = ProcessGraph(tmp_path / f"graph{len(made)}", params_files)
        else:
            from .inprocess import InProcessGraph

            graph = InProcessGraph(dvsa_ros_context, wait)
        made.append(graph)
        return graph

    try:
        yield make
    finally:
        for graph in reversed(made):
            graph.close()


@pytest.fixture
def run_scenario(request: pytest.FixtureRequest, dvsa_domain_id: int,
                 tmp_path_factory: pytest.TempPathFactory) -> Callable[..., "ScenarioResult"]:
    """``run_scenario(scenario, controller=None, *, in_process=False, figures=False, params_files=(), **params)``."""

    def run(scenario: Any, controller: str | None = None, *, in_process: bool = False, figures: bool = False,
            params_files: Sequence[Path] = (), **params: Any) -> "ScenarioResult":
        from dataclasses import replace

        from dvsa_control import registry

        from .. import scenarios

        scen = scenarios.get(scenario) if isinstance(scenario, str) else scenario
        if controller is not None:
            scen = scenarios.for_controller(scen, controller)
        allowed = (*registry.defaults(scen.controller), *NODE_PARAMETERS)
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise registry.RegistryError(f"controller {scen.controller!r} has no parameter {', '.join(map(repr, unknown))}; "
                                         f"valid: {', '.join(allowed)}")
        scen = replace(scen, extra_parameters={**scen.extra_parameters, **params})
        if scen.mode != "lockstep":
            raise ValueError(f"run_scenario runs lockstep scenarios only (deterministic); {scen.name} is {scen.mode}")
        run_dir = tmp_path_factory.mktemp(scen.name, numbered=True)
        if in_process:
            codes = _in_process(request.getfixturevalue("dvsa_ros_context"), scen, run_dir / "bag")
        else:
            from ..runner import run_scenario as run_graph

            codes = run_graph(scen, run_dir, params_files).codes
        return _analyzed(scen, run_dir, codes, figures)

    return run


def _in_process(context: Any, scen: Any, bag: Path) -> dict[str, int | None]:
    """The scenario on an in-process graph from t = 0 (as ``dvsa scenario``'s local lockstep plant)."""
    from .inprocess import InProcessGraph

    graph = InProcessGraph(context, wait=60.0 + 30.0 * scen.duration)
    try:
        # min_subscribers 3: plant, recorder and the probe hear every command before the first one goes.
        graph.controller(scen.controller, min_subscribers=3, require_reference=True, **scen.extra_parameters)
        graph.start(scen.bits, scen.schedule, reference=scen, start=0.0, recorder=bag)
        graph.run_until(int(round(scen.duration * 1e9)))
    finally:
        graph.close()
    return {}


def _analyzed(scen: Any, run_dir: Path, codes: dict[str, int | None], figures: bool) -> "ScenarioResult":
    from ..analysis import analyze
    from ..bag import read_run
    from ..summary import summarize
    from .results import ScenarioResult

    bag = run_dir / "bag"
    if figures:
        metrics = analyze(bag, run_dir)
    else:
        metrics = summarize(read_run(bag))
        (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=1, allow_nan=False))
    return ScenarioResult(scen, run_dir, bag, metrics, codes)
