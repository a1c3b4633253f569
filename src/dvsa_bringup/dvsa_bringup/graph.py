"""Starting the graph's nodes as processes (launch is unavailable) and stopping them in order.

Each node is the console script ``ros2 run`` would start, with ``--ros-args``; its output goes to
``<run>/logs/<node>.log``, and its warnings also to the console (:mod:`dvsa_bringup.logs`). A node that dies is reported with its exit code and the end of its log.
With ``compose``, the named nodes are loaded into one ``dvsa_container`` process instead (same
arguments, one executor; :mod:`dvsa_bringup.container`), whose log is ``<run>/logs/container.log``.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Collection, Iterable, Sequence

from .logs import LogForwarder


class NodeDied(RuntimeError):
    """A node process ended while the graph still needed it."""

    def __init__(self, name: str, code: int | None, tail: str) -> None:
        self.name, self.code, self.tail = name, code, tail
        super().__init__(f"node {name!r} exited with code {code}; last lines of its log:\n{tail}")


class NodeStartError(RuntimeError):
    """A node did not come up in time."""


class NodeLost(RuntimeError):
    """A node started elsewhere (``--external``) left the graph while the graph still needed it."""

    def __init__(self, name: str) -> None:
        self.name = name
        super().__init__(f"external node /dvsa/{name} left the graph (it runs elsewhere: see its own log there)")


def executable(name: str) -> str:
    """The console script ``name`` next to this interpreter (the venv's bin/), else on PATH."""
    candidate = Path(sys.executable).parent / name
    if candidate.is_file():
        return str(candidate)
    from shutil import which

    found = which(name)
    if not found:
        raise NodeStartError(f"executable {name!r} not found next to {sys.executable} or on PATH; "
                             "is the project installed (tools/bootstrap.sh)?")
    return found


def ros_value(value: Any) -> str:
    """A parameter value in the ``-p name:=value`` syntax (YAML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(ros_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


# --network: 4 MB UDP socket buffers (the kernel caps them at net.core.rmem_max/wmem_max). Lockstep
# sends bursts of small datagrams; with the default 208 KiB the recorder's socket overflowed in 6 of
# 36 smoke runs across two network namespaces here, and a reliable reader then holds every later
# sample until the writer's next heartbeat (Fast DDS: 3 s) repairs the gap: 3 bags lost their tail.
# With 4 MB: no drop in 16 runs.
NETWORK_TRANSPORTS = "DEFAULT?sockets_size=4MB"


def dds_environment(network: bool = False) -> dict[str, str]:
    """The DDS variables of every node of a run, the orchestrator's own included (Supervisor).

    Discovery: ``SUBNET`` with ``--network``, else the user's ``ROS_AUTOMATIC_DISCOVERY_RANGE``,
    by default ``LOCALHOST``. With ``--network`` also Fast DDS's transports, unless the user set them.
    """
    if not network:
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")}
    return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
            "FASTDDS_BUILTIN_TRANSPORTS": os.environ.get("FASTDDS_BUILTIN_TRANSPORTS", NETWORK_TRANSPORTS)}


def child_environment(network: bool = False) -> dict[str, str]:
    """The nodes' environment."""
    return dict(os.environ, PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0", **dds_environment(network))


@dataclass
class NodeProcess:
    name: str
    command: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    expected_exit: bool = False
    interrupted: bool = False
    _log: Any = field(default=None, repr=False)

    def start(self, env: dict[str, str], stdin: Any = subprocess.DEVNULL) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "ab")
        # Own session: a Ctrl-C in the terminal reaches the orchestrator only; it stops nodes in order.
        self.proc = subprocess.Popen(self.command, stdout=self._log, stderr=subprocess.STDOUT, env=env,
                                     stdin=stdin, start_new_session=True)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return "(no log)"
        return "\n".join(text.splitlines()[-lines:]) or "(its log is empty: it died before writing anything)"

    def interrupt(self) -> None:
        """Send SIGINT (Ctrl-C) without waiting."""
        if self.proc is not None and self.proc.poll() is None and not self.interrupted:
            self.interrupted = True
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass

    def stop(self, timeout: float = 15.0) -> int | None:
        """SIGINT (Ctrl-C), then SIGTERM, then SIGKILL; returns the exit code."""
        if self.proc is None:
            return None
        # A second SIGINT could cut a node's own orderly shutdown short: send it once only.
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if self.proc.poll() is not None:
                break
            if sig != signal.SIGINT or not self.interrupted:
                self.interrupted = self.interrupted or sig == signal.SIGINT
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    break
            try:
                self.proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        if self._log:
            self._log.close()
        return self.proc.returncode


@dataclass
class ComposedNode:
    """A node loaded into the graph's container: the NodeProcess interface over the shared process.

    Stopping it unloads it (closed, flushed, destroyed in the container); stopping the last one
    ends the container.
    """

    name: str
    container: "Container"
    expected_exit: bool = False
    unloaded: bool = False

    @property
    def proc(self) -> subprocess.Popen | None:
        return self.container.process.proc

    @property
    def log_path(self) -> Path:
        return self.container.process.log_path

    def alive(self) -> bool:
        return not self.unloaded and self.container.process.alive()

    def tail(self, lines: int = 15) -> str:
        return self.container.process.tail(lines)

    def interrupt(self) -> None:
        self.container.unload(self)

    def stop(self, timeout: float = 15.0) -> int | None:
        self.container.unload(self)
        return self.container.stop_if_empty(timeout)


@dataclass
class Container:
    """The ``dvsa_container`` process of a composed graph, driven through its stdin (one JSON line per request)."""

    process: NodeProcess
    members: dict[str, ComposedNode] = field(default_factory=dict)
    keep: bool = False  # a persistent graph: the container outlives its last member (Graph.close ends it)

    def load(self, name: str, component: str, args: Sequence[str]) -> ComposedNode:
        from .container import LoadRequest

        self._send(LoadRequest(name, component, tuple(args)).line())
        member = self.members[name] = ComposedNode(name, self)
        return member

    def unload(self, member: ComposedNode) -> None:
        if not member.unloaded:
            member.unloaded = True
            self._send(json.dumps({"unload": member.name}))

    def stop_if_empty(self, timeout: float) -> int | None:
        """With every member unloaded: end of input, the container exits (else SIGINT, SIGTERM, SIGKILL)."""
        if self.keep or any(not m.unloaded for m in self.members.values()):
            return 0 if self.process.alive() else self.process.proc.returncode
        stdin = self.process.proc.stdin
        if stdin is not None and not stdin.closed:
            try:
                stdin.close()
            except OSError:
                pass
            try:
                self.process.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                pass
        return self.process.stop(timeout)

    def _send(self, line: str) -> None:
        stdin = self.process.proc.stdin
        try:
            stdin.write((line + "\n").encode())
            stdin.flush()
        except (BrokenPipeError, ValueError, OSError):
            pass  # the container is gone: Graph.check reports it with its log


class Graph:
    """The processes of one run; a context manager that always stops what it started.

    ``compose``: names of the nodes to load into one container process (composition) instead of
    starting each as its own process. ``persistent``: the container stays up when its nodes are
    stopped, for the next run's nodes (several scenarios on one graph); ``close()`` ends it.
    """

    def __init__(self, log_dir: Path, network: bool = False, forward_warnings: bool = True,
                 compose: Collection[str] = (), persistent: bool = False) -> None:
        self.persistent = persistent
        self.log_dir = log_dir
        self.forwarder = LogForwarder() if forward_warnings else None
        self.network = network
        self.dds_env = dds_environment(network)
        self.env = child_environment(network)
        self.compose = frozenset(compose)
        self.container: Container | None = None
        self.nodes: dict[str, NodeProcess | ComposedNode] = {}

    def start(self, name: str, exe: str, params: dict[str, Any] | None = None,
              params_files: Sequence[Path] = (), ros_args: Sequence[str] = ()) -> NodeProcess | ComposedNode:
        args = ["--ros-args", *ros_args]
        for f in params_files:
            args += ["--params-file", str(f)]
        for key, value in (params or {}).items():
            args += ["-p", f"{key}:={ros_value(value)}"]
        if name in self.compose:
            node: NodeProcess | ComposedNode = self._container().load(name, exe, args)
        else:
            node = NodeProcess(name, [executable(exe), *args], self.log_dir / f"{name}.log")
            node.start(self.env)
            if self.forwarder is not None:
                self.forwarder.follow(name, node.log_path)
        self.nodes[name] = node
        return node

    def _container(self) -> Container:
        if self.container is None or not self.container.process.alive():
            process = NodeProcess("container", [executable("dvsa_container")], self.log_dir / "container.log")
            process.start(self.env, stdin=subprocess.PIPE)
            if self.forwarder is not None:
                self.forwarder.follow("container", process.log_path)
            self.container = Container(process, keep=self.persistent)
        return self.container

    def close(self) -> None:
        """Stop every node, and end a persistent graph's container."""
        self.stop()
        if self.container is not None:
            self.container.keep = False
            self.container.stop_if_empty(15.0)
        if self.forwarder is not None:
            self.forwarder.close()

    def check(self) -> None:
        """Raise NodeDied for the first node that ended unexpectedly."""
        for node in self.nodes.values():
            if not node.expected_exit and node.proc is not None and node.proc.poll() is not None:
                raise NodeDied(node.name, node.proc.returncode, node.tail())

    def stop(self, stages: Iterable[Iterable[str]] | None = None) -> dict[str, int | None]:
        """Stop nodes stage by stage (those of one stage together); unlisted ones last, newest first."""
        listed = [[n for n in stage if n in self.nodes] for stage in (stages or ())]
        seen = {n for stage in listed for n in stage}
        listed += [[n] for n in reversed(self.nodes) if n not in seen]
        codes: dict[str, int | None] = {}
        for stage in listed:
            for name in stage:
                self.nodes[name].expected_exit = True
                self.nodes[name].interrupt()
            for name in stage:
                codes[name] = self.nodes[name].stop()
        if self.forwarder is not None and not self.persistent:
            self.forwarder.close()
        return codes

    def __enter__(self) -> "Graph":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_for(condition: Any, timeout: float, what: str, graph: Graph | None = None, spin: Any = None,
             slice_s: float = 0.05) -> None:
    """Wait until ``condition()`` with a bound, checking the graph's processes; raise on timeout."""
    deadline = time.monotonic() + timeout
    while True:
        if graph is not None:
            graph.check()
        if condition():
            return
        if time.monotonic() > deadline:
            raise NodeStartError(f"timed out after {timeout:g} s waiting for {what}")
        if spin is not None:
            spin(slice_s)
        else:
            time.sleep(slice_s)
