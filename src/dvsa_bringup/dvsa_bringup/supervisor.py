"""The orchestrator's own ROS node: sees who is up, calls the graph's services, sends references."""
from __future__ import annotations

import os
import time
from contextlib import contextmanager
from typing import Any, Iterable, Iterator

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from dvsa_interfaces.msg import ActuatorState, IdentificationResult
from dvsa_interfaces.srv import ScheduleStiffness, SetStiffness
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from dvsa_common import names, qos, service
from dvsa_sim.model import JOINTS
from dvsa_common.rosutil import from_ns, make_executor, to_ns

from .graph import Graph, NodeLost, NodeStartError, dds_environment, wait_for
from .scenarios import Scenario


@contextmanager
def environment(values: dict[str, str]) -> Iterator[None]:
    """``os.environ.update(values)`` for the block only."""
    old = {name: os.environ.get(name) for name in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for name, value in old.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


class Supervisor:
    """A node in the orchestrator's process, spun in bounded slices by whoever waits.

    ``external``: graph names of nodes started elsewhere (``--external``): waited for like the
    others, then watched, since no local process tells when they end.
    """

    EXTERNAL_CHECK_PERIOD = 1.0  # wall s between checks that the external nodes are still there

    def __init__(self, graph: Graph | None, external: Iterable[str] = (), name: str = "dvsa_orchestrator",
                 network: bool = False) -> None:
        # graph None: a graph started elsewhere (the shell verbs, dvsa_bringup.shell); ``network`` then
        # says how far to discover, as --network does for the nodes dvsa starts.
        self.graph = graph
        self.external = frozenset(external)
        self._watched: set[str] = set()
        self._next_check = 0.0
        self.context = rclpy.Context()
        # rcl (at init) and Fast DDS (at the first node's participant) read these: the orchestrator's
        # node discovers as far as the nodes it starts (SUBNET with --network), not the LOCALHOST
        # default of the dvsa command.
        with environment(graph.dds_env if graph is not None else dds_environment(network)):
            rclpy.init(context=self.context, args=[])
            self.node = Node(name, namespace=names.NAMESPACE, context=self.context)
        self.executor = make_executor(self.context)
        self.executor.add_node(self.node)
        self.sim_time = -1.0
        self.results: list[IdentificationResult] = []
        self._clients: dict[str, Any] = {}
        # newest /diagnostics values per status name, e.g. "/dvsa/plant" -> {"step": "1234", ...}
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, self._on_diagnostics, qos.DIAGNOSTICS)
        self.node.create_subscription(ActuatorState, names.ACTUATOR_STATE, self._on_state, qos.STREAM)
        self.node.create_subscription(IdentificationResult, names.IDENTIFICATION, self.results.append, qos.RESULTS)
        self._reference_pub = self.node.create_publisher(JointTrajectory, names.REFERENCE, qos.LATCHED)

    def reset(self) -> None:
        """Forget the last run (a persistent graph's next run starts a fresh plant at t = 0).

        The reference publisher is made anew: its latched last reference would otherwise reach the
        next run's recorder and controller before that run's own.
        """
        self.sim_time = -1.0
        self.results.clear()
        self.diagnostics.clear()
        self.node.destroy_publisher(self._reference_pub)
        self._reference_pub = self.node.create_publisher(JointTrajectory, names.REFERENCE, qos.LATCHED)

    def wait_gone(self, node_names: Iterable[str], timeout: float = 30.0) -> None:
        """Wait until none of ``node_names`` is on the graph (their outputs are closed by then)."""
        gone = [n for n in node_names]
        self.wait(lambda: not any(self.node_up(n) for n in gone), timeout,
                  f"{', '.join(gone)} to leave the graph")

    def _on_state(self, msg: ActuatorState) -> None:
        self.sim_time = to_ns(msg.header.stamp) * 1e-9

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            self.diagnostics[st.name] = {kv.key: kv.value for kv in st.values} | {
                "_message": st.message, "_level": str(int.from_bytes(st.level, "little")),
                "_stamp_ns": str(to_ns(msg.header.stamp))}

    def diagnostic(self, node: str, key: str) -> float:
        """The newest value of ``key`` in ``node``'s status as a number (NaN if not seen yet)."""
        value = self.diagnostics.get(f"{names.NAMESPACE}/{node}", {}).get(key)
        if value in ("True", "False"):
            return float(value == "True")
        try:
            return float(value)
        except (TypeError, ValueError):
            return float("nan")

    def spin(self, seconds: float) -> None:
        """Handle callbacks for ``seconds``: spin_once takes one event, and actuator_state alone
        brings a thousand a second, so one call per slice would fall ever further behind."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=left)

    def wait(self, condition: Any, timeout: float, what: str) -> None:
        def guarded() -> bool:
            self._check_external()
            return condition()

        wait_for(guarded, timeout, what, self.graph, self.spin)

    def _check_external(self) -> None:
        """Raise NodeLost for an external node seen before and gone now (checked once a second)."""
        now = time.monotonic()
        if not self._watched or now < self._next_check:
            return
        self._next_check = now + self.EXTERNAL_CHECK_PERIOD
        up = set(self.node.get_node_names_and_namespaces())
        for name in sorted(self._watched):
            if (name, names.NAMESPACE) not in up:
                raise NodeLost(name)

    # -- who is up ------------------------------------------------------------------------------
    def node_up(self, name: str) -> bool:
        return (name, names.NAMESPACE) in self.node.get_node_names_and_namespaces()

    def subscribed(self, topic: str, count: int = 1) -> bool:
        return self.node.count_subscribers(f"{names.NAMESPACE}/{topic}") >= count

    def node_subscribes(self, node: str, topics: tuple[str, ...]) -> bool:
        try:
            subs = {t for t, _ in self.node.get_subscriber_names_and_types_by_node(node, names.NAMESPACE)}
        except Exception:  # noqa: BLE001 - the node is not known to the graph yet
            return False
        return all(f"{names.NAMESPACE}/{t}" in subs for t in topics)

    def wait_nodes(self, node_names: list[str], timeout: float = 30.0) -> None:
        for name in node_names:
            what = f"node /dvsa/{name} to appear"
            if name in self.external:
                what = (f"external node /dvsa/{name} to appear (it is not started here: is it running, on the "
                        f"same ROS_DOMAIN_ID ({os.environ.get('ROS_DOMAIN_ID', '0')}), and do both sides use "
                        f"--network / ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET?)")
            self.wait(lambda n=name: self.node_up(n), timeout, what)
            if name in self.external:
                self._watched.add(name)

    def parameter(self, node: str, name: str, timeout: float = 15.0) -> Any:
        """The value of parameter ``name`` of node ``/dvsa/<node>`` (its get_parameters service)."""
        reply = self.call(GetParameters, f"{node}/get_parameters", timeout, names=[name])
        if len(reply.values) != 1:
            raise NodeStartError(f"/dvsa/{node} did not report its parameter {name!r}")
        return parameter_value_to_python(reply.values[0])

    def set_parameter(self, node: str, name: str, value: Any, timeout: float = 15.0) -> None:
        """Set parameter ``name`` of node ``/dvsa/<node>`` (its set_parameters service), or raise."""
        reply = self.call(SetParameters, f"{node}/set_parameters", timeout,
                          parameters=[Parameter(name, value=value).to_parameter_msg()])
        if not reply.results or not reply.results[0].successful:
            reason = reply.results[0].reason if reply.results else "no result"
            raise NodeStartError(f"/dvsa/{node} refused {name} = {value!r}: {reason}")

    # -- services -------------------------------------------------------------------------------
    def client(self, srv_type: Any, name: str) -> Any:
        """The client of service ``/dvsa/<name>``: one per service, kept (dvsa_common.service)."""
        client = self._clients.get(name)
        if client is None:
            client = self._clients[name] = self.node.create_client(srv_type, name)
        return client

    def call(self, srv_type: Any, name: str, timeout: float = 15.0, **fields: Any) -> Any:
        client = self.client(srv_type, name)

        def wait(condition: Any, limit: float) -> bool:  # raises NodeStartError, naming the graph's state
            self.wait(condition, limit, f"an answer from /dvsa/{name}" if condition != client.service_is_ready
                      else f"service /dvsa/{name}")
            return True

        try:
            return service.call(client, srv_type.Request(**fields), timeout, wait)
        except service.ServiceRefused as exc:
            raise NodeStartError(f"/dvsa/{name} refused: {exc.reply.message}") from None

    @property
    def reference_publisher(self) -> Any:
        """The latched ``reference`` publisher (what :meth:`prepare` sends on)."""
        return self._reference_pub

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def prepare(self, scenario: Scenario, start: float) -> None:
        """Set the scenario's bits, its schedule (times relative to ``start``) and its reference."""
        if scenario.mode == "lockstep":
            # The plant holds at the end: every run records the same steps, whenever the stop comes.
            self.set_parameter(names.PLANT, "lockstep_end", start + scenario.duration)
        self.call(SetStiffness, names.SET_STIFFNESS, bits=scenario.bits)
        if scenario.schedule:
            self.call(ScheduleStiffness, names.SCHEDULE_STIFFNESS,
                      times=[start + t for t, _ in scenario.schedule], bits=[b for _, b in scenario.schedule])
        self._reference_pub.publish(reference_message(scenario, start))

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        if self.context.ok():
            rclpy.shutdown(context=self.context)

    def __enter__(self) -> "Supervisor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def reference_message(scenario: Scenario, start: float) -> JointTrajectory:
    msg = JointTrajectory(joint_names=list(JOINTS))
    from_ns(int(round(start * 1e9)), msg.header.stamp)
    for wp in scenario.trajectory:
        point = JointTrajectoryPoint(positions=list(wp.position), velocities=list(wp.velocity))
        point.time_from_start.sec, point.time_from_start.nanosec = divmod(int(round(wp.time * 1e9)), 1_000_000_000)
        msg.points.append(point)
    return msg


def wall_bound(sim_seconds: float) -> float:
    """A generous wall-clock bound for ``sim_seconds`` of lockstep or realtime graph time."""
    return 60.0 + 30.0 * sim_seconds


def monotonic() -> float:
    return time.monotonic()
