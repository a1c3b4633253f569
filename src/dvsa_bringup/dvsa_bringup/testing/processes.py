"""The graph as separate processes for a test: :mod:`dvsa_bringup.runner`'s start-up, driven step by step."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from dvsa_common.config import default_parameter_file
from dvsa_control import registry

from .. import runner
from ..graph import Graph
from ..scenarios import Scenario
from ..supervisor import Supervisor, wall_bound


class ProcessGraph:
    """plant, clutch_manager (and the recorder) as the ``dvsa`` command starts them, then controllers.

    Order, as :func:`dvsa_bringup.runner.run_scenario` has it: :meth:`start` (the base, waited for),
    :meth:`prepare` (bits, schedule, reference), :meth:`controller`, :meth:`run_until`. The node logs
    are in ``run_dir/logs``; :meth:`stop` (also on close) ends every process: SIGINT, SIGTERM, SIGKILL.
    """

    def __init__(self, run_dir: Path, params_files: Sequence[Path] = ()) -> None:
        self.run_dir, self.params_files = Path(run_dir), [Path(p) for p in params_files]
        self.graph = Graph(self.run_dir / "logs")
        self.sup = Supervisor(self.graph)
        self.mode = "lockstep"
        self.bag: Path | None = None
        self.controllers: list[str] = []
        self.codes: dict[str, int | None] | None = None

    def start(self, bits: int = 0, mode: str = "lockstep", record: bool = False) -> "ProcessGraph":
        """The plant (``mode``), the clutch manager at ``bits`` and, with ``record``, the recorder
        writing ``run_dir/bag``; returns once each is up and the plant published its first state."""
        self.mode = mode
        self.bag = self.run_dir / "bag" if record else None
        runner.start_base(self.graph, self.sup, mode, bits, self.bag, self.params_files)
        return self

    def prepare(self, scenario: Scenario, start: float = 0.0) -> None:
        """The scenario's bits, schedule and reference, its times from ``start`` [s of graph time]."""
        self.sup.prepare(scenario, start)

    def controller(self, kind: str, **params: Any) -> str:
        """Start the registered ``kind`` (its own executable, else ``controller -p kind:=...``); its node name."""
        listeners = 1 + (self.bag is not None)  # the plant, and the recorder: no command goes unrecorded
        node = runner.start_controller(self.graph, kind, {"min_subscribers": listeners, **runner.sim_params(self.mode),
                                                          **params}, [default_parameter_file(), *self.params_files])
        self.sup.wait_nodes([node])
        self.controllers.append(node)
        return node

    def run_until(self, t: float, timeout: float | None = None) -> None:
        """Wait until the plant's state reached ``t`` [s of graph time] (bounded: wall_bound(t) by default)."""
        self.sup.wait(lambda: self.sup.sim_time >= t - 1e-6, wall_bound(t) if timeout is None else timeout,
                      f"graph time {t:g} s")

    def diagnostic(self, node: str, key: str) -> float:
        """The newest ``/diagnostics`` value ``key`` of ``node`` (NaN if not seen yet)."""
        return self.sup.diagnostic(node, key)

    def stop(self) -> dict[str, int | None]:
        """Stop every process (controllers first, the recorder last); their exit codes. Idempotent."""
        if self.codes is None:
            stages = (("identifier", *self.controllers, *map(registry.node_name, registry.names())),
                      ("clutch_manager", "plant"), ("recorder",))
            try:
                self.codes = self.graph.stop(stages)
            finally:
                self.sup.close()
        return self.codes

    close = stop
