"""ballu-syncd between two buses on loopback: channels mirrored both ways with their numbers and times, the
link record, resume after the workstation side dies (nothing lost that the ring still holds, the exact gap
when it does not), and refusals with a clear line and no crash: a wrong key, another schema."""

from __future__ import annotations

import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ballu_rt.bus import Bus, ChannelTable
from ballu_rt.config.paths import find_config_file
from ballu_rt.node import heartbeat as hb
from waiting import wait_for

SEND_UP = "imu,tof,events"
SEND_DOWN = "knee_cmd"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def key_file(path: Path, hexkey: str | None = None) -> Path:
    fd = os.open(path, os.O_CREAT | os.O_WRONLY | os.O_EXCL, 0o600)
    os.write(fd, ((hexkey or secrets.token_hex(32)) + "\n").encode())
    os.close(fd)
    return path


class Host:
    def __init__(self, name: str, table: ChannelTable) -> None:
        self.ns = f"t{os.getpid()}{name}"
        self.bus = Bus.create(self.ns, hb.with_heartbeats(table, ["sync"]), replace_stale=True)
        self.proc: subprocess.Popen | None = None
        self.log: Path | None = None

    def start(self, tmp: Path, *args: str) -> None:
        self.log = tmp / f"{self.ns}.log"
        argv = [sys.executable, "-m", "ballu_rt.nodes.syncd", "-n", self.ns, "--name", "sync",
                "--heartbeat-s", "0.05", "--backoff-s", "0.05", "--backoff-max-s", "0.2", *args]
        out = open(self.log, "wb")  # noqa: SIM115 - the daemon's output, kept open for its life
        self.proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT)

    def stop(self, sig: int = signal.SIGTERM) -> int:
        assert self.proc is not None
        self.proc.send_signal(sig)
        code = self.proc.wait(timeout=20)
        self.proc = None
        return code

    def link(self):
        s = self.bus.reader("link").read()
        return None if s is None else s.record

    def output(self) -> str:
        return self.log.read_text() if self.log else ""


@pytest.fixture
def hosts(tmp_path):
    table = ChannelTable.load(find_config_file("channels.yaml"))
    robot, ws = Host("rob", table), Host("ws", table)
    port = free_port()
    key = key_file(tmp_path / "sync.key")
    yield robot, ws, port, key
    for h in (robot, ws):
        if h.proc is not None:
            h.proc.kill()
            h.proc.wait()
        Bus.remove(h.ns)
        Path(f"/dev/shm/ballu-sync.{h.ns}.sync.epochs").unlink(missing_ok=True)  # epoch_store.hpp


def start_pair(tmp_path, robot, ws, port, key, ws_key=None):
    robot.start(tmp_path, "--listen", f"127.0.0.1:{port}", "--key", str(key), "--send", SEND_UP, "--recv",
                SEND_DOWN)
    wait_for(lambda: "listening" in robot.output(), 10, "the robot side listening")
    ws.start(tmp_path, "--connect", f"127.0.0.1:{port}", "--key", str(ws_key or key), "--send", SEND_DOWN,
             "--recv", SEND_UP)


def imu_records(w, first: int, count: int) -> None:
    rec = np.zeros(count, w.dtype)
    rec["t_ns"] = np.arange(first, first + count)
    rec["temp_c"] = np.arange(first, first + count)
    w.write_many(rec)


def test_channels_are_mirrored_both_ways_with_numbers_times_and_a_link_record(tmp_path, hosts) -> None:
    robot, ws, port, key = hosts
    start_pair(tmp_path, robot, ws, port, key)
    wait_for(lambda: (r := ws.link()) is not None and bool(r["connected"]), 10, "the link up")
    imu = robot.bus.writer("imu")
    src = robot.bus.reader("imu", start="oldest")
    dst = ws.bus.reader("imu", start="oldest")
    imu_records(imu, 1, 300)
    got = []
    def drain() -> bool:
        b = dst.read_new()
        got.extend(b.seqs.tolist() if b is not None else [])
        return len(got) >= 300

    wait_for(drain, 10, "300 imu records on the workstation")
    want = src.read_new()
    assert got == want.seqs.tolist()
    knee = ws.bus.writer("knee_cmd")
    k = knee.new_record()
    k["knee_target_rad"] = [0.5, 0.25]
    k["enable"] = True
    for _ in range(20):
        knee.write(k)
    seq = knee.write(k)
    cmd = robot.bus.reader("knee_cmd")
    sample = wait_for(lambda: (s := cmd.read()) is not None and s.seq == seq and s, 10,
                      "the newest knee_cmd on the robot")
    assert sample.record["knee_target_rad"].tolist() == [0.5, 0.25]
    # The mirrored command's publish time is in the robot's clock: its age is meaningful there.
    assert abs(time.monotonic_ns() - sample.t_ns) < 2e9
    link = wait_for(lambda: (r := ws.link()) is not None and r["rtt_ns"] > 0 and r["records_received"] >= 300
                    and r, 10, "an RTT and the records counted")
    assert link["bytes_received"] > 0 and link["newest_remote_age_ns"] >= 0
    assert 0 < link["rtt_ns"] < 1e9
    from ballu_rt.cli.supervisor import format_link, link_status

    shown = link_status(ws.ns)
    assert shown is not None and shown["connected"] and shown["records_received"] >= 300
    assert format_link(shown).startswith("link up, rtt ")
    listed = subprocess.run([sys.executable, "-m", "ballu_rt.cli", "bus", "list", "-n", ws.ns],
                            capture_output=True, text=True, timeout=60).stdout
    assert "\nlink up, rtt " in listed, listed  # `bus list` shows the link too
    hbs = robot.bus.reader(hb.heartbeat_channel("sync")).read()
    assert hbs is not None and hbs.record["pid"] == robot.proc.pid
    assert robot.stop() == 0 and ws.stop() == 0


def test_a_restarted_workstation_resumes_without_loss_and_gets_the_exact_gap(tmp_path, hosts) -> None:
    robot, ws, port, key = hosts
    start_pair(tmp_path, robot, ws, port, key)
    wait_for(lambda: (r := ws.link()) is not None and bool(r["connected"]), 10, "the link up")
    imu = robot.bus.writer("imu")
    dst = ws.bus.reader("imu", start="oldest")
    imu_records(imu, 1, 100)
    seqs: list[int] = []
    lost = [0]

    def drain() -> int:
        b = dst.read_new()
        if b is not None:
            seqs.extend(b.seqs.tolist())
            lost[0] += b.lost
        return len(seqs)

    wait_for(lambda: drain() >= 100, 10, "the first 100")
    ws.stop(signal.SIGKILL)                       # the workstation side dies
    imu_records(imu, 101, 200)  # 200 more while it is down: the ring (1024) holds them
    ws.start(tmp_path, "--connect", f"127.0.0.1:{port}", "--key", str(key), "--send", SEND_DOWN, "--recv",
             SEND_UP)
    wait_for(lambda: drain() >= 300, 15, "the 200 written while down")
    assert seqs == list(range(1, 301)) and lost[0] == 0  # nothing lost, nothing twice
    ws.stop(signal.SIGKILL)
    capacity = robot.bus.reader("imu").capacity
    imu_records(imu, 301, capacity + 500)         # more than the ring holds
    ws.start(tmp_path, "--connect", f"127.0.0.1:{port}", "--key", str(key), "--send", SEND_DOWN, "--recv",
             SEND_UP)
    last = 300 + capacity + 500
    wait_for(lambda: drain() and seqs[-1] == last, 15, "the newest record")
    assert len(seqs) + lost[0] == last  # every number delivered or counted lost: the exact gap
    assert lost[0] == 500
    assert robot.proc.poll() is None  # the robot side rode through both outages


def test_a_wrong_key_is_refused_with_a_clear_line_and_no_crash(tmp_path, hosts) -> None:
    robot, ws, port, key = hosts
    other = key_file(tmp_path / "other.key")
    start_pair(tmp_path, robot, ws, port, key, ws_key=other)
    wait_for(lambda: "authentication failed" in robot.output() or "authentication failed" in ws.output(), 10,
             "the refusal")
    assert robot.proc.poll() is None and ws.proc.poll() is None  # both keep trying, neither crashed
    assert len(ws.bus.reader("imu", start="oldest").read_new().seqs) == 0
    link = ws.link()
    assert link is not None and not bool(link["connected"])


def test_a_key_file_others_can_read_is_refused(tmp_path, hosts) -> None:
    robot, _ws, port, _key = hosts
    loose = tmp_path / "loose.key"
    loose.write_text(secrets.token_hex(32) + "\n")
    loose.chmod(0o644)
    robot.start(tmp_path, "--listen", f"127.0.0.1:{port}", "--key", str(loose), "--send", SEND_UP)
    assert robot.proc.wait(timeout=20) == 2
    robot.proc = None
    assert "loose.key" in robot.output() and "0600" in robot.output()


def test_another_schema_is_refused_naming_the_channel(tmp_path, hosts) -> None:
    robot, _ws, port, key = hosts
    table = ChannelTable.load(find_config_file("channels.yaml")).to_dict()
    table["channels"]["imu"]["fields"] = {**table["channels"]["imu"]["fields"], "extra": "float32"}
    cfg = tmp_path / "other.yaml"
    import yaml

    cfg.write_text(yaml.safe_dump(table, sort_keys=False))
    other = Host("oth", ChannelTable.load(cfg))
    try:
        robot.start(tmp_path, "--listen", f"127.0.0.1:{port}", "--key", str(key), "--send", SEND_UP, "--recv",
                    SEND_DOWN)
        wait_for(lambda: "listening" in robot.output(), 10, "the robot side listening")
        other.start(tmp_path, "--connect", f"127.0.0.1:{port}", "--key", str(key), "--send", SEND_DOWN,
                    "--recv", SEND_UP)
        wait_for(lambda: "refused" in robot.output(), 10, "the schema refusal")
        line = next(x for x in robot.output().splitlines() if "refused" in x)
        assert "schema mismatch" in line and "'imu'" in line and "extra" in line, line
        time.sleep(1.0)  # it keeps refusing: one line, not one per attempt
        assert sum("refused" in x for x in robot.output().splitlines()) == 1, robot.output()
        assert robot.proc.poll() is None
    finally:
        if other.proc is not None:
            other.proc.kill()
            other.proc.wait()
        Bus.remove(other.ns)
