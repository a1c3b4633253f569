"""The whole graph in realtime for a while, counted: rates, losses per path, latency, CPU, memory.

Used by ``bench/bench_graph.py`` (60 s), ``bench/bench_soak.py`` (10 min, a stiffness switch every
second) and a 30 s correctness test. Counts come from the bag and from the nodes' ``/diagnostics``;
per-process CPU and RSS from ``/proc`` (``top`` under-reports 1 kHz loads, notes/ros-on-pip.md).
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from dvsa_interfaces.srv import SetStiffness

from dvsa_common import names
from dvsa_common.config import default_parameter_file

from dvsa_bringup.bag import read_run
from dvsa_bringup.graph import Graph
from dvsa_bringup.metrics import missing_steps, percentiles
from dvsa_bringup.runner import STOP_ORDER, start_base, start_controller
from dvsa_control import registry
from dvsa_bringup.scenarios import Scenario, Waypoint
from dvsa_bringup.supervisor import Supervisor

CLK_TCK = os.sysconf("SC_CLK_TCK")
# Answer only once plant and recorder both hear the commands (else the first ones go unrecorded).
CONTROLLER_PARAMS = {"min_subscribers": 2}
SWITCH_BITS = (3, 5, 6, 7)  # levels with a spring engaged, so the load stays controlled


@dataclass(frozen=True)
class ProcSample:
    wall: float    # time.monotonic() [s]
    cpu: float     # user + system time [s]
    rss_mb: float  # resident set [MiB]


def proc_sample(pid: int) -> ProcSample:
    """CPU time and RSS of process ``pid`` from /proc."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    cpu = (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime (fields 14, 15 of stat(5))
    rss_kb = 0
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                rss_kb = int(line.split()[1])
    return ProcSample(time.monotonic(), cpu, rss_kb / 1024)


def back_and_forth(seconds: float, amplitude: float = 0.5, period: float = 2.0) -> tuple[Waypoint, ...]:
    """Rest-to-rest moves between 0 and ``amplitude`` [rad], both joints, one every ``period / 2`` s."""
    times = np.arange(0.0, seconds + period / 2, period / 2)
    return tuple(Waypoint(float(t), (amplitude * (i % 2),) * 2, (0.0, 0.0)) for i, t in enumerate(times))


def gap_stats_ms(times_ns: np.ndarray) -> dict[str, float]:
    """Inter-arrival p50 / p99 / max [ms] of arrival times [ns]."""
    stats = percentiles(np.diff(np.sort(times_ns)) * 1e-6)
    return {k: stats[k] for k in ("p50", "p99", "max")}


def lost_states(stamps_ns: np.ndarray, skipped: int = 0, dt_ns: int = 1_000_000) -> int:
    """States missing from a recorded stream: the gaps in its stamps, less the steps the plant skipped."""
    return missing_steps(stamps_ns, dt_ns) - skipped


def run_realtime_graph(run_dir: Path, seconds: float, *, controller: str = "lqr", switch_period: float = 0.0,
                       warmup: float = 2.0, params_files: Sequence[Path] = (),
                       during: Callable[[Graph, Supervisor, float], bool] | None = None,
                       say: Callable[[str], None] = lambda _: None, compose: Sequence[str] = ()) -> dict[str, Any]:
    """Run plant, clutch_manager, the controller and the recorder (4 processes) for ``seconds``.

    ``compose``: the nodes loaded into one container process instead (runner.composed_nodes);
    the per-process figures then name the container by its nodes (``plant+clutch_manager+...``).

    ``switch_period`` > 0 switches the stiffness that often through ``set_stiffness``.
    ``during(graph, supervisor, elapsed_s)`` runs every loop turn (~20 Hz), e.g. to inject faults;
    while it returns True the run goes on past ``seconds`` (up to a minute more: a loaded host
    starts a restarted node slowly).
    Returns the figures as a JSON-ready dict; the bag stays in ``run_dir/bag``.
    """
    bag = run_dir / "bag"
    ctrl = registry.node_name(controller)
    with Graph(run_dir / "logs", compose=compose) as graph, Supervisor(graph) as sup:
        start_base(graph, sup, "realtime", 7, bag, params_files)
        start = sup.sim_time + 1.0
        total = warmup + seconds + 2.0
        sup.prepare(Scenario("longrun", controller, "realtime", total, 7, (), back_and_forth(total)), start)
        start_controller(graph, controller, CONTROLLER_PARAMS, [default_parameter_file(), *params_files])
        sup.wait(lambda: sup.diagnostic(ctrl, "commands_sent") > 0, 30.0, f"{ctrl} to answer")
        sup.wait(lambda: sup.sim_time >= start + warmup, 30.0 + warmup, "the warm-up")
        by_pid: dict[int, list[str]] = {}
        for n, p in graph.nodes.items():
            if p.proc is not None:
                by_pid.setdefault(p.proc.pid, []).append(n)
        pids = {"+".join(ns): pid for pid, ns in by_pid.items()}
        first = {n: proc_sample(pid) for n, pid in pids.items()}
        plant_first = _steps(sup)
        t_first, w0_ns = time.monotonic(), time.time_ns()
        say(f"graph up; measuring {seconds:g} s")
        switches, next_switch = [], t_first + switch_period
        busy = False
        while (elapsed := time.monotonic() - t_first) < seconds or busy and elapsed < seconds + 60:
            sup.spin(0.05)
            graph.check()
            if during is not None:
                busy = bool(during(graph, sup, elapsed))
            if switch_period > 0 and time.monotonic() >= next_switch:
                bits = SWITCH_BITS[len(switches) % len(SWITCH_BITS)]
                sup.call(SetStiffness, names.SET_STIFFNESS, bits=bits)
                switches.append(bits)
                next_switch += switch_period
        w1_ns = time.time_ns()
        # A node restarted by ``during`` is a new process: only those alive since the start compare.
        last = {n: proc_sample(pid) for n, pid in pids.items()
                if all(graph.nodes[m].alive() and graph.nodes[m].proc.pid == pid for m in n.split("+"))}
        plant_last = _steps(sup)
        # The controller stops first so the plant's command count is final when read.
        graph.nodes[ctrl].expected_exit = True
        graph.nodes[ctrl].stop()
        seen = sup.diagnostic("plant", "states_published")
        sup.wait(lambda: sup.diagnostic("plant", "states_published") > seen, 5.0, "the plant's final status")
        plant = dict(sup.diagnostics.get(f"{names.NAMESPACE}/{names.PLANT}", {}))
        graph.stop(STOP_ORDER)
    return summarize(bag, seconds, first, last, plant, (plant_first, plant_last), switches, (w0_ns, w1_ns))


def _steps(sup: Supervisor) -> tuple[float, float]:
    """(steps taken, skipped or due, wall stamp [ns]) of the plant's newest status."""
    return (sup.diagnostic("plant", "step") + sup.diagnostic("plant", "skipped_steps")
            + sup.diagnostic("plant", "behind_steps"),
            sup.diagnostic("plant", "_stamp_ns"))


def summarize(bag: Path, seconds: float, first: dict[str, ProcSample], last: dict[str, ProcSample],
              plant: dict[str, str], steps: tuple[tuple[float, float], tuple[float, float]],
              switches: list[int], window_ns: tuple[int, int]) -> dict[str, Any]:
    """The figures of one run from its bag, the plant's final status and the process samples."""
    run = read_run(bag)
    js, cmd, act = run.joint_states, run.torque_command, run.actuator_state
    dt_ns = int(np.median(np.diff(js.stamp_ns))) if len(js) > 1 else 1_000_000
    skipped = int(act.skipped_steps[-1]) if len(act) else 0
    lost = lost_states(js.stamp_ns, skipped, dt_ns)
    w0, w1 = window_ns
    in_window = (js.log_ns >= w0) & (js.log_ns <= w1)
    answered_span = (js.stamp_ns >= cmd.stamp_ns.min()) & (js.stamp_ns <= cmd.stamp_ns.max()) if len(cmd) else in_window
    answered = np.isin(js.stamp_ns[answered_span], cmd.stamp_ns)
    (n0, s0), (n1, s1) = steps
    drift = (n1 - n0) - (s1 - s0) / dt_ns  # steps the plant took (or skipped) minus wall time / dt
    commands_at_plant = float(plant.get("commands_answering", "nan"))
    bits_seen = act.bits[np.r_[True, np.diff(act.bits) != 0]] if len(act) else np.zeros(0)
    return {
        "bag": str(bag), "seconds": seconds,
        "joint_states": {
            "rate_hz": float(in_window.sum() / ((w1 - w0) * 1e-9)),
            "inter_arrival_ms": gap_stats_ms(js.log_ns[in_window]),
            "published_expected": len(js) + lost, "recorded": len(js), "lost_plant_to_recorder": lost,
            "duplicates": int(run.duplicates.get("/dvsa/joint_states", 0)),
        },
        "drift_steps": float(drift), "drift_over_s": float((s1 - s0) * 1e-9), "late_steps": int(act.late_steps[-1]) if len(act) else 0, "skipped_steps": skipped,
        "controller": {
            "states_in_span": int(answered.size), "answered": int(answered.sum()),
            "answered_fraction": float(answered.mean()) if answered.size else float("nan"),
            # Newest-first: a command never answers an older state than one already answered.
            "answers_in_stamp_order": bool(np.all(np.diff(cmd.stamp_ns[np.argsort(cmd.log_ns, kind="stable")]) >= 0)),
            "commands_recorded": len(cmd), "commands_at_plant": commands_at_plant,
            "lost_controller_to_plant": float(len(cmd) - commands_at_plant),
        },
        "latency_ms": {k: float(plant.get(f"latency_{k}_ms", "nan")) for k in ("p50", "p99", "max")},
        "latency_1s_windows_ms": window_latency(run.diagnostics, w0, w1),
        "processes": {n: {"cpu_percent": 100 * (last[n].cpu - first[n].cpu) / (last[n].wall - first[n].wall),
                          "rss_start_mb": first[n].rss_mb, "rss_end_mb": last[n].rss_mb,
                          "rss_growth_mb": last[n].rss_mb - first[n].rss_mb} for n in last},
        "switches": {"requested": len(switches), "observed": max(0, int(bits_seen.size) - 1)},
        "bag_mb": sum(f.stat().st_size for f in bag.rglob("*") if f.is_file()) / 2**20,
        "bag_truncated": run.truncated,
        "watchdog_trips": int(np.count_nonzero(np.diff(act.watchdog_tripped.astype(int)) == 1)) if len(act) else 0,
    }


def window_latency(statuses: Sequence[dict[str, Any]], w0: int, w1: int) -> dict[str, float]:
    """Closed-loop latency inside the measured window, from the plant's per-second statuses [ms]:
    the median over seconds of each second's p50 and p99, and the worst second's p99."""
    rows = [(float(d["values"]["window_latency_p50_ms"]), float(d["values"]["window_latency_p99_ms"]))
            for d in statuses if d["name"] == f"{names.NAMESPACE}/{names.PLANT}" and w0 <= d["log_ns"] <= w1
            and "window_latency_p50_ms" in d["values"] and int(d["values"].get("window_commands", 0)) > 0]
    if not rows:
        return {"p50": float("nan"), "p99": float("nan"), "p99_worst": float("nan"), "seconds": 0}
    p50, p99 = np.array(rows).T
    return {"p50": float(np.median(p50)), "p99": float(np.median(p99)), "p99_worst": float(p99.max()),
            "seconds": len(rows)}
