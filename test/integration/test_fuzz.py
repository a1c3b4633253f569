"""Seeded fuzzing of the graph's endpoints: every malformed input is refused with a reason (or ignored
as documented), nothing dies, and a lockstep run stays bit-identical to the same run without them."""
from __future__ import annotations

import string
import sys
from collections import Counter
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
from builtin_interfaces.msg import Duration
from conftest import spin_until
from dvsa_control.controller_node import ControllerNode
from dvsa_interfaces.msg import ClutchState
from dvsa_interfaces.srv import Clamp, ResetState, ScheduleStiffness, SetStiffness
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from dvsa_common import names, qos
from dvsa_sim.actuator import Actuator
from dvsa_sim.clutch import MAX_SCHEDULE_ENTRIES
from dvsa_sim.clutch_manager_node import ClutchManagerNode
from dvsa_sim.model import JOINTS, ActuatorParams
from dvsa_sim.plant_node import PlantNode
from dvsa_common.rosutil import from_ns, make_executor, to_ns

WAIT = 20.0  # wall seconds per bounded wait
DT_NS = 1_000_000
STEPS, BITS, TORQUE, SEED = 300, 5, [0.7, -0.3], 20240611
NAN, INF = float("nan"), float("inf")


class Rig:
    """A lockstep plant (+ clutch manager) or an LQR controller, and a fuzzer node, on an executor of their own.
    The fuzzer speaks torque_command and hears joint_states (plant), or the reverse (controller)."""

    def __init__(self, context: Any, manager: bool = True, controller: bool = False) -> None:
        over = lambda **kw: [Parameter(k, value=v) for k, v in kw.items()]  # noqa: E731
        self.ex, self.manager = make_executor(context), None
        self.controller = ControllerNode("lqr", context=context) if controller else None
        self.plant = None if controller else PlantNode(context=context, parameter_overrides=over(mode="lockstep", initial_bits=BITS))
        self._initial_plan = self.plant and self.plant.plant.plan
        if manager and not controller:
            self.manager = ClutchManagerNode(context=context, parameter_overrides=over(
                use_sim_time=True, initial_bits=BITS, learn_timeout=0.5))
        self.node = Node("fuzzer", namespace=names.NAMESPACE, context=context)
        self.nodes = [n for n in (self.plant, self.manager, self.controller, self.node) if n is not None]
        self.states: dict[int, tuple] = {}  # stamp -> (position, velocity, effort) heard
        self.record: Callable[[int, JointState], None] = lambda stamp, m: self.states.__setitem__(
            stamp, (tuple(m.position), tuple(m.velocity), tuple(m.effort)))
        self.answer, self.answer_until, self.answered = None, 0, 0  # answer each state (stamp < answer_until) with this
        out, hear = (names.JOINT_STATES, names.TORQUE_COMMAND) if controller else (names.TORQUE_COMMAND, names.JOINT_STATES)
        self.out = self.node.create_publisher(JointState, out, qos.STREAM)
        self.sub = self.node.create_subscription(JointState, hear, self._on_state, qos.STREAM)
        self.clutch = self.node.create_publisher(ClutchState, names.CLUTCH_STATE, qos.LATCHED)
        self.ref = self.node.create_publisher(JointTrajectory, names.REFERENCE, qos.LATCHED)
        services = ((Clamp, names.CLAMP), (ResetState, names.RESET)) if self.plant else ()
        services += ((SetStiffness, names.SET_STIFFNESS), (ScheduleStiffness, names.SCHEDULE_STIFFNESS)) if self.manager else ()
        self.clients = {srv: self.node.create_client(srv, name) for srv, name in services}
        for n in self.nodes:
            self.ex.add_node(n)

    def _on_state(self, msg: JointState) -> None:
        stamp = to_ns(msg.header.stamp)
        self.record(stamp, msg)
        if self.answer is not None and stamp < self.answer_until:
            self.send(stamp, effort=self.answer)
            self.answered += 1

    def send(self, stamp_ns: int, joint_names: list[str] | None = None, **fields: list[float]) -> None:
        msg = JointState(name=list(JOINTS) if joint_names is None else joint_names, **fields)
        from_ns(stamp_ns, msg.header.stamp)
        self.out.publish(msg)

    def call(self, srv: Any, **fields: Any) -> Any:
        future = self.clients[srv].call_async(srv.Request(**fields))
        assert spin_until(self.ex, future.done, WAIT), f"{srv.__name__} did not answer"
        return future.result()

    def ready(self, heard: bool = True) -> None:
        conds = {"out": lambda: self.out.get_subscription_count() >= 1, "sub": lambda: self.sub.get_publisher_count() >= 1,
                 "srv": lambda: all(c.service_is_ready() for c in self.clients.values()),
                 # the plant announces the state it waits on again until we have heard it
                 "state": lambda: not heard or self.plant is None or self.plant.plant.stamp_ns in self.states,
                 "mgr": lambda: self.manager is None or (self.manager.plan is not None and self.plant.plant.plan is not self._initial_plan)}
        assert spin_until(self.ex, lambda: all(c() for c in conds.values()), WAIT), {k: c() for k, c in conds.items()}

    def close(self) -> None:
        for n in self.nodes:
            getattr(n, "close", lambda: None)()
            self.ex.remove_node(n)
            n.destroy_node()
        if self.nodes:
            self.ex.shutdown(timeout_sec=1.0)
        self.nodes = []


@pytest.fixture
def rigs(ros_context):
    built: list[Rig] = []
    yield lambda **kw: built.append(Rig(ros_context, **kw)) or built[-1]
    for r in built:
        r.close()


Item = Callable[[Rig], str]  # sends one malformed input, asserts it was accounted for, returns its endpoint


def counted(endpoint: str, counter: Callable[[Rig], int], publish: Callable[[Rig], None]) -> Item:
    def run(rig: Rig) -> str:
        before = counter(rig)
        publish(rig)
        assert spin_until(rig.ex, lambda: counter(rig) == before + 1, WAIT), f"{endpoint}: not accounted for"
        return endpoint
    return run


def refused(endpoint: str, srv: Any, fields: Callable[[Rig], dict], reason: str) -> Item:
    def run(rig: Rig) -> str:
        request = fields(rig)
        reply = rig.call(srv, **request)
        shown = {k: v if np.size(v) < 9 else f"{np.size(v)} items" for k, v in request.items()}
        assert not reply.success and reason in reply.message, (endpoint, shown, reply.message)
        return endpoint
    return run


def junk_name(rng: np.random.Generator, valid: tuple[str, ...] = JOINTS) -> str:
    word = str(rng.choice(["", "Motor", "LOAD", "motor ", " load", "elbow", "None", "mötor", "load\t", "motor,load"])) if rng.random() < 0.5 else "".join(
        rng.choice(list(string.ascii_letters + string.digits + "_/ "), rng.integers(1, 12)))
    return word if word not in valid else word + "x"


def bad_torque(rng: np.random.Generator, i: int) -> tuple[list[float], list[str]]:
    v, j, joint = rng.normal(0, 5, 2).tolist(), int(rng.integers(2)), str(rng.choice(JOINTS))
    return [lambda: (v[:j] + [[NAN, INF, -INF][i % 3]] + v[j + 1:], list(JOINTS)),  # non-finite
            lambda: (rng.normal(0, 5, int(rng.choice([0, 1, 3, 4, 7]))).tolist(), list(JOINTS)),  # wrong length
            lambda: (v, [junk_name(rng), joint][:: int(rng.choice([1, -1]))]),  # an unknown joint
            lambda: (v, [joint, joint]), lambda: (v + [1.0], ["motor", "load", "load"]),  # duplicates
            lambda: ([], []), lambda: (v[:1], ["motor"]), lambda: (v + [1.0], ["motor", "load", "wrist"])][i % 8]()


def bad_reset(rng: np.random.Generator, i: int) -> tuple[list[float], list[float], str]:
    p, v, k, x = rng.normal(0, 1, 2).tolist(), rng.normal(0, 1, 2).tolist(), int(rng.integers(2)), float(rng.choice([NAN, INF, -INF]))
    return [lambda: (rng.normal(0, 1, int(rng.choice([0, 1, 3, 4]))).tolist(), v, "position must have 2"),
            lambda: (p, rng.normal(0, 1, int(rng.choice([1, 3, 5]))).tolist(), "velocity must have 2"),  # [] means zero: valid
            lambda: (p[:k] + [x] + p[k + 1:], v, "position must be finite"),
            lambda: (p, v[:k] + [x] + v[k + 1:], "velocity must be finite")][i % 4]()


def plant_items(rng: np.random.Generator) -> list[Item]:
    rejected = lambda r: r.plant.rejected  # noqa: E731
    now = lambda r: r.plant.plant.stamp_ns  # noqa: E731  the stamp waited for: a bad command that slipped through would step
    items = [counted("torque_command", rejected, lambda r, a=bad_torque(rng, i): r.send(now(r), a[1], effort=a[0]))
             for i in range(80)]
    for _ in range(20):  # valid torques stamped for another step: stale, ignored (documented, counted in plant.stale)
        off = int(rng.integers(1, 10**12)) * int(rng.choice([1, -1]))
        items.append(counted("torque_command (stale)", lambda r: r.plant.plant.stale,
                             lambda r, o=off: r.send(now(r) + o if now(r) + o > 0 else now(r) - o, effort=TORQUE)))
    far = [from_ns(10**10), from_ns(2 * 10**10)]
    for i in range(30):
        bad = int(rng.integers(8, 256))
        msg = [ClutchState(bits=bad),
               ClutchState(bits=BITS, schedule_stamps=far[:1], schedule_bits=[bad]),
               ClutchState(bits=BITS, schedule_stamps=far, schedule_bits=[BITS]),  # do not pair up
               ClutchState(bits=BITS, schedule_stamps=far[::-1], schedule_bits=[BITS, BITS]),  # unsorted
               ClutchState(bits=BITS, schedule_stamps=far[:1] * 2, schedule_bits=[BITS, BITS])][i % 5]  # repeated
        items.append(counted("clutch_state", rejected, lambda r, m=msg: r.clutch.publish(m)))
    items += [refused("set_stiffness", SetStiffness, lambda r, b=int(b): {"bits": b}, "0..7") for b in range(8, 256)]
    items += schedule_items(rng)
    items += [refused("clamp", Clamp, lambda r, j=junk_name(rng, ("motor", "load", "none")): {"joint": j}, "unknown joint")
              for _ in range(20)]
    items += [refused("reset", ResetState, lambda r, c=c: {"position": c[0], "velocity": c[1]}, c[2])
              for c in (bad_reset(rng, i) for i in range(32))]
    return items


def schedule_items(rng: np.random.Generator) -> list[Item]:
    def sched(make: Callable[[float], tuple], reason: str) -> Item:  # make(now) -> (times, bits)
        return refused("schedule_stiffness", ScheduleStiffness, lambda r: dict(zip(("times", "bits"), make(r.manager._now()))), reason)

    later = lambda now, n: (now + 1.0 + np.cumsum(rng.uniform(1e-3, 1.0, n))).tolist()  # noqa: E731  n future times
    bits = lambda n: rng.integers(0, 8, n).tolist()  # noqa: E731
    items = []
    for _ in range(12):  # a pair out of order, or a repeated time
        n = int(rng.integers(2, 30))
        t, i = later(0.0, n), int(rng.integers(n - 1))
        t[i + 1] = t[i] if rng.random() < 0.3 else t[i] - rng.uniform(0, 1)
        items.append(sched(lambda now, t=t, n=n: ([now + x for x in t], bits(n)), "strictly increasing"))
    items += [sched(lambda now, n=n: (later(now, n), bits(n)), f"at most {MAX_SCHEDULE_ENTRIES}")
              for n in (10**5, 10**5, MAX_SCHEDULE_ENTRIES + 1)]
    items += [sched(lambda now: ([-rng.uniform(1e-6, 1e3) if now <= 0 or rng.random() < 0.5  # first switch before now
                                  else rng.uniform(0, now) * 0.999, now + 5.0], bits(2)), "in the past") for _ in range(8)]
    items += [sched(lambda now, v=v: ([now + 1.0, v], bits(2)), "not finite") for v in (NAN, INF, -INF, NAN)]
    items += [sched(lambda now: (later(now, 3), [1, int(rng.integers(8, 256)), 2]), "0..7") for _ in range(6)]
    items += [sched(lambda now, n=n, m=m: (later(now, n), bits(m)), "pair up") for n, m in ((2, 1), (1, 3), (5, 0))]
    items.append(sched(lambda now: ([], []), "empty"))  # and below: later than builtin_interfaces/Time can carry
    return items + [sched(lambda now, t=t: ([now + 1.0, t], bits(2)), "clock's range") for t in (2.0**31, 1e12, 1e300)]


def bad_reference(rng: np.random.Generator, i: int) -> JointTrajectory:
    n, j, bad_names = int(rng.integers(2, 8)), int(rng.integers(2)), [["motor", "motor"], ["load", "load"], ["load", "motor", "x"], ["motor"]]
    t, p, v, w = np.cumsum(rng.uniform(0.01, 0.5, n)), rng.normal(0, 0.2, (n, 2)), rng.normal(0, 1, (n, 2)), int(rng.integers(1, n))
    put = lambda a, at, x: (b := np.array(a, dtype=a.dtype), b.__setitem__(at, x))[0]  # noqa: E731  a copy with a[at] = x
    jn = bad_names[i % 4]
    return trajectory(*[
        lambda: (put(t, w, t[w - 1] - rng.choice([0.0, rng.uniform(1e-3, 1.0)])), p, JOINTS, None),  # repeated/decreasing time
        lambda: (put(t, 0, -rng.uniform(1e-3, 5.0)), p, JOINTS, None),  # negative time
        lambda: (t, put(p, (w, j), NAN), JOINTS, None), lambda: (t, put(p, (w, j), rng.choice([INF, -INF])), JOINTS, None),
        lambda: (t, p, JOINTS, put(v, (w, j), NAN)),
        lambda: (t, p, [junk_name(rng), JOINTS[j]][:: 2 * j - 1], None),  # an unknown joint
        lambda: (t, np.hstack([p, p])[:, : len(jn)], jn, None),  # a duplicate, extra or missing joint
        lambda: ([], [], JOINTS, None), lambda: (t, p, [], None),  # no points, no joint names
        lambda: (t, [list(r) + [0.0] * (k == w) for k, r in enumerate(p.tolist())], JOINTS, None),  # a row too wide
        lambda: (t, np.tile([[1e308, -1e308], [-1e308, 1e308]], (n, 1))[:n], JOINTS, None),  # cubic overflows
    ][i % 11]())


def trajectory(times: list[float], positions: list, joint_names: Any = JOINTS, velocities: list | None = None) -> JointTrajectory:
    msg = JointTrajectory(joint_names=list(joint_names))
    for i, (t, p) in enumerate(zip(times, positions)):
        sec, nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)
        msg.points.append(JointTrajectoryPoint(positions=[float(x) for x in p], time_from_start=Duration(sec=sec, nanosec=nanosec),
                                               velocities=[] if velocities is None else [float(x) for x in velocities[i]]))
    return msg


def controller_items(rng: np.random.Generator) -> list[Item]:
    items = [counted("reference", lambda r: r.controller.refused_references, lambda r, m=bad_reference(rng, i): r.ref.publish(m))
             for i in range(66)]  # and below: bits > 7 used to kill the controller on its next joint state
    return items + [counted("clutch_state (controller)", lambda r: r.controller.refused_clutch_states,
                            lambda r, m=ClutchState(bits=int(rng.integers(8, 256))): r.clutch.publish(m)) for _ in range(10)]


def drive_plant(rig: Rig, steps: int, torque: list[float], fuzz: dict[int, list[Item]] = {}) -> Counter:  # noqa: B006
    """Answer each waiting state with ``torque``; before answering step k, send fuzz[k] (each accounted for)."""
    rig.ready()
    tried: Counter = Counter()
    for k in range(steps):
        tried.update(run(rig) for run in fuzz.get(k, ()))
        assert rig.plant.actuator.step_count == k, "a malformed input stepped the plant"
        rig.send(k * DT_NS, effort=torque)
        assert spin_until(rig.ex, lambda: rig.plant.actuator.step_count == k + 1, WAIT), f"step {k}"
    assert spin_until(rig.ex, lambda: all(k * DT_NS in rig.states for k in range(steps + 1)), WAIT)
    return tried


def drive_controller(rig: Rig, steps: int, fuzz: dict[int, list[Item]] = {}) -> Counter:  # noqa: B006
    """Close the loop through a local Actuator; fuzz[k] is sent after the torque of step k came back."""
    c = rig.controller
    rig.clutch.publish(ClutchState(bits=BITS))
    rig.ref.publish(trajectory([0.0, 0.2], [[0.0, 0.0], [0.1, 0.05]]))  # stamp 0: starts at the first state
    rig.ready()
    assert spin_until(rig.ex, lambda: c.loop.plan is not None and c.loop.holder.trajectory is not None, WAIT)
    act, tried = Actuator(ActuatorParams(), 1e-3, bits=BITS), Counter()  # the controller's default physics
    for k in range(steps):
        s = act.snapshot()
        rig.send(k * DT_NS, position=list(s.position), velocity=list(s.velocity))
        assert spin_until(rig.ex, lambda: k * DT_NS in rig.states, WAIT), f"no torque for step {k}"
        tried.update(run(rig) for run in fuzz.get(k, ()))
        act.step(rig.states[k * DT_NS][2])
    return tried


def clean_then_fuzzed(rigs: Any, capfd: Any, drive: Callable[..., Counter], items: list[Item], rng: np.random.Generator,
                      **kw: Any) -> tuple[Rig, Rig, Counter]:
    """The same lockstep run twice, the second with ``items`` spread over its steps; prints the count table."""
    clean = rigs(**kw)
    drive(clean, STEPS)
    clean.close()
    fuzz: dict[int, list[Item]] = {}
    for i in rng.permutation(len(items)):
        fuzz.setdefault(int(rng.integers(STEPS)), []).append(items[i])
    fuzzed = rigs(**kw)
    tried = drive(fuzzed, STEPS, fuzz=fuzz)
    rows = [f"{'endpoint':<28}{'malformed inputs':>18}"] + [f"{e:<28}{n:>18}" for e, n in sorted(tried.items())]
    with capfd.disabled():
        print("\n" + "\n".join(rows + [f"{'total':<28}{sum(tried.values()):>18}"]))
    assert sum(tried.values()) == len(items)
    return clean, fuzzed, tried


def test_malformed_plant_and_clutch_inputs_are_refused_and_the_lockstep_run_is_bit_identical(rigs, capfd):
    rng = np.random.default_rng(SEED)
    drive = lambda rig, steps, fuzz={}: drive_plant(rig, steps, TORQUE, fuzz)  # noqa: E731, B006
    clean, fuzzed, tried = clean_then_fuzzed(rigs, capfd, drive, plant_items(rng), rng)
    p, a, a0 = fuzzed.plant, fuzzed.plant.actuator, clean.plant.actuator
    assert sum(tried.values()) >= 200 and (clean.plant.rejected, clean.plant.plant.stale) == (0, 0)
    assert p.rejected == tried["torque_command"] + tried["clutch_state"]  # each counted, once
    assert p.plant.stale == tried["torque_command (stale)"]
    assert fuzzed.states == clean.states  # every published state, by stamp, exactly
    assert (a.snapshot(), a.q.tobytes(), a.phi.tobytes()) == (a0.snapshot(), a0.q.tobytes(), a0.phi.tobytes())
    assert p.plant.plan.bits == a.bits == fuzzed.manager.plan.bits == BITS and not p.plant.plan.schedule
    assert fuzzed.call(SetStiffness, bits=BITS).success and fuzzed.call(Clamp, joint="none").success  # all alive


def test_malformed_references_are_refused_and_the_controller_output_is_unchanged(rigs, capfd):
    rng = np.random.default_rng(SEED + 1)
    clean, fuzzed, tried = clean_then_fuzzed(rigs, capfd, drive_controller, controller_items(rng), rng, controller=True)
    assert (clean.controller.refused_references, fuzzed.controller.refused_references) == (0, tried["reference"])
    assert fuzzed.controller.refused_clutch_states == tried["clutch_state (controller)"]
    assert fuzzed.controller.loop.plan.bits == BITS
    assert len(clean.states) == STEPS and fuzzed.states == clean.states  # every torque, exactly


def test_huge_finite_torques_are_saturated_to_the_torque_limit(rigs):
    rig = rigs(manager=False)
    limit = rig.plant.actuator.params.torque_limit
    drive_plant(rig, 20, [1e300, -sys.float_info.max])
    assert rig.plant.rejected == 0 and all(rig.states[k * DT_NS][2] == (limit, -limit) for k in range(1, 21))
    ref = Actuator(rig.plant.actuator.params, rig.plant.actuator.dt, bits=BITS)
    assert all(ref.step([limit, -limit]).tolist() == [limit, -limit] for _ in range(20))
    assert rig.plant.actuator.q.tobytes() == ref.q.tobytes()  # saturating is all a huge torque does
    for u in ([1e300, 1e300], [-1e300, 5e299], [sys.float_info.max, -sys.float_info.max], [1e36, -35.0000001]):
        assert Actuator(rig.plant.actuator.params).step(u).tolist() == [float(np.sign(x)) * limit for x in u]


def test_a_flood_of_stale_commands_neither_stalls_the_plant_nor_grows_memory(rigs):
    rig = rigs(manager=False)
    p, rss_mb = rig.plant, lambda: int(Path("/proc/self/status").read_text().split("VmRSS:")[1].split()[0]) / 1024
    # Keep nothing per state (so RSS measures the graph); the plant answers each with TORQUE up to answer_until.
    rig.record, rig.answer, rig.answer_until = lambda stamp, msg: None, TORQUE, 500 * DT_NS
    flood = rig.node.create_publisher(JointState, names.TORQUE_COMMAND, qos.COMMAND)
    rig.ready(heard=False)
    assert spin_until(rig.ex, lambda: p.actuator.step_count == 500 and flood.get_subscription_count(), WAIT)
    before, rig.answer_until = rss_mb(), 10**9 * DT_NS
    msg = JointState(name=list(JOINTS), effort=[5.0, -5.0])
    for i in range(10_000):
        from_ns(10**15 + 7 + i, msg.header.stamp)  # never a step's stamp: stale
        flood.publish(msg)
        if i % 500 == 499:  # more than the plant's command queue (100) between two spins
            s = p.actuator.step_count
            assert spin_until(rig.ex, lambda: p.actuator.step_count > s, WAIT), "plant stalled in the flood"
    stop = p.actuator.step_count + 500
    rig.answer_until = stop * DT_NS
    assert spin_until(rig.ex, lambda: p.actuator.step_count == stop, WAIT)
    grown = rss_mb() - before
    flooded = p.plant.stale - (rig.answered - stop)  # a re-announced state is answered twice: the second answer is stale
    print(f"\nflood: {flooded} of 10000 stale commands seen, {stop} steps, VmRSS grew {grown:.1f} MB")
    model = Actuator(p.actuator.params, p.actuator.dt, bits=BITS)
    assert all(model.step(TORQUE).tolist() == TORQUE for _ in range(stop))
    assert p.rejected == 0 and 0 < flooded <= 10_000
    assert p.actuator.q.tobytes() == model.q.tobytes()  # every step had TORQUE, never a flooded one or zero
    assert grown < 20.0
