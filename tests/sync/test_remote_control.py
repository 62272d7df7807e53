"""`ballu-rt up|status|logs|restart|stop --host ROBOT` and `ballu-rt attach ROBOT` through the real link: the
robot's agent (`ballu-rt agent`) with its ballu-syncd on loopback, the CLI as a user runs it, the key the
same file as the data link's. A wrong key is refused with a clear message; a launch file the robot's files
do not support is refused by the robot, naming the file, line and key."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from ballu_rt.bus import Bus
from waiting import wait_for

REPO = Path(__file__).resolve().parents[2]
pytest.importorskip("ballu_rt._core.sync", reason="a build without the sync link")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_key(path: Path) -> Path:
    fd = os.open(path, os.O_CREAT | os.O_WRONLY | os.O_EXCL, 0o600)
    os.write(fd, (secrets.token_hex(32) + "\n").encode())
    os.close(fd)
    return path


class Robot:
    """An agent serving the link on 127.0.0.1:PORT, with its own runtime folder and configuration folder."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.config = tmp / "robot-config"
        self.config.mkdir()
        shutil.copy(REPO / "config" / "channels.yaml", self.config / "channels.yaml")
        self.key = make_key(tmp / "sync.key")
        self.port = free_port()
        self.host = f"127.0.0.1:{self.port}"
        self.env = {**os.environ, "BALLU_RUNTIME_DIR": str(tmp / "robot-rt")}
        self.env.pop("XDG_RUNTIME_DIR", None)
        self.log = open(tmp / "agent.out", "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ballu_rt.cli", "agent", "--listen", self.host, "--key", str(self.key),
             "--config-dir", str(self.config), "--out", str(tmp / "agent-state")],
            env=self.env, stdout=self.log, stderr=subprocess.STDOUT)
        wait_for(lambda: "listening on" in self.output() or self.proc.poll() is not None, 20, "the agent")
        assert self.proc.poll() is None, self.output()

    def output(self) -> str:
        self.log.flush()
        return Path(self.log.name).read_text(errors="replace")

    def cli(self, *args: str, key: Path | None = None, check: bool = True,
            timeout: float = 120) -> subprocess.CompletedProcess[str]:
        """`ballu-rt ARGS --host ... --key ...` from the 'workstation' (another runtime folder)."""
        env = {**os.environ, "BALLU_RUNTIME_DIR": str(self.tmp / "ws-rt")}
        res = subprocess.run([sys.executable, "-m", "ballu_rt.cli", *args, "--host", self.host, "--key",
                              str(key or self.key)], env=env, capture_output=True, text=True, timeout=timeout)
        if check:
            assert res.returncode == 0, (args, res.returncode, res.stdout, res.stderr)
        return res

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


@pytest.fixture
def robot(tmp_path: Path) -> Iterator[Robot]:
    r = Robot(tmp_path)
    yield r
    r.close()


IDLE = """\
namespace: {ns}
channels: channels.yaml
clock: wall
run_dir: out/{ns}
processes:
  idle:
    command: [sh, -c, "echo hello from the robot; echo second line; exec sleep 300"]
    heartbeat: false
    {extra}
"""


def write_launch(tmp: Path, ns: str, extra: str = "") -> Path:
    path = tmp / "workstation-side" / f"{ns}.yaml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(IDLE.format(ns=ns, extra=extra))
    return path


def test_launch_files_on_the_robot_from_the_workstation(tmp_path: Path, robot: Robot) -> None:
    ns = f"rc{os.getpid()}a"
    launch = write_launch(tmp_path, ns)
    check = robot.cli("up", str(launch), "--check")
    assert f"namespace '{ns}'" in check.stdout and ": OK" in check.stdout
    bad = robot.cli("up", str(write_launch(tmp_path, ns + "x", "reads: [no_such]")), check=False)
    assert bad.returncode != 0 and f"{ns}x.yaml:9:" in bad.stderr and "no_such" in bad.stderr, bad.stderr

    started = robot.cli("up", str(launch))
    assert f"namespace {ns}" in started.stdout
    st = robot.cli("status", "-n", ns)
    assert st.stdout.startswith("on 127.0.0.1:") and "idle" in st.stdout and "running" in st.stdout, st.stdout
    wait_for(lambda: "second line" in robot.cli("logs", "-n", ns, "idle").stdout, 20, "idle's output")
    assert robot.cli("logs", "-n", ns, "idle", "--tail", "1").stdout.strip() == "second line"
    assert "restarting idle" in robot.cli("restart", "-n", ns, "idle").stdout
    follow = subprocess.Popen([sys.executable, "-m", "ballu_rt.cli", "logs", "-n", ns, "idle", "-f", "--host",
                               robot.host, "--key", str(robot.key)], stdout=subprocess.PIPE, text=True)
    time.sleep(1.0)
    assert f"stopped namespace {ns}" in robot.cli("stop", "-n", ns).stdout
    out, _ = follow.communicate(timeout=30)  # -f ends with the robot's supervisor
    assert follow.returncode == 0 and out.count("hello from the robot") >= 2, out  # both starts' output
    assert "no supervisor" in robot.cli("status", "-n", ns, check=False).stderr


def test_a_wrong_key_is_refused_and_nothing_runs(tmp_path: Path, robot: Robot) -> None:
    other = make_key(tmp_path / "other.key")
    res = robot.cli("status", key=other, check=False)
    assert res.returncode != 0 and "authentication" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr
    loose = tmp_path / "loose.key"
    loose.write_text(secrets.token_hex(32) + "\n")
    loose.chmod(0o644)
    res = robot.cli("status", key=loose, check=False)
    assert res.returncode != 0 and "mode: 0644" in res.stderr and "chmod 600" in res.stderr, res.stderr
    nobody = subprocess.run([sys.executable, "-m", "ballu_rt.cli", "status", "--host",
                             f"127.0.0.1:{free_port()}", "--key", str(robot.key)],
                            capture_output=True, text=True, timeout=60)
    assert nobody.returncode != 0 and "refused" in nobody.stderr, nobody.stderr
    assert robot.proc.poll() is None  # the agent is still serving


def test_attach_runs_the_workstation_half_of_the_robots_link(tmp_path: Path, robot: Robot) -> None:
    ns = f"rc{os.getpid()}b"
    data_port = free_port()
    launch = tmp_path / "workstation-side" / "linked.yaml"
    launch.parent.mkdir(exist_ok=True)
    launch.write_text(textwrap.dedent(f"""\
        namespace: {ns}
        channels: channels.yaml
        clock: wall
        run_dir: out/{ns}
        external_writers: [imu]
        processes:
          sync:
            module: ballu_rt.nodes.syncd
            args: [--from, "{{launch_file}}"]
            reads: [imu]
            writes: [teleop, link]
        sync:
          role: robot
          listen: 127.0.0.1:{data_port}
          key_file: {robot.key}
          up: [imu]
          down: [teleop]
          heartbeat_s: 0.05
        """))
    robot.cli("up", str(launch))
    bus = Bus.attach(ns)
    imu = bus.writer("imu")
    out = tmp_path / "attached"
    env = {**os.environ, "BALLU_RUNTIME_DIR": str(tmp_path / "ws-rt")}
    attach = subprocess.Popen([sys.executable, "-m", "ballu_rt.cli", "attach", robot.host, "--key",
                               str(robot.key), "--out", str(out), "--duration", "6", "-q"],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 5
        n = 0
        while time.monotonic() < deadline:
            rec = imu.new_record()
            n += 1
            rec["t_ns"] = n
            imu.write(rec)
            time.sleep(0.01)
        output, _ = attach.communicate(timeout=60)
    finally:
        if attach.poll() is None:
            attach.kill()
    assert attach.returncode == 0, output
    generated = (out / "attach.yaml").read_text()
    assert f"connect: 127.0.0.1:{data_port}" in generated and 'up: ["imu"]' in generated
    from ballu_rt.log import read_log

    log = read_log(out / "log")
    seq = log["imu"].seq
    assert len(seq) > 50 and np.all(np.diff(seq) == 1), "the workstation's log misses robot records"
    robot.cli("stop", "-n", ns)
