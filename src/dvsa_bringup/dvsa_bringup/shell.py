"""``dvsa`` verbs on a running graph: stiffness, clamp, release, reset, reference, state, diagnostics,
record, bag info (README, "Driving a running graph from the shell").

Each verb talks to whatever graph is on the domain (``dvsa up``, nodes started by hand, another
host with ``--network``) through a :class:`~dvsa_bringup.supervisor.Supervisor` of its own (node
``/dvsa/dvsa_cli_<pid>``): the calls and the latched ``reference`` publisher of ``dvsa scenario``.
Whatever a verb needs (a service, a topic, a controller) is waited for at most ``--timeout``
seconds; then it stops with :class:`~.verbs.NoGraph`, naming the domain and what it waited for.
Exit codes: :data:`~.verbs.EXIT_DONE` 0, refused 1 (the node's reason is printed), usage 2, no graph 3.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from dvsa_interfaces.msg import ActuatorState
from dvsa_interfaces.srv import Clamp, ResetState, ScheduleStiffness, SetStiffness
from rclpy.duration import Duration
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from dvsa_common import names, qos, service
from dvsa_common.config import default_parameter_file
from dvsa_common.rosutil import keep_dds_local, run_node, take_newest

from . import verbs
from .bag import COMPRESSIONS, STORAGES, bag_info
from .errors import BagError, RunFolderError
from .graph import dds_environment
from .recorder_node import RecorderNode
from .runs import resolve_output
from .supervisor import Supervisor

VERBS = ("stiffness", "clamp", "release", "reset", "reference", "state", "diagnostics", "record", "bag")
DEFAULT_TIMEOUT = 5.0  # s: discovery on a loaded 2-core host took up to 3 s here
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw's node name of an endpoint whose node is not discovered yet
DESIRED_GRACE = 2.0  # s: how long `dvsa state` waits for controller/desired with no sign of a controller
FOLLOW_HEADER_EVERY = 25  # rows of ``state --follow`` between repeated headers
DIAGNOSTICS_PERIOD = 1.2  # s: a little more than the nodes' 1 s between statuses


def add_runs_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--runs", type=Path, default=Path("runs"), help="folder for run outputs (default: ./runs)")


def add_compression_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--compression", choices=tuple(COMPRESSIONS), default=None,
                   help="the recorder's MCAP chunk compression (default: config/dvsa.yaml's, none): "
                        + "; ".join(f"{c.name}: {c.meaning}" for c in COMPRESSIONS.values()))


def graph_options(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT, metavar="S",
                   help=f"wait at most S wall seconds for the graph (default {DEFAULT_TIMEOUT:g})")
    p.add_argument("--network", action="store_true",
                   help="discover beyond this host (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET)")
    return p


def add_parsers(sub: Any) -> None:
    """The verbs as subcommands of ``dvsa`` (``sub``: argparse's subparsers)."""
    def verb(parent: Any, name: str, text: str, graph: bool = True) -> argparse.ArgumentParser:
        p = parent.add_parser(name, help=text, description=text)
        return graph_options(p) if graph else p

    stiffness = verb(sub, "stiffness", "set the stiffness now, or schedule switches", graph=False)
    actions = stiffness.add_subparsers(dest="action", required=True)
    verb(actions, "set", "engage these springs on the next plant step (cancels scheduled switches)").add_argument(
        "bits", type=int, help="0..7: bit n engages spring n (stiffness 2^n K0)")
    sc = verb(actions, "schedule", "switch at these graph times (replaces the schedule)")
    sc.add_argument("switches", nargs="+", metavar="BITS@TIME", help="e.g. 7@2.5: bits 7 at 2.5 s")
    sc.add_argument("--relative", action="store_true",
                    help="TIME is seconds of graph time from now (realtime: the system clock; lockstep: the "
                         "newest state)")
    verb(sub, "clamp", "hold a joint at its angle with zero velocity").add_argument(
        "joint", help="motor or load (the plant refuses anything else)")
    verb(sub, "release", "release the clamped joint")
    rs = verb(sub, "reset", "place the joints at these angles, engaged springs at rest")
    rs.add_argument("--to", type=float, nargs=2, default=(0.0, 0.0), metavar=("MOTOR_DEG", "LOAD_DEG"),
                    help="angles [deg] (default 0 0)")
    rs.add_argument("--velocity", type=float, nargs=2, default=None, metavar=("MOTOR_DEG_S", "LOAD_DEG_S"),
                    help="velocities [deg/s] (default 0 0)")
    rf = verb(sub, "reference", "send the controllers a reference: a cubic to angles, or a JointTrajectory file")
    rf.add_argument("file", nargs="?", default=None,
                    help="a trajectory_msgs/JointTrajectory in YAML, as ros2 topic pub takes it (rad; - reads stdin)")
    rf.add_argument("--to", type=float, nargs=2, metavar=("MOTOR_DEG", "LOAD_DEG"), help="target angles [deg]")
    rf.add_argument("--over", type=float, default=None, metavar="S", help="with --to: the move's duration [s]")
    for name, text in (("state", "show the newest joint_states, actuator_state and controller/desired"),
                       ("diagnostics", "show every node's newest /diagnostics status")):
        p = verb(sub, name, text)
        p.add_argument("--follow", action="store_true", help="keep showing until Ctrl-C")
        p.add_argument("--count", type=int, default=None, metavar="N", help="with --follow: stop after N updates")
        if name == "state":
            p.add_argument("--rate", type=float, default=2.0, metavar="HZ",
                           help="--follow: rows per second at most (default 2)")
    rec = verb(sub, "record", "record every graph topic into a new bag until Ctrl-C (or --duration)")
    rec.add_argument("--output", type=Path, default=None, metavar="DIR",
                     help="the new bag folder (default: <runs>/<UTC time>_record/bag)")
    rec.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S wall seconds")
    rec.add_argument("--storage", default="mcap", choices=tuple(STORAGES), help="the recorder's storage (default mcap)")
    add_compression_option(rec)
    bag = verb(sub, "bag", "inspect a bag", graph=False)
    verb(bag.add_subparsers(dest="action", required=True), "info",
         "files, storage, duration, topics with types and counts (as ros2 bag info)", graph=False).add_argument(
        "bag", type=Path, help="a bag folder, a run folder holding bag/, or its .mcap/.db3 file")


class GraphClient:
    """dvsa's node on someone else's graph, for one verb: every wait bounded by ``timeout`` [wall s]."""

    def __init__(self, timeout: float, network: bool) -> None:
        self.timeout, self.network = timeout, network
        self.sup = Supervisor(None, name=f"dvsa_cli_{os.getpid()}", network=network)
        self.node = self.sup.node

    def until(self, condition: Callable[[], bool], timeout: float | None = None) -> bool:
        """Spin until ``condition()`` (True) or ``timeout`` passed (False); dvsa_common.service's ``wait``."""
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not condition():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.sup.spin(min(0.05, left))
        return True

    def need(self, condition: Callable[[], bool], what: str) -> None:
        """Wait for ``condition()``; NoGraph naming ``what`` if it does not hold within the timeout."""
        if not self.until(condition):
            raise self.missing(what)

    def missing(self, what: str) -> verbs.NoGraph:
        return verbs.no_graph(what, self.timeout, os.environ.get("ROS_DOMAIN_ID", "0"),
                              dds_environment(self.network)["ROS_AUTOMATIC_DISCOVERY_RANGE"])

    def call(self, srv_type: Any, name: str, **fields: Any) -> Any:
        """The answer of ``/dvsa/<name>``; Refused with the node's reason, NoGraph if nobody serves it."""
        full = f"{names.NAMESPACE}/{name}"
        request = srv_type.Request(**fields)
        try:
            return service.call(self.sup.client(srv_type, name), request, self.timeout, self.until, name=full)
        except service.ServiceRefused as exc:
            raise verbs.Refused(f"{full}: {exc.reply.message}") from None
        except service.ServiceUnavailable:
            raise self.missing(f"service {full}") from None
        except service.ServiceTimeout as exc:
            raise verbs.NoGraph(str(exc)) from None

    def newest(self, topic: str, msg_type: type) -> Callable[[], Any]:
        """Subscribe to ``topic``; returns a function giving its newest message (None before any).

        Raw, and what waits in the DDS queue is taken first (``take_newest``): the newest even when the
        executor is behind (a lockstep graph outruns this node's callbacks); only that one is deserialized."""
        newest = [b""]

        def keep(data: bytes) -> None:
            newest[0] = data

        sub = self.node.create_subscription(msg_type, topic, keep, qos.STREAM, raw=True)

        def get() -> Any:
            if newest[0]:
                newest[0], _ = take_newest(sub, newest[0])
            return deserialize_message(newest[0], msg_type) if newest[0] else None

        return get

    @staticmethod
    def node_names(endpoints: Any) -> set[str]:
        """The full names of the nodes of ``endpoints`` (TopicEndpointInfo), e.g. ``/dvsa/plant``.

        Until a node's discovery info arrives its endpoints carry placeholder names: left out."""
        return {f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in endpoints if i.node_name != UNKNOWN_NODE}

    def close(self) -> None:
        """End the node (idempotent)."""
        if self.sup is not None:
            self.sup.close()
            self.sup = None  # type: ignore[assignment]


def _say(text: str) -> None:
    print(text, flush=True)


def set_stiffness(graph: GraphClient, bits: int) -> None:
    reply = graph.call(SetStiffness, names.SET_STIFFNESS, bits=bits)
    _say(f"{names.NAMESPACE}/{names.SET_STIFFNESS}: {reply.message}")


def schedule_stiffness(graph: GraphClient, switches: Sequence[str], relative: bool) -> None:
    now = None
    if relative:
        # "Now" is when the request can go out: the clutch manager's service found first (a fresh
        # process may take most of a second to discover it on a loaded host).
        client = graph.sup.client(ScheduleStiffness, names.SCHEDULE_STIFFNESS)
        graph.need(client.service_is_ready, f"service {names.NAMESPACE}/{names.SCHEDULE_STIFFNESS}")
        plant = graph.newest(names.ACTUATOR_STATE, ActuatorState)
        graph.need(lambda: plant() is not None, f"topic {names.NAMESPACE}/{names.ACTUATOR_STATE} "
                   "(the plant's state: which clock the graph runs on)")
        now = verbs.graph_now(verbs.stamp_ns(plant()) * 1e-9, time.time())
    times, bits = verbs.schedule(switches, now)
    reply = graph.call(ScheduleStiffness, names.SCHEDULE_STIFFNESS, times=times, bits=bits)
    since = f" (graph time now {verbs.format_stamp(int(round(now * 1e9)))})" if now is not None else ""
    _say(f"{names.NAMESPACE}/{names.SCHEDULE_STIFFNESS}: {reply.message}{since}")


def clamp(graph: GraphClient, joint: str) -> None:
    reply = graph.call(Clamp, names.CLAMP, joint=joint)
    _say(f"{names.NAMESPACE}/{names.CLAMP}: {reply.message}")


def reset(graph: GraphClient, position: list[float], velocity: list[float]) -> None:
    reply = graph.call(ResetState, names.RESET, position=position, velocity=velocity)
    _say(f"{names.NAMESPACE}/{names.RESET}: {reply.message}")


def reference_message(traj: verbs.Trajectory) -> JointTrajectory:
    msg = JointTrajectory(joint_names=list(traj.joint_names))
    msg.header.stamp.sec, msg.header.stamp.nanosec = traj.header.stamp.sec, traj.header.stamp.nanosec
    for p in traj.points:
        point = JointTrajectoryPoint(positions=list(p.positions), velocities=list(p.velocities))
        point.time_from_start.sec, point.time_from_start.nanosec = p.time_from_start.sec, p.time_from_start.nanosec
        msg.points.append(point)
    return msg


def read_trajectory(args: argparse.Namespace) -> verbs.Trajectory:
    if (args.file is None) == (args.to is None):
        raise verbs.VerbUsageError("give either --to MOTOR_DEG LOAD_DEG --over S, or a JointTrajectory YAML file")
    if args.to is not None:
        if args.over is None:
            raise verbs.VerbUsageError("--to needs --over S (the move's duration)")
        return verbs.move_to(*args.to, args.over)
    if args.over is not None:
        raise verbs.VerbUsageError("--over goes with --to; a file gives its own times")
    return verbs.trajectory_text(sys.stdin.read(), "stdin") if args.file == "-" else verbs.trajectory_file(args.file)


def reference(graph: GraphClient, traj: verbs.Trajectory) -> None:
    """Send ``traj`` once the controllers matched the latched publisher, and wait for their acknowledgement."""
    topic = f"{names.NAMESPACE}/{names.REFERENCE}"
    pub = graph.sup.reference_publisher

    def controllers() -> list[str]:
        # A controller: subscribes reference and publishes torque_command (the recorder only subscribes).
        subscribers = graph.node_names(graph.node.get_subscriptions_info_by_topic(topic))
        return sorted(subscribers & graph.node_names(
            graph.node.get_publishers_info_by_topic(f"{names.NAMESPACE}/{names.TORQUE_COMMAND}")))

    graph.need(lambda: bool(controllers()) and pub.get_subscription_count() >= graph.node.count_subscribers(topic),
               f"a controller on {topic} (a node subscribing it and publishing {names.NAMESPACE}/"
               f"{names.TORQUE_COMMAND})")
    pub.publish(reference_message(traj))
    if not pub.wait_for_all_acked(Duration(nanoseconds=int(graph.timeout * 1e9))):
        raise verbs.NoGraph(f"the reference was not acknowledged by every subscriber of {topic} "
                            f"within {graph.timeout:g} s")
    _say(f"reference sent to {', '.join(controllers())}: {traj.describe()}")


def state(graph: GraphClient, args: argparse.Namespace) -> None:
    joints = graph.newest(names.JOINT_STATES, JointState)
    plant = graph.newest(names.ACTUATOR_STATE, ActuatorState)
    desired = graph.newest(names.DESIRED, JointState)
    graph.need(lambda: joints() is not None and plant() is not None,
               f"topics {names.NAMESPACE}/{names.JOINT_STATES} and {names.NAMESPACE}/{names.ACTUATOR_STATE} "
               "(the plant)")
    # Wait for the controller's desired values while there is a sign of one (a desired publisher seen, or
    # commands reaching the plant); without any sign past a grace (discovery of the controller may come
    # after the plant's), show the state without them.
    grace = time.monotonic() + min(DESIRED_GRACE, graph.timeout)
    graph.until(lambda: desired() is not None or (
        time.monotonic() > grace and plant().watchdog_tripped
        and not graph.node.count_publishers(f"{names.NAMESPACE}/{names.DESIRED}")))
    if not args.follow:
        _say(verbs.state_text(joints(), plant(), desired()))
        return
    rows, last = 0, None
    while args.count is None or rows < args.count:
        js = joints()
        if verbs.stamp_ns(js) != last:  # a held lockstep graph: no repeated rows
            if rows % FOLLOW_HEADER_EVERY == 0:
                _say(verbs.STATE_HEADER)
            _say(verbs.state_row(js, plant(), desired()))
            rows, last = rows + 1, verbs.stamp_ns(js)
        graph.sup.spin(1.0 / args.rate)


def diagnostics(graph: GraphClient, args: argparse.Namespace) -> None:
    graph.need(lambda: bool(graph.sup.diagnostics),
               f"topic {names.DIAGNOSTICS} (the plant and the controllers publish it once a second)")

    def everyone() -> bool:  # a status from every node seen publishing /diagnostics (its name is the node's)
        publishers = graph.node_names(graph.node.get_publishers_info_by_topic(names.DIAGNOSTICS))
        return publishers <= set(graph.sup.diagnostics)

    shown = 0
    while True:
        graph.sup.spin(DIAGNOSTICS_PERIOD)  # one status from each node at 1 Hz
        graph.until(everyone)  # a loaded host delays some (bounded by --timeout; then who has reported)
        _say(verbs.diagnostics_text(graph.sup.diagnostics))
        shown += 1
        if not args.follow or (args.count is not None and shown >= args.count):
            return
        _say("")


def record(graph: GraphClient, args: argparse.Namespace) -> None:
    """The recorder node (the graph's own, in this process) into a new bag until Ctrl-C or ``--duration``."""
    graph.need(lambda: graph.node.count_publishers(f"{names.NAMESPACE}/{names.JOINT_STATES}") > 0,
               f"a publisher of {names.NAMESPACE}/{names.JOINT_STATES} (the plant)")
    graph.close()  # the recorder gets the process's default context (run_node)
    try:
        bag = resolve_output(str(args.output or ""), str(args.runs), "record")
    except (BagError, RunFolderError) as exc:
        raise verbs.VerbUsageError(str(exc)) from None
    if args.network:  # rcl reads it at init, in run_node
        os.environ.update(dds_environment(network=True))
    end: list[float] = []

    def recorder() -> RecorderNode:
        # As dvsa up starts its recorder: config/dvsa.yaml's parameters, then this verb's.
        chosen = {"output": bag, "storage": args.storage}
        if args.compression is not None:
            chosen["compression"] = args.compression
        node = RecorderNode(cli_args=["--ros-args", "-r", f"__node:=dvsa_record_{os.getpid()}",
                                      "--params-file", str(default_parameter_file()),
                                      *(a for k, v in chosen.items() for a in ("-p", f"{k}:={v}"))])
        made.append(node)
        compression = node.get_parameter("compression").value
        _say(f"recording to {bag} ({args.storage}, compression {compression}); "
             + (f"{args.duration:g} s" if args.duration else "Ctrl-C stops"))
        return node

    made: list[RecorderNode] = []

    def done() -> bool:
        # --duration counts from when this recorder sees the plant's joint_states publisher: a fresh
        # process may take a second to discover it, and those seconds would be missing from the bag.
        if not end and made and made[0].count_publishers(f"{names.NAMESPACE}/{names.JOINT_STATES}") > 0:
            end.append(time.monotonic() + (args.duration if args.duration is not None else float("inf")))
        return bool(end) and time.monotonic() >= end[0]

    code = run_node(recorder, ["dvsa"], until=done)
    if code != 0:
        raise verbs.Refused(f"the recorder stopped with code {code} (its error is above)")
    _say(verbs.bag_info_text(bag_info(bag)))


def prepare(args: argparse.Namespace) -> Callable[[GraphClient], None]:
    """Check ``args`` without ROS (VerbUsageError, or Refused for a reference the controllers would refuse);
    the verb, to run with a client of the graph."""
    if not args.timeout > 0:
        raise verbs.VerbUsageError(f"--timeout {args.timeout:g}: must be > 0 s")
    command = args.command
    if command == "stiffness" and args.action == "set":
        bits = verbs.check_bits_field(args.bits)
        return lambda graph: set_stiffness(graph, bits)
    if command == "stiffness":
        verbs.schedule(args.switches)  # a malformed switch is refused before any wait
        return lambda graph: schedule_stiffness(graph, args.switches, args.relative)
    if command in ("clamp", "release"):
        joint = args.joint if command == "clamp" else "none"
        return lambda graph: clamp(graph, joint)
    if command == "reset":
        position = [math.radians(a) for a in args.to]
        velocity = [math.radians(v) for v in args.velocity] if args.velocity is not None else []
        return lambda graph: reset(graph, position, velocity)
    if command == "reference":
        traj = read_trajectory(args)
        traj.check()  # the controllers' own rule
        return lambda graph: reference(graph, traj)
    if command == "state":
        if args.follow and not args.rate > 0:
            raise verbs.VerbUsageError(f"--rate {args.rate:g}: must be > 0 Hz")
        return lambda graph: state(graph, args)
    if command == "diagnostics":
        return lambda graph: diagnostics(graph, args)
    if command == "record":
        if args.output is not None and args.output.exists():
            raise verbs.VerbUsageError(f"--output {args.output} exists already: a bag is never overwritten")
        if args.duration is not None and not args.duration > 0:
            raise verbs.VerbUsageError(f"--duration {args.duration:g}: must be > 0 s")
        return lambda graph: record(graph, args)
    raise verbs.VerbUsageError(f"unknown verb {command!r}; valid: {', '.join(VERBS)}")


def run(args: argparse.Namespace) -> int:
    """Run the verb ``args.command``; print what happened; its exit code."""
    label = " ".join(filter(None, (args.command, getattr(args, "action", None))))
    client = None
    try:
        if args.command == "bag":
            try:
                _say(verbs.bag_info_text(bag_info(args.bag)))
            except BagError as exc:
                raise verbs.VerbUsageError(str(exc)) from None
            return verbs.EXIT_DONE
        verb = prepare(args)
        client = GraphClient(args.timeout, args.network)
        verb(client)
        return verbs.EXIT_DONE
    except verbs.VerbError as exc:
        print(f"dvsa {label}: {'refused' if isinstance(exc, verbs.Refused) else 'error'}: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:  # Ctrl-C ends a --follow (or a record): that is how one stops it
        return verbs.EXIT_DONE
    except BrokenPipeError:  # `dvsa state --follow | head`
        sys.stderr.close()
        return verbs.EXIT_DONE
    finally:
        if client is not None:
            client.close()


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dvsa", description="verbs on a running dvsa graph")
    add_runs_option(p)
    add_parsers(p.add_subparsers(dest="command", required=True))
    return p


def is_verb(argv: Sequence[str]) -> bool:
    """Whether ``argv`` (after the program name) names a verb, past the global ``--runs DIR``."""
    args = list(argv)
    while args and args[0].startswith("--runs"):
        args = args[1 if "=" in args[0] else 2:]
    return bool(args) and args[0] in VERBS


def main(argv: Sequence[str] | None = None) -> int:
    keep_dds_local()
    return run(parser().parse_args(argv))
