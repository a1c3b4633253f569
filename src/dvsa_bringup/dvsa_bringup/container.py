"""``dvsa_container``: several of the graph's nodes in one process, on one executor (composition).

As a ROS 2 component container: the nodes are the same classes as the separate executables
(registered in the entry-point group ``dvsa.components``), each built with its own command-line
arguments (``--ros-args`` parameters, parameter files, remappings), so a node behaves the same
composed or alone. What changes is the path of a message: between nodes of one process DDS
delivers without the network stack, and no process wakes another (docs/realtime.md has the figures).

Nodes are loaded and unloaded while the container runs, one JSON request per line on stdin (the
way ``dvsa`` drives it, as ``ros2 component load`` would a container's service). A node that cannot
be built ends the container with its error, as its own process would end::

    {"load": "plant", "component": "plant", "args": ["--ros-args", "-p", "mode:=lockstep"]}
    {"unload": "plant"}

or given at start, ``dvsa_container plant:plant clutch_manager:clutch_manager -- --ros-args ...``
(then every node gets the arguments after ``--``). End of stdin, SIGINT or SIGTERM: every node is
closed, newest first (controllers before the plant, as the separate processes are stopped).
"""
from __future__ import annotations

import argparse
import json
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Callable, Sequence

import rclpy
from dvsa_common.rosutil import (apply_cpu_affinity, close_node, keep_dds_local, make_executor,
                                 stop_on_signals)
from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

GROUP = "dvsa.components"


class ComponentError(ValueError):
    """A load request the container cannot serve: the message says which and what is valid."""


def components() -> dict[str, Any]:
    """The registered node classes, {name: entry point}."""
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def component(name: str) -> Callable[..., Any]:
    """The node class registered as ``name``; an unknown name is refused with the registered ones."""
    found = components().get(name)
    if found is None:
        raise ComponentError(f"unknown component {name!r}; registered in {GROUP}: {', '.join(sorted(components()))}")
    return found.load()


@dataclass(frozen=True)
class LoadRequest:
    """One node to build: its name (for unloading and logs), its component and its own arguments."""

    name: str
    component: str
    args: tuple[str, ...] = ()

    def line(self) -> str:
        return json.dumps({"load": self.name, "component": self.component, "args": list(self.args)})


def parse_request(line: str) -> LoadRequest | str:
    """A ``LoadRequest``, or the name to unload; a malformed line raises ComponentError saying why."""
    try:
        req = json.loads(line)
    except json.JSONDecodeError as exc:
        raise ComponentError(f"request is not JSON ({exc}): {line.strip()[:80]!r}") from None
    if isinstance(req, dict) and isinstance(req.get("unload"), str):
        return req["unload"]
    if not (isinstance(req, dict) and isinstance(req.get("load"), str) and isinstance(req.get("component"), str)
            and isinstance(req.get("args", []), list)):
        raise ComponentError('a request is {"load": NAME, "component": COMPONENT, "args": [...]} or '
                             f'{{"unload": NAME}}, got {line.strip()[:80]!r}')
    return LoadRequest(req["load"], req["component"], tuple(str(a) for a in req.get("args", [])))


@dataclass
class Container:
    """The loaded nodes and their executor; load/unload run on the spinning thread only."""

    executor: Any
    nodes: dict[str, Any] = field(default_factory=dict)
    DRAIN = 0.2  # most wall s of spinning between taking a node off the executor and destroying it

    def load(self, req: LoadRequest) -> None:
        if req.name in self.nodes:
            raise ComponentError(f"a node named {req.name!r} is loaded already")
        cls = component(req.component)
        node = cls(cli_args=list(req.args))
        apply_cpu_affinity(node)  # a process-wide setting: the last node that names CPUs wins
        self.executor.add_node(node)
        self.nodes[req.name] = node
        say(f"loaded {req.name} ({req.component}) as {node.get_fully_qualified_name()}")

    def unload(self, name: str) -> None:
        node = self.nodes.pop(name)
        # Its subscriptions go first, while the node is still on the executor (destroying an entity of
        # a spinning node is an ordinary runtime change for it); then the events queued meanwhile run.
        # Taken off the executor with live subscriptions, the EventsExecutor of these wheels kept
        # delivering their events and raised InvalidHandle for each once the node was destroyed.
        for sub in list(node.subscriptions):
            node.destroy_subscription(sub)
        self._drain()
        self.executor.remove_node(node)
        self._drain()
        close_node(node)
        say(f"unloaded {name}")

    def _drain(self) -> None:
        """Spin until a slice finds nothing to run, for at most DRAIN wall seconds."""
        deadline = time.monotonic() + self.DRAIN
        while (started := time.monotonic()) < deadline:
            try:
                self.executor.spin_once(timeout_sec=0.005)
            except InvalidHandle:  # a message taken before its subscription went: nobody to give it to
                continue
            if time.monotonic() - started >= 0.005:
                break

    def unload_all(self) -> None:
        for name in reversed(list(self.nodes)):
            self.unload(name)


def say(text: str) -> None:
    print(f"[dvsa_container] {text}", flush=True)


def read_requests(stream: Any, requests: "queue.Queue[str | None]") -> None:
    """Feed stdin's lines to the spinning thread; None at end of input (the container then stops)."""
    for line in stream:
        if line.strip():
            requests.put(line)
    requests.put(None)


def serve(container: Container, requests: "queue.Queue[str | None]", stop: threading.Event,
          slice_s: float = 0.05) -> None:
    """Spin in bounded slices (EventsExecutor.spin() without a timeout hangs with these wheels),
    serving requests between slices, until ``stop``, the end of the requests or rclpy's shutdown."""
    while rclpy.ok() and not stop.is_set():
        while not requests.empty():
            line = requests.get_nowait()
            if line is None:
                return
            req = parse_request(line)
            if isinstance(req, LoadRequest):
                container.load(req)  # a node that cannot start ends the container, as its own process would
            elif req in container.nodes:
                container.unload(req)
            else:
                say(f"unload {req!r}: no such node; loaded: {', '.join(container.nodes) or 'none'}")
        try:
            container.executor.spin_once(timeout_sec=slice_s)
        except InvalidHandle:  # an event of an unloaded node, queued before it left (as rclpy's executors skip it)
            continue


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dvsa_container", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("nodes", nargs="*", metavar="NAME:COMPONENT", help="nodes to load at start")
    p.add_argument("--no-stdin", action="store_true", help="do not read requests from stdin (run until a signal)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    own, node_args = (argv[:argv.index("--")], argv[argv.index("--") + 1:]) if "--" in argv else (argv, [])
    args = parser().parse_args(own)
    keep_dds_local()
    rclpy.init(args=[sys.argv[0]], signal_handler_options=SignalHandlerOptions.NO)
    stop, restore = stop_on_signals()
    container = Container(make_executor())
    requests: queue.Queue[str | None] = queue.Queue()
    code = 0
    try:
        for spec in args.nodes:
            name, _, comp = spec.partition(":")
            container.load(LoadRequest(name, comp or name, tuple(node_args)))
        if not args.no_stdin:
            threading.Thread(target=read_requests, args=(sys.stdin, requests), daemon=True).start()
        serve(container, requests, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - a node that cannot start says why; the others are closed
        print(f"[FATAL] {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        container.unload_all()
        restore()
        if rclpy.ok():
            rclpy.shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
