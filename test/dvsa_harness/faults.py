"""Faults injected into a running graph, each observed from the bag, the logs and ``/diagnostics``.

Every function runs one fault on a fresh graph under ``run_dir`` and returns a JSON-ready dict with
``fault``, ``expected``, ``observed``, ``lost`` (messages missing on the recorded paths) and the
raw figures the tests assert on. ``bench/faults.py`` runs them all and prints the table.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from dvsa_interfaces.srv import SetStiffness

from dvsa_common import names
from dvsa_common.config import default_parameter_file, node_parameters
from dvsa_control.loop import ControlLoop
from dvsa_sim.model import ActuatorParams

from dvsa_bringup.bag import read_run
from dvsa_bringup.graph import Graph
from dvsa_harness.longrun import CONTROLLER_PARAMS, back_and_forth, lost_states, run_realtime_graph
from dvsa_bringup.runner import STOP_ORDER, start_base
from dvsa_bringup.scenarios import Scenario
from dvsa_bringup.supervisor import Supervisor

_CONFIG = node_parameters(default_parameter_file(), names.PLANT)  # the values the graph runs with
DT = float(_CONFIG["dt"])
COMMAND_TIMEOUT = float(_CONFIG["command_timeout"])
RAMP_TIME = ControlLoop.DEFAULT_RAMP_TIME  # the controllers' ramp_time default
# A controller joining a running plant starts at zero torque and ramps: its first command is at
# most dt / ramp_time of the saturation (the LQR is also bumpless: xi starts where u = 0).
RESTART_TORQUE_BOUND = ActuatorParams().torque_limit * DT / RAMP_TIME


def kill(graph: Graph, name: str, sig: int = signal.SIGKILL) -> None:
    """Send ``sig`` to one node's process; the graph is told the exit is expected."""
    node = graph.nodes[name]
    node.expected_exit = True
    os.kill(node.proc.pid, sig)
    if sig in (signal.SIGKILL, signal.SIGINT, signal.SIGTERM):
        node.proc.wait(timeout=20)


def _log(run_dir: Path, node: str) -> str:
    path = run_dir / "logs" / f"{node}.log"
    return path.read_text(errors="replace") if path.exists() else ""


def log_has(run_dir: Path, node: str, text: str) -> bool:
    return text in _log(run_dir, node)


def result(fault: str, expected: str, observed: str, lost: int, ok: bool, **figures: Any) -> dict[str, Any]:
    return {"fault": fault, "expected": expected, "observed": observed, "lost": lost, "ok": bool(ok), **figures}


def controller_killed(run_dir: Path, controller: str = "lqr") -> dict[str, Any]:
    """SIGKILL the controller at 1 s, start it again at 2 s."""
    ctrl = f"{controller}_controller"
    events: dict[str, float] = {}

    def during(graph: Graph, sup: Supervisor, elapsed: float) -> None:
        if elapsed >= 1.0 and "kill" not in events:
            events["kill"] = time.time_ns()
            kill(graph, ctrl)
        if elapsed >= 2.0 and "restart" not in events:
            sup.diagnostics.pop(f"{names.NAMESPACE}/{ctrl}", None)  # the dead one's last status
            graph.start(ctrl, ctrl, CONTROLLER_PARAMS, [default_parameter_file()])
            events["restart"] = time.time_ns()
        if "restart" in events and "answering" not in events and sup.diagnostic(ctrl, "commands_sent") > 0:
            events["answering"] = elapsed
        return "answering" not in events or elapsed < events["answering"] + 1.0

    s = run_realtime_graph(run_dir, 3.0, controller=controller, during=during)
    run = read_run(Path(s["bag"]))
    cmd, act, js = run.torque_command, run.actuator_state, run.joint_states
    order = np.argsort(cmd.stamp_ns, kind="stable")
    stamps, logged = cmd.stamp_ns[order], cmd.log_ns[order]
    if "answering" not in events or stamps.size < 2:
        return result("controller SIGKILL, restarted 1 s later", "a restarted controller answers",
                      "no command after the restart", s["joint_states"]["lost_plant_to_recorder"], False, summary=s)
    i = int(np.argmax(np.diff(stamps)))  # the silence from the kill to the restart (>= 1 s; others ~1 ms)
    last_before, first_after = int(stamps[i]), int(stamps[i + 1])
    back_ns = int(logged[i + 1])  # wall time the restarted controller's first command was recorded
    # The plant trips when its newest command is older than command_timeout (its log says how old);
    # a command the recorder missed may move the trip later, so look from the last trip on.
    span = (act.stamp_ns > last_before) & (act.stamp_ns < first_after)
    tripped, stamps_in = act.watchdog_tripped[span], act.stamp_ns[span]
    fresh = np.flatnonzero(~tripped)  # states still applying a command
    start = fresh[-1] + 1 if fresh.size else 0  # the trip that lasts until the restart
    trip_at = int(stamps_in[start]) if start < stamps_in.size else first_after
    trip_delay = (trip_at - last_before) * 1e-9
    ages = [float(a) * 1e-3 for t, a in re.findall(r"\[(\d+\.\d+)\] \[dvsa\.plant\]: watchdog: newest command is "
                                                   r"([0-9.]+) ms old", _log(run_dir, "plant"))
            if events["kill"] < float(t) * 1e9 < back_ns]  # trips while it was gone
    # Time the plant skipped (a host stall past max_catch_up) ages the command at once.
    skipped_ms = int(np.ptp(act.skipped_steps[span])) if span.any() else 0
    held = (act.stamp_ns >= trip_at) & (act.stamp_ns < first_after)
    applied = (js.stamp_ns >= trip_at + int(DT * 1e9)) & (js.stamp_ns < first_after)
    zeroed = bool(held.any() and act.watchdog_tripped[held].all() and np.all(js.effort[applied] == 0.0)
                  and ages and max(ages) <= COMMAND_TIMEOUT + DT + skipped_ms * DT + 1e-6)
    recovered = bool(np.any(~act.watchdog_tripped[act.stamp_ns > first_after + int(0.01e9)]))
    first_torque = float(np.max(np.abs(cmd.effort[order[i + 1]])))
    in_gap = (js.stamp_ns >= last_before) & (js.stamp_ns <= first_after)
    gap_js = js.stamp_ns[in_gap]
    span = (act.stamp_ns >= last_before) & (act.stamp_ns <= first_after)
    gap_missing = lost_states(gap_js, int(np.ptp(act.skipped_steps[span])) if span.any() else 0)
    gap_rate = float((gap_js.size - 1) / (np.ptp(js.log_ns[in_gap]) * 1e-9)) if gap_js.size > 1 else float("nan")
    lost = s["joint_states"]["lost_plant_to_recorder"]
    ok = (zeroed and recovered and first_torque <= RESTART_TORQUE_BOUND
          and lost == 0 and gap_missing == 0)
    return result(
        "controller SIGKILL, restarted 1 s later",
        f"zero torque within {COMMAND_TIMEOUT * 1e3:g} ms + 1 step; joint_states unbroken; restart's first "
        f"torque <= {RESTART_TORQUE_BOUND:.2f} N*m",
        f"watchdog {trip_delay * 1e3:.0f} ms after the last recorded command (plant: newest command "
        f"{max(ages or [float('nan')]) * 1e3:.0f} ms old), zero torque from then on: {zeroed}; {gap_js.size} states at {gap_rate:.0f} Hz while it was gone, {gap_missing} missing; first torque "
        f"{first_torque:.3f} N*m; watchdog cleared: {recovered}", lost, ok, trip_delay_s=trip_delay, zeroed=zeroed,
        first_torque=first_torque, recovered=recovered, gap_states=int(gap_js.size), gap_rate_hz=gap_rate,
        gap_missing=gap_missing, summary=s)


def clutch_manager_restarted(run_dir: Path) -> dict[str, Any]:
    """Bits 5 set, the clutch manager SIGKILLed, restarted with initial_bits 0: nothing switches."""
    events: dict[str, float] = {}

    def during(graph: Graph, sup: Supervisor, elapsed: float) -> None:
        if elapsed >= 0.3 and "set" not in events:
            sup.call(SetStiffness, names.SET_STIFFNESS, bits=5)
            events["set"] = time.time_ns()
        if elapsed >= 0.8 and "kill" not in events:
            kill(graph, names.CLUTCH_MANAGER)
            events["kill"] = time.time_ns()
        if elapsed >= 1.5 and "restart" not in events:
            graph.start(names.CLUTCH_MANAGER, names.CLUTCH_MANAGER, {"initial_bits": 0}, [default_parameter_file()])
            events["restart"] = time.time_ns()
        if "restart" in events and "learned" not in events and _log(run_dir, names.CLUTCH_MANAGER).count("(learned from the plant)") >= 2:
            events["learned"] = elapsed
        return "learned" not in events or elapsed < events["learned"] + 1.0

    s = run_realtime_graph(run_dir, 2.5, during=during)
    run = read_run(Path(s["bag"]))
    act = run.actuator_state
    # From the step the set took effect on (stamps, not arrival times: a stall delays arrivals).
    took = np.flatnonzero((act.bits == 5) & (act.log_ns > events["set"]))
    after_set = act.bits[took[0]:] if took.size else act.bits[:0]
    republished = [c.bits for c in run.clutch_state if c.log_ns > events["restart"]]
    lost = s["joint_states"]["lost_plant_to_recorder"]
    switched = sorted(set(after_set.tolist()))
    ok = switched == [5] and republished and set(republished) == {5} and lost == 0
    return result(
        "clutch_manager SIGKILL, restarted with initial_bits 0",
        "plant keeps bits 5; new manager learns 5 and republishes clutch_state; no switch",
        f"plant bits after the set: {switched}; clutch_state after restart: {republished}",
        lost, ok, bits_after_set=switched, republished=republished, summary=s)


def stalled_plant(run_dir: Path) -> dict[str, Any]:
    """SIGSTOP the plant for 0.2 s (caught up) and for 0.5 s (past max_catch_up: skipped)."""
    stalls = [(1.0, 0.2), (2.5, 0.5)]  # (at [s], length [s])
    done: list[float] = []

    def during(graph: Graph, sup: Supervisor, elapsed: float) -> None:
        if len(done) < len(stalls) and elapsed >= stalls[len(done)][0]:
            pid = graph.nodes[names.PLANT].proc.pid
            os.kill(pid, signal.SIGSTOP)
            time.sleep(stalls[len(done)][1])
            os.kill(pid, signal.SIGCONT)
            done.append(stalls[len(done)][1])
        return False

    s = run_realtime_graph(run_dir, 4.0, during=during)
    act = read_run(Path(s["bag"])).actuator_state
    # sim time = steps run + steps skipped, for every state
    consistent = np.array_equal((act.stamp_ns - act.stamp_ns[0]) // 1_000_000,
                                (act.step - act.step[0]) + (act.skipped_steps - act.skipped_steps[0]))
    late, skipped = int(act.late_steps[-1]), int(act.skipped_steps[-1])
    lost = s["joint_states"]["lost_plant_to_recorder"]
    # 0.5 s stopped = 500 steps due: 200 caught up, ~300 skipped (more if the host stalls too).
    ok = consistent and late >= 150 and skipped >= 250 and lost == 0 and log_has(run_dir, "plant", "skipped")
    return result(
        "plant SIGSTOP 0.2 s, then 0.5 s",
        "0.2 s: caught up, late steps counted; 0.5 s: past max_catch_up 200, the rest skipped and said; "
        "stamp = steps run + skipped",
        f"{late} late steps, {skipped} skipped, stamps consistent with steps: {consistent}",
        lost, ok, late_steps=late, skipped_steps=skipped, consistent=bool(consistent), summary=s)


def recorder_signalled(run_dir: Path, sig: int) -> dict[str, Any]:
    """Signal the recorder at 1 s; the bag must read back whole (SIGINT/SIGTERM) or up to its last chunk."""
    def during(graph: Graph, sup: Supervisor, elapsed: float) -> None:
        if elapsed >= 1.0 and graph.nodes[names.RECORDER].alive() and not graph.nodes[names.RECORDER].expected_exit:
            kill(graph, names.RECORDER, sig)
        return False

    s = run_realtime_graph(run_dir, 2.0, during=during)
    code = subprocess.run([str(Path(sys.executable).parent / "dvsa"), "analyze", s["bag"], "--out",
                           str(run_dir / "analysis")], capture_output=True, text=True, timeout=120)
    says_cut = "truncated" in code.stdout.lower()
    expect_cut = sig == signal.SIGKILL
    lost = s["joint_states"]["lost_plant_to_recorder"]
    name = signal.Signals(sig).name
    ok = code.returncode == 0 and s["bag_truncated"] == expect_cut and says_cut == expect_cut and lost == 0
    return result(
        f"recorder {name}",
        "bag cut short but readable to the last chunk; dvsa analyze says so" if expect_cut else "a complete bag",
        f"{s['joint_states']['recorded']} states read, {lost} missing in the span; truncated: {s['bag_truncated']}; "
        f"dvsa analyze exit {code.returncode}, says cut short: {says_cut}",
        lost, ok, truncated=s["bag_truncated"], analyze_code=code.returncode, analyze_says_truncated=says_cut,
        summary=s)


def lockstep_controller_gone(run_dir: Path) -> dict[str, Any]:
    """Lockstep: the controller is killed; the plant holds and says so, then resumes with a new one."""
    bag = run_dir / "bag"
    files = [default_parameter_file()]
    ctrl = names.LQR_CONTROLLER
    params = {"min_subscribers": 2, "use_sim_time": True}
    with Graph(run_dir / "logs") as graph, Supervisor(graph) as sup:
        start_base(graph, sup, "lockstep", 7, bag, ())
        sup.prepare(Scenario("gone", "lqr", "lockstep", 30.0, 7, (), back_and_forth(30.0)), 0.0)
        graph.start(ctrl, ctrl, params, files)
        sup.wait(lambda: sup.sim_time >= 0.5, 60.0, "0.5 s of lockstep")
        kill(graph, ctrl)
        held = sup.sim_time
        sup.wait(lambda: log_has(run_dir, "plant", "lockstep: no command answering"), 10.0, "the plant to say so")
        sup.spin(0.3)
        held_after = sup.sim_time
        graph.start(ctrl, ctrl, params, files)
        sup.wait(lambda: sup.sim_time >= held + 0.5, 60.0, "stepping to resume")
        graph.stop(STOP_ORDER)
    js = read_run(bag).joint_states
    lost = lost_states(js.stamp_ns)
    resumed = log_has(run_dir, "plant", "stepping again")
    ok = held_after - held <= DT + 1e-9 and resumed and lost == 0
    return result(
        "lockstep, controller SIGKILL, restarted",
        "plant holds its state, says so after lockstep_timeout, resumes with the new controller",
        f"held at t = {held:.3f} s (still {held_after:.3f} s after the warning); resumed: {resumed}; "
        f"{lost} states missing", lost, ok, held=held, held_after=held_after, resumed=resumed)


def crash_under_dvsa(run_dir: Path) -> dict[str, Any]:
    """``dvsa scenario`` with its controller SIGKILLed: the run stops in order and names the node."""
    scenarios = run_dir / "scenarios.yaml"
    scenarios.write_text("scenarios:\n  long:\n    controller: lqr\n    mode: realtime\n    duration: 30\n"
                         "    stiffness: {bits: 7}\n    trajectory:\n      - {time: 0.0, motor_deg: 0.0, load_deg: 0.0}\n"
                         "      - {time: 20.0, motor_deg: 1.0, load_deg: 1.0}\n")
    runs = run_dir / "runs"
    proc = subprocess.Popen([str(Path(sys.executable).parent / "dvsa"), "--runs", str(runs), "scenario", "long",
                             "--scenarios", str(scenarios)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pid = _wait_child(proc.pid, "lqr_controller", 60.0)
        deadline = time.monotonic() + 60.0
        while not any("lqr controller," in p.read_text(errors="replace") for p in runs.glob("*/logs/lqr_controller.log")):
            if time.monotonic() > deadline or proc.poll() is not None:
                raise TimeoutError("the scenario's controller did not come up within 60 s")
            time.sleep(0.1)
        time.sleep(0.5)
        os.kill(pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    left = _children(proc.pid)
    bag = next(runs.glob("*/bag"))
    run = read_run(bag)
    names_it = "lqr_controller" in err and "-9" in err and "last lines" in err
    act = run.actuator_state
    lost = lost_states(run.joint_states.stamp_ns, int(np.ptp(act.skipped_steps)) if len(act) else 0)
    ok = proc.returncode not in (0, None) and names_it and not run.truncated and not left and lost == 0
    return result(
        "controller SIGKILL under dvsa scenario",
        "others stopped in order, bag closed, exit != 0, node, exit code and log tail named",
        f"exit {proc.returncode}; names node/code/log: {names_it}; bag truncated: {run.truncated}; "
        f"processes left: {len(left)}", lost, ok,
        exit_code=proc.returncode, stderr=err[:4000], truncated=run.truncated, left=left)


def _children(ppid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[1]) == ppid:
                found.append(int(entry.name))
    return found


def _wait_child(ppid: int, needle: str, timeout: float) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pid in _children(ppid):
            try:
                if needle in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace"):
                    return pid
            except OSError:
                continue
        time.sleep(0.1)
    raise TimeoutError(f"no child of {ppid} running {needle} within {timeout:g} s")


ALL = {
    "controller_killed": controller_killed,
    "clutch_manager_restarted": clutch_manager_restarted,
    "lockstep_controller_gone": lockstep_controller_gone,
    "stalled_plant": stalled_plant,
    "recorder_sigint": lambda d: recorder_signalled(d, signal.SIGINT),
    "recorder_sigterm": lambda d: recorder_signalled(d, signal.SIGTERM),
    "recorder_sigkill": lambda d: recorder_signalled(d, signal.SIGKILL),
    "crash_under_dvsa": crash_under_dvsa,
}
