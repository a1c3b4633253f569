"""dvsa study on Dask for real: a killed study resumes to the identical table; a scheduler and a
worker in two network namespaces joined by a veth pair (as test_netns.py does for the graph)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from test_netns import ADDR_A, ADDR_B, NS_A, NS_B, namespace_pids, two_hosts, veth_packets  # noqa: F401

BIN = Path(sys.executable).parent
WALL = 180  # s: bound for any one dvsa study here (a few s each when the host is quiet)
STUDY = """\
name: killed
seed: 7
scenario:
  duration: 0.4
  stiffness: {bits: 2, schedule: [[0.2, 7]]}
  trajectory: [{time: 0.0, motor_deg: 0.0, load_deg: 0.0}, {time: 0.3, motor_deg: 2.0, load_deg: 1.0}]
controllers: [lqr, ctc]
parameters:
  K0: {dist: uniform, low: 0.95, high: 1.05}
  I_L: {dist: lognormal, median: 1.0, sigma: 0.2}
  angle_noise: {dist: uniform, low: 0.0, high: 1.0e-4}
design: {type: montecarlo, samples: %d}
chunk_size: 4
"""


def dvsa(tmp_path: Path, *args: str) -> list[str]:
    exe = [str(BIN / "dvsa")] if (BIN / "dvsa").is_file() else [sys.executable, "-m", "dvsa_bringup"]
    return [*exe, "--runs", str(tmp_path / "runs"), "study", *args, "--no-progress"]


def env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}


def table(run_dir: Path):
    return pq.read_table(run_dir / "runs.parquet").to_pandas()


def test_a_study_killed_mid_way_resumes_to_the_identical_table(tmp_path):
    study = tmp_path / "killed.yaml"
    study.write_text(STUDY % 200)  # 100 chunks: long enough to be killed part-way
    ref = subprocess.run(dvsa(tmp_path / "ref", str(study), "--workers", "0"), capture_output=True, text=True,
                         timeout=WALL, env=env())
    assert ref.returncode == 0, ref.stderr[-3000:]
    [ref_dir] = (tmp_path / "ref" / "runs").glob("*_study_killed")

    proc = subprocess.Popen(dvsa(tmp_path, str(study), "--workers", "2"), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, env=env(), start_new_session=True)
    try:
        deadline = time.monotonic() + WALL
        chunks: list[Path] = []
        while time.monotonic() < deadline and len(chunks) < 5 and proc.poll() is None:
            chunks = list((tmp_path / "runs").glob("*_study_killed/chunks/*.parquet"))
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver, its scheduler and its workers at once
        proc.wait(timeout=30)
    [run_dir] = (tmp_path / "runs").glob("*_study_killed")
    written = len(list((run_dir / "chunks").glob("*.parquet")))
    assert 0 < written < 100 and not (run_dir / "runs.parquet").exists(), written

    res = subprocess.run(dvsa(tmp_path, str(study), "--workers", "2", "--resume"), capture_output=True, text=True,
                         timeout=WALL, env=env())
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-3000:]
    assert "resuming" in res.stdout
    got, want = table(run_dir), table(ref_dir)
    assert len(got) == 400 and not got.duplicated(["controller", "sample"]).any()
    assert got.equals(want)  # exactly: same samples, same chunking, same arithmetic


def test_one_client_runs_the_same_study_again_on_a_one_worker_local_cluster(tmp_path):
    # Runs after the first once lost their scattered study to the previous run's release ("lost
    # dependencies", every time here with 6 runs back to back): each call now has keys of its own.
    from dvsa_bringup.study import execute, spec

    study = tmp_path / "again.yaml"
    study.write_text(STUDY % 8)
    s = spec.load(study)
    want = execute.ChunkStore(tmp_path / "local", s)
    execute.execute(s, want)
    client = execute.connect(None, 1)
    try:
        client.wait_for_workers(1, timeout=60)
        stores = [execute.ChunkStore(tmp_path / f"dask{i}", s) for i in range(6)]
        for store in stores:  # back to back: the previous call's releases still in flight
            assert execute.execute(s, store, client) == 16
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
    for store in stores:
        assert store.table().equals(want.table())


def test_study_with_the_scheduler_on_one_host_and_the_worker_on_another(two_hosts, tmp_path):  # noqa: F811
    study = tmp_path / "netns.yaml"
    study.write_text(STUDY % 16)
    host_a, host_b = ADDR_A.split("/")[0], ADDR_B.split("/")[0]
    tx_before, _ = veth_packets(NS_A, "veth-a")
    logs = {n: open(tmp_path / f"{n}.log", "wb") for n in ("scheduler", "worker")}
    sched = subprocess.Popen(["ip", "netns", "exec", NS_A, str(BIN / "dask"), "scheduler", "--host", host_a,
                              "--port", "8786", "--no-dashboard"], stdout=logs["scheduler"],
                             stderr=subprocess.STDOUT, env=env(), start_new_session=True)
    worker = subprocess.Popen(["ip", "netns", "exec", NS_B, str(BIN / "dask"), "worker", f"tcp://{host_a}:8786",
                               "--host", host_b, "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                              stdout=logs["worker"], stderr=subprocess.STDOUT, env=env(), start_new_session=True)
    try:
        res = subprocess.run(["ip", "netns", "exec", NS_B, *dvsa(tmp_path, str(study), "--scheduler",
                                                                   f"tcp://{host_a}:8786", "--connect-timeout", "60")],
                             capture_output=True, text=True, timeout=WALL, env=env())
    finally:
        for p in (worker, sched):
            os.killpg(p.pid, signal.SIGINT)
        for p in (worker, sched):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
    text = "".join((tmp_path / f"{n}.log").read_text(errors="replace")[-1500:] for n in logs)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:] + text
    assert f"on tcp://{host_a}:8786" in res.stdout
    [run_dir] = (tmp_path / "runs").glob("*_study_killed")
    got = table(run_dir)
    local = subprocess.run(dvsa(tmp_path / "local", str(study), "--workers", "0"), capture_output=True, text=True,
                           timeout=WALL, env=env())
    assert local.returncode == 0, local.stderr[-2000:]
    [local_dir] = (tmp_path / "local" / "runs").glob("*_study_killed")
    assert len(got) == 32 and got.equals(table(local_dir))  # the remote worker computed what this process does
    assert got.loc[got["controller"] == "lqr", "success"].all()  # +-5 % K0 on a short move: LQR always tracks
    tx_after, _ = veth_packets(NS_A, "veth-a")
    assert tx_after - tx_before > 20  # the scheduler's traffic crossed the veth
    assert namespace_pids(NS_A) == [] and namespace_pids(NS_B) == []
