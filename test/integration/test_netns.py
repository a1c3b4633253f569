"""A graph across hosts: the plant in one network namespace, ``dvsa scenario --external plant`` in another.

Two network namespaces joined by a veth pair stand for two hosts on one subnet (192.0.2.0/24, the
documentation range). Only the namespaces and their veth ends are configured; the host's own
interfaces are never touched, and both namespaces are deleted whatever happens.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from typing import Iterator

import pytest
from conftest import DOMAIN_ID
from test_dvsa_cli import check_smoke_run, leftover_processes, only_run

from dvsa_bringup.graph import NETWORK_TRANSPORTS
from dvsa_common.config import default_parameter_file

NS_A, NS_B = f"dvsa-a-{os.getpid()}", f"dvsa-b-{os.getpid()}"
# Interface names live inside their namespace only, so fixed names cannot clash with the host's.
VETH_A, VETH_B = "veth-a", "veth-b"
ADDR_A, ADDR_B = "192.0.2.1/24", "192.0.2.2/24"
BIN = Path(sys.executable).parent
WALL = 90  # s: bound for the whole scenario (about 12 s here)
SMOKE_STEPS = 601  # lockstep states 0..600 ms, each answered by a command


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20, stdin=subprocess.DEVNULL)
    if check and result.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)} failed ({result.returncode}): {result.stderr.strip()}")
    return result


def namespace_pids(ns: str) -> list[int]:
    out = ip("netns", "pids", ns, check=False).stdout
    return [int(p) for p in out.split()]


def veth_packets(ns: str, dev: str) -> tuple[int, int]:
    """(tx, rx) packets of ``dev`` inside ``ns``."""
    stats = json.loads(ip("-n", ns, "-s", "-j", "link", "show", dev).stdout)[0]["stats64"]
    return stats["tx"]["packets"], stats["rx"]["packets"]


def udp_receive_buffer_errors(ns: str) -> int:
    """Datagrams the kernel of ``ns`` dropped because a socket's receive buffer was full."""
    lines = [line.split() for line in ip("netns", "exec", ns, "cat", "/proc/net/snmp").stdout.splitlines()
             if line.startswith("Udp:")]
    return int(dict(zip(lines[0], lines[1]))["RcvbufErrors"])


def unavailable() -> str | None:
    if not sys.platform.startswith("linux"):
        return "network namespaces are Linux only"
    if os.geteuid() != 0:
        return "needs root to create network namespaces (ip netns add)"
    if shutil.which("ip") is None:
        return "needs iproute2's ip command"
    probe = f"dvsa-probe-{os.getpid()}"
    try:
        result = ip("netns", "add", probe, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"ip netns does not work here: {exc}"
    if result.returncode != 0:
        return f"ip netns does not work here: {result.stderr.strip()}"
    ip("netns", "del", probe, check=False)
    return None


@pytest.fixture
def two_hosts() -> Iterator[None]:
    """Namespaces A and B on one veth link; on teardown, what still runs in them is killed, then both go."""
    reason = unavailable()
    if reason:
        pytest.skip(reason)
    created: list[str] = []
    try:
        for ns in (NS_A, NS_B):
            ip("netns", "add", ns)
            created.append(ns)
        # Created directly inside the namespaces: the veth never exists in the host's namespace.
        ip("link", "add", VETH_A, "netns", NS_A, "type", "veth", "peer", "name", VETH_B, "netns", NS_B)
        for ns, dev, addr in ((NS_A, VETH_A, ADDR_A), (NS_B, VETH_B, ADDR_B)):
            ip("-n", ns, "link", "set", "lo", "up")
            ip("-n", ns, "addr", "add", addr, "dev", dev)
            ip("-n", ns, "link", "set", dev, "up")
            # No default route in the namespace: DDS discovery multicast needs a route to the veth.
            ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", dev)
        yield
    finally:
        for ns in reversed(created):
            for pid in namespace_pids(ns):  # only processes inside our own namespaces: the test started them
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            ip("netns", "del", ns, check=False)


def stop(proc: subprocess.Popen) -> int:
    """SIGINT (Ctrl-C) to the process' own session, a bounded wait, then SIGKILL."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    return proc.returncode


def test_plant_on_one_host_the_rest_on_another_tracks_as_on_one_host(two_hosts, tmp_path):
    # Each namespace sees only its loopback and its veth end: no other path joins A and B.
    for ns, dev in ((NS_A, VETH_A), (NS_B, VETH_B)):
        links = {line.split()[0].split("@")[0] for line in ip("-n", ns, "-br", "link").stdout.splitlines()}
        assert links == {"lo", dev}, links
    tx_before, rx_before = veth_packets(NS_A, VETH_A)

    plant_log = tmp_path / "plant.log"
    # Host A: the plant alone, started as runner.start_base starts it, with the DDS environment
    # dvsa gives its own nodes under --network (README, Networking).
    plant_cmd = ["ip", "netns", "exec", NS_A, "env", f"ROS_DOMAIN_ID={DOMAIN_ID}",
                 "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET", f"FASTDDS_BUILTIN_TRANSPORTS={NETWORK_TRANSPORTS}",
                 str(BIN / "plant"), "--ros-args", "--params-file", str(default_parameter_file()),
                 "-p", "mode:=lockstep", "-p", "initial_bits:=7", "-p", "min_subscribers:=2"]
    with open(plant_log, "wb") as log:
        plant = subprocess.Popen(plant_cmd, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        # Host B: everything else, the plant used from A.
        dvsa = [str(BIN / "dvsa")] if (BIN / "dvsa").is_file() else [sys.executable, "-m", "dvsa_bringup"]
        result = subprocess.run(
            ["ip", "netns", "exec", NS_B, "env", f"ROS_DOMAIN_ID={DOMAIN_ID}", *dvsa, "--runs", str(tmp_path / "runs"),
             "scenario", "smoke", "--network", "--external", "plant"],
            cwd=tmp_path, capture_output=True, text=True, timeout=WALL, stdin=subprocess.DEVNULL)
    finally:
        plant_code = stop(plant)
    plant_text = plant_log.read_text(errors="replace")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:] + "\nplant:\n" + plant_text[-2000:]
    assert "external: plant" in result.stdout
    assert plant_code == 0, plant_text[-2000:]

    # The same run as on one host: every lockstep step recorded once, LQR tracking, figures.
    try:
        check_smoke_run(only_run(tmp_path / "runs"))
    except AssertionError as exc:
        drops = {ns: udp_receive_buffer_errors(ns) for ns in (NS_A, NS_B)}
        raise AssertionError(f"{exc}\nUDP receive-buffer drops per namespace: {drops}") from exc

    # The namespaces are isolated, so the scenario could not have worked without the veth; the
    # counters show the steps themselves crossed it over UDP (not only discovery, with the data
    # going through the shared /dev/shm): at least one packet per state out of A, per command in.
    tx_after, rx_after = veth_packets(NS_A, VETH_A)
    assert tx_after - tx_before >= SMOKE_STEPS and rx_after - rx_before >= SMOKE_STEPS - 1, \
        (tx_before, tx_after, rx_before, rx_after)

    # Nothing left running: neither in either namespace nor anywhere with our folder in its command line.
    assert namespace_pids(NS_A) == [] and namespace_pids(NS_B) == []
    assert leftover_processes(str(tmp_path)) == []
