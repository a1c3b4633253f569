"""Plant benchmark: realtime rate, jitter and loss across processes; lockstep steps per second.

Prints each figure with its target and writes JSON (``--json``). The host stalls, so a bare Python
loop sleeping to absolute 1 ms deadlines runs in its own process during the realtime part and its
inter-tick p99 is printed beside the plant's (the ratio is what we control).

    .venv/bin/python bench/bench_plant.py [--seconds 30] [--json bench/results/plant.json]
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(20 + os.getpid() % 80))

import rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from dvsa_common import names, qos  # noqa: E402
from dvsa_sim.plant_node import PlantNode  # noqa: E402
from dvsa_common.rosutil import make_executor, to_ns  # noqa: E402

from _common import bare_loop_gaps, gaps_ms, print_rows, start_bare_loop, write_json  # noqa: E402

BIN = Path(sys.executable).parent
def stop_plant_and_listener(plant: subprocess.Popen, ex, node: Node, ctx) -> None:
    """Ctrl-C the plant process, then tear down this process's node and context."""
    plant.send_signal(signal.SIGINT)
    plant.wait(timeout=10)
    ex.shutdown(timeout_sec=1)
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def realtime(seconds: float) -> dict:
    bare = start_bare_loop(seconds)
    plant = subprocess.Popen([str(BIN / "plant"), "--ros-args", "-p", "mode:=realtime"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("bench_listener", namespace=names.NAMESPACE, context=ctx)
    arrivals: list[float] = []
    stamps: list[int] = []

    def on_joint(msg: JointState) -> None:
        arrivals.append(time.monotonic())
        stamps.append(to_ns(msg.header.stamp))

    node.create_subscription(JointState, names.JOINT_STATES, on_joint, qos.STREAM)
    ex = make_executor(ctx)
    ex.add_node(node)
    try:
        deadline = time.monotonic() + 30
        while not arrivals and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        start = time.monotonic()
        while time.monotonic() - start < seconds:
            ex.spin_once(timeout_sec=0.05)
    finally:
        stop_plant_and_listener(plant, ex, node, ctx)
    bare_gaps = bare_loop_gaps(bare, seconds + 30)
    st = np.array(stamps)
    first, last = st[0], st[-1]
    expected = int(round((last - first) / 1e6)) + 1
    arr = np.array(arrivals)
    return {
        "seconds": seconds,
        "rate_hz": (len(st) - 1) / ((last - first) * 1e-9),
        "arrival_gap_ms": gaps_ms(arr),
        "bare_loop_gap_ms": bare_gaps,
        "p99_ratio_to_bare_loop": gaps_ms(arr)["p99"] / bare_gaps["p99"],
        "received": len(st), "expected_from_stamps": expected, "lost": expected - len(set(stamps)),
        "stamp_drift_ms": float((st[-1] - st[0]) * 1e-6 - (len(set(stamps)) - 1)),
    }


def lockstep_in_process(steps: int) -> float:
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    plant = PlantNode(context=ctx, parameter_overrides=[Parameter("mode", value="lockstep"), Parameter("initial_bits", value=7)])
    node = Node("bench_commander", namespace=names.NAMESPACE, context=ctx)
    pub = node.create_publisher(JointState, names.TORQUE_COMMAND, qos.STREAM)
    cmd = JointState(name=["motor", "load"], effort=[0.1, 0.0])

    def answer(msg: JointState) -> None:
        cmd.header.stamp = msg.header.stamp
        pub.publish(cmd)

    node.create_subscription(JointState, names.JOINT_STATES, answer, qos.STREAM)
    ex = make_executor(ctx)
    ex.add_node(plant)
    ex.add_node(node)
    try:
        deadline = time.monotonic() + 30
        while plant.actuator.step_count < 10 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        s0, t0 = plant.actuator.step_count, time.monotonic()
        while plant.actuator.step_count < s0 + steps and time.monotonic() < deadline + 60:
            ex.spin_once(timeout_sec=0.05)
        rate = (plant.actuator.step_count - s0) / (time.monotonic() - t0)
    finally:
        ex.shutdown(timeout_sec=1)
        plant.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    return rate


def lockstep_across_processes(steps: int, pin: bool = False) -> float:
    """Plant process + this one as the commander; ``pin``: both on one CPU (cpu_affinity)."""
    cpu = max(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)
    extra = ["-p", f"cpu_affinity:=[{cpu}]"] if pin else []
    plant = subprocess.Popen([str(BIN / "plant"), "--ros-args", "-p", "mode:=lockstep", *extra],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    if pin:
        os.sched_setaffinity(0, {cpu})
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("bench_commander", namespace=names.NAMESPACE, context=ctx)
    pub = node.create_publisher(JointState, names.TORQUE_COMMAND, qos.STREAM)
    cmd = JointState(name=["motor", "load"], effort=[0.1, 0.0])
    seen = [0, 0.0]

    def answer(msg: JointState) -> None:
        cmd.header.stamp = msg.header.stamp
        pub.publish(cmd)
        seen[0] += 1
        if seen[0] == 100:
            seen[1] = time.monotonic()

    node.create_subscription(JointState, names.JOINT_STATES, answer, qos.STREAM)
    ex = make_executor(ctx)
    ex.add_node(node)
    try:
        deadline = time.monotonic() + 90
        while seen[0] < 100 + steps and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        rate = (seen[0] - 100) / (time.monotonic() - seen[1])
    finally:
        stop_plant_and_listener(plant, ex, node, ctx)
        os.sched_setaffinity(0, before)
    return rate


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--steps", type=int, default=10000)
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args()
    rt = realtime(a.seconds)
    res = {"realtime": rt, "lockstep_steps_per_s": {"in_process": lockstep_in_process(a.steps),
                                                     "across_processes": lockstep_across_processes(a.steps),
                                                     "across_processes_one_cpu": lockstep_across_processes(a.steps, True)}}
    rows = [
        ("realtime joint_states rate [Hz]", f"{rt['rate_hz']:.2f}", ">= 999"),
        ("messages lost (by stamps)", str(rt["lost"]), "0"),
        ("stamp drift vs step count [ms]", f"{rt['stamp_drift_ms']:.1f}", "0 (within 1 step)"),
        ("inter-arrival p50 / p99 / max [ms]", "{p50:.2f} / {p99:.2f} / {max:.1f}".format(**rt["arrival_gap_ms"]), ""),
        ("bare deadline loop p50 / p99 / max [ms]", "{p50:.2f} / {p99:.2f} / {max:.1f}".format(**rt["bare_loop_gap_ms"]), "(host floor)"),
        ("p99 ratio plant / bare loop", f"{rt['p99_ratio_to_bare_loop']:.2f}", "<= 1.2"),
        ("lockstep steps/s, one process", f"{res['lockstep_steps_per_s']['in_process']:.0f}", ">= 12000"),
        ("lockstep steps/s, across processes", f"{res['lockstep_steps_per_s']['across_processes']:.0f}", ">= 2500"),
        ("  the same, both on one CPU (cpu_affinity)", f"{res['lockstep_steps_per_s']['across_processes_one_cpu']:.0f}", ">= 2500"),
    ]
    print_rows(rows)
    write_json(a.json, res)


if __name__ == "__main__":
    main()
