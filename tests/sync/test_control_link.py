"""ControlLink (ballu_rt.sync.link) against a real ``ballu-syncd --listen 127.0.0.1:PORT --control-socket
SOCK`` with a Python JSON-lines agent on SOCK: round trips, two links at once, a control session beside a
running mirror session, and every refusal as a LinkError with its reason, never a hang: the wrong key, the
daemon gone, the agent not running, a daemon without --control-socket."""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest

from ballu_rt.bus.binaries import binary
from ballu_rt.sync.link import ControlLink, LinkError
from waiting import wait_for

from .test_syncd import SEND_DOWN, SEND_UP, free_port, hosts, key_file, start_pair  # noqa: F401 - the fixture


class Agent:
    """A JSON-lines agent on a Unix socket: answers {"echo": x} with {"echo": x, "n": k}; quit closes."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind(str(path))
        self.sock.listen(8)
        self.sock.settimeout(0.1)
        self.stop = threading.Event()
        self.connections = 0
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            self.connections += 1
            threading.Thread(target=self._one, args=(conn,), daemon=True).start()

    def _one(self, conn: socket.socket) -> None:
        with conn, conn.makefile("rwb") as f:
            for n, line in enumerate(f, 1):
                req = json.loads(line)
                if req.get("cmd") == "quit":
                    f.write(b'{"bye": true}\n')
                    f.flush()
                    return
                f.write(json.dumps({"echo": req.get("echo"), "n": n}).encode() + b"\n")
                f.flush()

    def close(self) -> None:
        self.stop.set()
        self.thread.join()
        self.sock.close()


class Daemon:
    def __init__(self, tmp: Path, *args: str) -> None:
        self.log = tmp / f"syncd-{secrets.token_hex(4)}.log"
        out = open(self.log, "wb")  # noqa: SIM115 - the daemon's output, kept open for its life
        argv = [str(binary("ballu-syncd")), *args]
        self.proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT)

    def output(self) -> str:
        return self.log.read_text()

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=20)


def request(link: ControlLink, obj: dict, timeout_s: float = 5.0) -> dict:
    link.send(json.dumps(obj).encode() + b"\n")
    buf = b""
    deadline = time.monotonic() + timeout_s
    while not buf.endswith(b"\n"):
        chunk = link.recv(max(0.01, deadline - time.monotonic()))
        assert chunk, "the agent closed before answering"
        buf += chunk
    return json.loads(buf)


@pytest.fixture
def control(tmp_path):
    sock = Path(f"/tmp/ballu-agent-{os.getpid()}-{secrets.token_hex(3)}.sock")  # short: sun_path: 108 B
    agent = Agent(sock)
    port = free_port()
    key = key_file(tmp_path / "sync.key")
    d = Daemon(tmp_path, "--name", "robot-syncd", "--listen", f"127.0.0.1:{port}", "--key", str(key),
               "--control-socket", str(sock))
    wait_for(lambda: "listening" in d.output(), 10, "the daemon listening")
    yield port, key, agent, d, sock
    d.stop()
    agent.close()
    sock.unlink(missing_ok=True)


def test_round_trips_and_the_agents_close(control) -> None:
    port, key, _, d, _ = control
    with ControlLink("127.0.0.1", port, str(key)) as link:
        for i in range(20):
            assert request(link, {"echo": i}) == {"echo": i, "n": i + 1}
        big = "x" * 200_000
        assert request(link, {"echo": big})["echo"] == big
        link.send(b'{"cmd": "quit"}\n')
        got = b""
        while not got.endswith(b"\n"):
            got += link.recv(5.0)
        assert json.loads(got) == {"bye": True}
        assert link.recv(5.0) == b""   # the agent closed its end: a clean end, not an error
        assert link.recv(0.1) == b""
    assert link.closed
    with pytest.raises(LinkError, match="closed"):
        link.send(b"x")
    # Nothing to read: TimeoutError, promptly.
    with ControlLink("127.0.0.1", port, str(key), timeout_s=2.0) as idle:
        t0 = time.monotonic()
        with pytest.raises(TimeoutError):
            idle.recv(0.2)
        assert 0.15 < time.monotonic() - t0 < 2.0
    assert "control session ended" not in d.output()  # only unusual ends are logged


def test_two_links_at_once(control) -> None:
    port, key, agent, _, _ = control
    a = ControlLink("127.0.0.1", port, str(key))
    b = ControlLink("127.0.0.1", port, str(key))
    try:
        errors: list[BaseException] = []

        def talk(link: ControlLink, tag: str) -> None:
            try:
                for i in range(50):
                    assert request(link, {"echo": f"{tag}{i}"}) == {"echo": f"{tag}{i}", "n": i + 1}
            except BaseException as err:  # reported below
                errors.append(err)

        threads = [threading.Thread(target=talk, args=(link, tag)) for link, tag in ((a, "a"), (b, "b"))]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        assert not errors
        assert agent.connections == 2
    finally:
        a.close()
        b.close()


def test_wrong_key_and_bad_key_file(control, tmp_path) -> None:
    port, key, *_ = control
    other = key_file(tmp_path / "other.key")
    with pytest.raises(LinkError, match=r"authentication failed \(wrong key"):
        ControlLink("127.0.0.1", port, str(other))
    loose = key_file(tmp_path / "loose.key", key.read_text().strip())
    loose.chmod(0o644)
    with pytest.raises(LinkError, match=r"loose\.key"):
        ControlLink("127.0.0.1", port, str(loose))


def test_the_daemon_gone_is_an_error_not_a_hang(control) -> None:
    port, key, _, d, _ = control
    link = ControlLink("127.0.0.1", port, str(key))
    assert request(link, {"echo": 1})["n"] == 1
    d.proc.kill()
    d.proc.wait()
    t0 = time.monotonic()
    with pytest.raises(LinkError, match="the daemon closed the connection"):
        link.recv(10.0)
    assert time.monotonic() - t0 < 5.0
    link.close()
    with pytest.raises(LinkError, match="connection refused"):
        ControlLink("127.0.0.1", port, str(key), timeout_s=2.0)


def test_the_agent_not_running(tmp_path) -> None:
    port = free_port()
    key = key_file(tmp_path / "sync.key")
    sock = tmp_path / "nobody.sock"
    d = Daemon(tmp_path, "--listen", f"127.0.0.1:{port}", "--key", str(key), "--control-socket", str(sock))
    try:
        wait_for(lambda: "listening" in d.output(), 10, "the daemon listening")
        with ControlLink("127.0.0.1", port, str(key)) as link, pytest.raises(LinkError) as err:
            link.recv(5.0)
        assert str(err.value) == f"the robot's agent is not running ({sock}: no such file or directory)"
    finally:
        assert d.stop() == 0


def test_control_beside_a_mirror_session_and_a_daemon_without_control(tmp_path, hosts) -> None:  # noqa: F811
    robot, ws, port, key = hosts
    sock = Path(f"/tmp/ballu-agent-{os.getpid()}-{secrets.token_hex(3)}.sock")
    agent = Agent(sock)
    try:
        robot.start(tmp_path, "--listen", f"127.0.0.1:{port}", "--key", str(key), "--send", SEND_UP, "--recv",
                    SEND_DOWN, "--control-socket", str(sock))
        wait_for(lambda: "listening" in robot.output(), 10, "the robot side listening")
        ws.start(tmp_path, "--connect", f"127.0.0.1:{port}", "--key", str(key), "--send", SEND_DOWN, "--recv",
                 SEND_UP)
        wait_for(lambda: (r := ws.link()) is not None and bool(r["connected"]), 10, "the link up")
        with ControlLink("127.0.0.1", port, str(key)) as a, ControlLink("127.0.0.1", port, str(key)) as b:
            assert request(a, {"echo": "a"})["echo"] == "a"
            assert request(b, {"echo": "b"})["echo"] == "b"
        # The mirror session was not disturbed.
        time.sleep(0.3)
        link = ws.link()
        assert link is not None and bool(link["connected"]) and link["reconnects"] == 0
    finally:
        agent.close()
        sock.unlink(missing_ok=True)
    # The workstation's side offers no control.
    wport = free_port()
    ws.stop()
    d = Daemon(tmp_path, "-n", ws.ns, "--listen", f"127.0.0.1:{wport}", "--key", str(key),
               "--send", "knee_cmd")
    try:
        wait_for(lambda: "listening" in d.output(), 10, "the daemon listening")
        with pytest.raises(LinkError, match=r"does not offer control \(no --control-socket\)"):
            ControlLink("127.0.0.1", wport, str(key))
    finally:
        d.stop()
