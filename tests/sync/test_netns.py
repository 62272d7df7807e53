"""Two hosts as two network namespaces: the robot's ballu-syncd in one, the workstation's in the other, a veth
pair between them (10.231.x.1 and .2). What loopback cannot show: the daemons really cross an interface, the
robot's loopback is not the workstation's (a daemon bound to 127.0.0.1 is unreachable from the other host),
and pulling the link down is a lost peer that is detected and recovered from.

Needs root and iproute2 (`ip netns`); skipped, saying why, where the machine does not allow it. The buses stay
in the one /dev/shm: a network namespace separates the network only (as two machines would, for the link)."""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from ballu_rt.bus import Bus, ChannelTable
from ballu_rt.config.paths import find_config_file
from sync.test_syncd import Host, imu_records, key_file
from waiting import wait_for

ROBOT_IP, WS_IP = "10.231.{n}.1", "10.231.{n}.2"


def ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30, check=check)


def _why_not() -> str | None:
    if shutil.which("ip") is None:
        return "iproute2 is not installed (apt-get install iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"bprobe{os.getpid()}"
    res = ip("netns", "add", probe, check=False)
    if res.returncode != 0:
        return f"cannot make a network namespace here: {res.stderr.strip()}"
    ip("netns", "del", probe, check=False)
    return None


WHY_NOT = _why_not()
pytestmark = pytest.mark.skipif(WHY_NOT is not None, reason=WHY_NOT or "")


class Pair:
    """Two namespaces joined by a veth pair."""

    def __init__(self) -> None:
        n = os.getpid() % 250 + 1
        self.robot, self.ws = f"brob{os.getpid()}", f"bws{os.getpid()}"
        self.robot_ip, self.ws_ip = ROBOT_IP.format(n=n), WS_IP.format(n=n)
        self.veth = (f"vr{os.getpid()}"[:15], f"vw{os.getpid()}"[:15])
        ip("netns", "add", self.robot)
        ip("netns", "add", self.ws)
        ip("link", "add", self.veth[0], "type", "veth", "peer", "name", self.veth[1])
        for ns, dev, addr in ((self.robot, self.veth[0], self.robot_ip), (self.ws, self.veth[1], self.ws_ip)):
            ip("link", "set", dev, "netns", ns)
            ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            ip("-n", ns, "link", "set", dev, "up")
            ip("-n", ns, "link", "set", "lo", "up")

    def link(self, up: bool) -> None:
        ip("-n", self.robot, "link", "set", self.veth[0], "up" if up else "down")

    def close(self) -> None:
        ip("netns", "del", self.robot, check=False)  # the veth pair goes with it
        ip("netns", "del", self.ws, check=False)


class NsHost(Host):
    """A sync daemon run inside a network namespace (`ip netns exec NS ...`)."""

    def __init__(self, name: str, table: ChannelTable, netns: str) -> None:
        super().__init__(name, table)
        self.netns = netns

    def start(self, tmp: Path, *args: str) -> None:
        import sys

        self.log = tmp / f"{self.ns}.log"
        argv = ["ip", "netns", "exec", self.netns, sys.executable, "-m", "ballu_rt.nodes.syncd",
                "-n", self.ns, "--name", "sync", "--heartbeat-s", "0.05", "--backoff-s", "0.05",
                "--backoff-max-s", "0.2", *args]
        out = open(self.log, "wb")  # noqa: SIM115 - the daemon's output, kept open for its life
        self.proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT)


@pytest.fixture
def two_hosts(tmp_path: Path) -> Iterator[tuple[Pair, NsHost, NsHost, Path]]:
    pair = Pair()
    table = ChannelTable.load(find_config_file("channels.yaml"))
    robot, ws = NsHost("nrob", table, pair.robot), NsHost("nws", table, pair.ws)
    key = key_file(tmp_path / "sync.key")
    try:
        yield pair, robot, ws, key
    finally:
        for h in (robot, ws):
            if h.proc is not None:
                h.proc.kill()
                h.proc.wait()
            Bus.remove(h.ns)
        pair.close()


def serve(robot: NsHost, tmp: Path, key: Path, address: str) -> None:
    robot.start(tmp, "--listen", address, "--key", str(key), "--send", "imu", "--recv", "knee_cmd")
    wait_for(lambda: "listening" in robot.output(), 10, "the robot side listening")


def dial(ws: NsHost, tmp: Path, key: Path, address: str) -> None:
    ws.start(tmp, "--connect", address, "--key", str(key), "--send", "knee_cmd", "--recv", "imu")


def last_error(host: NsHost) -> str:
    r = host.link()
    return "" if r is None else bytes(r["last_error"]).decode(errors="replace")


def test_the_link_between_two_network_namespaces(tmp_path: Path, two_hosts) -> None:
    pair, robot, ws, key = two_hosts
    # The robot's loopback is its own: a daemon listening there cannot be reached from the workstation.
    serve(robot, tmp_path, key, "127.0.0.1:7447")
    dial(ws, tmp_path, key, "127.0.0.1:7447")
    wait_for(lambda: "connect" in last_error(ws), 10, "the workstation's failed connect")
    assert not bool(ws.link()["connected"])
    robot.stop()
    ws.stop()

    serve(robot, tmp_path, key, f"{pair.robot_ip}:7447")
    dial(ws, tmp_path, key, f"{pair.robot_ip}:7447")
    wait_for(lambda: (r := ws.link()) is not None and bool(r["connected"]), 15, "the link up across the veth")
    imu = robot.bus.writer("imu")
    dst = ws.bus.reader("imu", start="oldest")
    got: list[int] = []

    def drain(n: int) -> bool:
        b = dst.read_new()
        got.extend(b.seqs.tolist() if b is not None else [])
        return len(got) >= n

    imu_records(imu, 1, 200)
    wait_for(lambda: drain(200), 10, "200 imu records across the interface")

    pair.link(False)  # the WiFi drops: the peer is lost, detected within the link timeout
    wait_for(lambda: not bool(ws.link()["connected"]), 10, "the workstation to declare the link lost")
    imu_records(imu, 201, 300)  # written while the link is down: kept by the ring, sent after the resume
    pair.link(True)
    wait_for(lambda: bool(ws.link()["connected"]) and int(ws.link()["reconnects"]) >= 1, 30, "the link back")
    wait_for(lambda: drain(500), 15, "every record after the resume")
    assert got == list(range(1, 501))  # in order, none lost, none twice
    for h in (robot, ws):
        assert h.proc is not None and h.proc.poll() is None, h.output()
