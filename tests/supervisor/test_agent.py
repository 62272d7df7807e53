"""The robot's agent (``ballu-rt agent``, ballu_rt.supervisor.agent) on its local socket: a real agent process
starting, watching and stopping real supervisors, with launch files checked against the robot's own
configuration folder. The same requests through the encrypted link: tests/sync/test_remote_control.py."""

from __future__ import annotations

import base64
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest

from ballu_rt.supervisor.remote import AgentClient, RemoteError
from waiting import wait_for

REPO = Path(__file__).resolve().parents[2]


class AgentRun:
    def __init__(self, tmp: Path, env: dict[str, str]) -> None:
        self.robot_config = tmp / "robot-config"  # the robot's files: sent files are checked on them
        self.robot_config.mkdir()
        shutil.copy(REPO / "config" / "channels.yaml", self.robot_config / "channels.yaml")
        self.env = env
        self.socket = Path(env["BALLU_RUNTIME_DIR"]) / "agent.sock"
        self.state = tmp / "agent-state"
        self.out = open(tmp / "agent.out", "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ballu_rt.cli", "agent", "--local-only", "--config-dir",
             str(self.robot_config), "--out", str(self.state)],
            env=env, stdout=self.out, stderr=subprocess.STDOUT)
        wait_for(lambda: self.socket.exists() or self.proc.poll() is not None, 20, "the agent's socket")
        assert self.proc.poll() is None, self.output()

    def client(self) -> AgentClient:
        return AgentClient.unix(self.socket, timeout_s=30)

    def output(self) -> str:
        self.out.flush()
        return Path(self.out.name).read_text(errors="replace")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.out.close()


@pytest.fixture
def agent(tmp_path: Path, runtime_env: dict[str, str]) -> Iterator[AgentRun]:
    run = AgentRun(tmp_path, runtime_env)
    yield run
    run.close()


def launch_text(namespace: str, *, reads: str = "") -> str:
    return textwrap.dedent(f"""\
        namespace: {namespace}
        channels: channels.yaml      # the robot's (the agent's --config-dir), not the sender's
        clock: wall
        run_dir: out/{namespace}
        processes:
          idle:
            command: [sh, -c, "echo hello from the robot; echo line two; exec sleep 120"]
            heartbeat: false
            {reads}
        """)


def test_hello_and_an_empty_robot(agent: AgentRun) -> None:
    with agent.client() as robot:
        hello = robot.call("hello")
        assert hello["supervisors"] == [] and hello["config_dir"] == str(agent.robot_config.resolve())
        assert robot.call("list")["supervisors"] == []
        bad = robot.request("frobnicate")
        assert not bad["ok"] and "unknown request 'frobnicate'" in bad["error"]
        with pytest.raises(RemoteError, match="no supervisor"):
            robot.call("forward", request={"cmd": "status"})


def test_a_launch_file_is_checked_against_the_robots_files(agent: AgentRun) -> None:
    ns = f"ag{os.getpid()}a"
    with agent.client() as robot:
        reply = robot.request("up", name="mine.yaml", text=launch_text(ns, reads="reads: [no_such_channel]"))
        assert not reply["ok"]
        assert "mine.yaml:9:" in reply["error"] and "no_such_channel" in \
            reply["error"], reply
        # the robot's table is the one used: a channel only the sender's folder would have is unknown there
        assert "imu" in reply["error"]  # the known channels listed are the robot's
        for bad in ({"name": "../escape.yaml", "text": "x"}, {"name": "a.yaml", "text": 3},
                    {"name": "a.yaml", "text": "x" * 100_000}):
            reply = robot.request("up", **bad)
            assert not reply["ok"] and "up needs" in reply["error"], reply
        assert robot.call("hello")["supervisors"] == []  # nothing was started


def test_up_status_logs_restart_stop_through_the_agent(agent: AgentRun) -> None:
    ns = f"ag{os.getpid()}b"
    with agent.client() as robot:
        started = robot.call("up", name="mine.yaml", text=launch_text(ns))
        assert started["namespace"] == ns and started["pid"] > 0
        assert Path(started["launch_file"]).read_text() == launch_text(ns)  # kept: the record of what ran
        assert robot.call("hello")["supervisors"] == [ns]
        [listed] = robot.call("list")["supervisors"]
        assert listed["namespace"] == ns and listed["sync"] is None
        again = robot.request("up", name="mine.yaml", text=launch_text(ns))
        assert not again["ok"] and "already running" in again["error"]

        st = robot.forward("status", ns)[0]
        assert st["namespace"] == ns and [p["name"] for p in st["processes"]] == ["idle"]
        pid = wait_for(lambda: robot.forward("status", ns)[0]["processes"][0]["pid"], 20, "idle's pid")

        def output() -> bytes:
            r = robot.call("log_read", namespace=ns, name="idle", offset=0)
            return base64.b64decode(r["data_b64"])
        wait_for(lambda: b"line two" in output(), 20, "idle's output")
        assert output().endswith(b"\nhello from the robot\nline two\n")  # after the supervisor's start line
        tail = robot.call("log_read", namespace=ns, name="idle", offset=-9)  # the last bytes
        assert base64.b64decode(tail["data_b64"]) == b"line two\n" and tail["offset"] == tail["size"]
        unknown = robot.forward("logs", ns, name="nope")[0]
        assert not unknown["ok"] and "unknown process 'nope'" in unknown["error"]

        assert robot.forward("restart", ns, name="idle")[0]["ok"]
        wait_for(lambda: robot.forward("status", ns)[0]["processes"][0]["pid"] not in (None, pid), 20,
                 "a restarted idle")
        first, last = robot.forward("stop", ns, replies=2, timeout_s=30)
        assert first["ok"] and first.get("stopping") and last["ok"] and last.get("stopped"), (first, last)
        wait_for(lambda: robot.call("hello")["supervisors"] == [], 20, "the supervisor gone")


def test_stopping_the_agent_stops_what_it_started(agent: AgentRun) -> None:
    ns = f"ag{os.getpid()}c"
    with agent.client() as robot:
        pid = robot.call("up", name="mine.yaml", text=launch_text(ns), duration_s=600)["pid"]
    agent.proc.send_signal(signal.SIGTERM)
    assert agent.proc.wait(30) == 0, agent.output()
    wait_for(lambda: not Path(f"/proc/{pid}").exists() or "Z" in Path(f"/proc/{pid}/stat").read_text()
             .rsplit(")", 1)[1].split()[0], 20, "the supervisor stopped")
    assert not agent.socket.exists()
    assert not (Path(agent.env["BALLU_RUNTIME_DIR"]) / f"{ns}.sock").exists()


def test_a_check_runs_on_the_robot(agent: AgentRun) -> None:
    ns = f"ag{os.getpid()}d"
    with agent.client() as robot:
        reply = robot.request("up", name="mine.yaml", text=launch_text(ns), check=True, timeout_s=120)
    assert reply["ok"], reply
    assert f"namespace '{ns}'" in reply["output"] and "OK" in reply["output"]


def test_any_request_gets_a_reply_never_an_exception(tmp_path: Path, monkeypatch) -> None:
    """The agent's request parser under hypothesis: every JSON object, well-formed or not, gets a reply
    dict with ``ok`` (and an ``error`` when false); nothing starts but from a valid ``up``."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from ballu_rt.supervisor.agent import Agent

    monkeypatch.setenv("BALLU_RUNTIME_DIR", str(tmp_path / "rt"))
    (tmp_path / "cfg").mkdir()
    agent = Agent(config_dir=tmp_path / "cfg", launch_dir=tmp_path / "launch")
    scalars = st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20)
    values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=3)
                          | st.dictionaries(st.text(max_size=8), inner, max_size=3), max_leaves=8)
    keys = st.sampled_from(["name", "text", "namespace", "duration_s", "check", "request", "replies",
                            "reply_timeout_s", "offset", "max_bytes"]) | st.text(max_size=8)
    commands = st.sampled_from(["hello", "list", "up", "forward", "log_read"]) | st.text(max_size=8)
    requests = st.builds(lambda cmd, rest: {"cmd": cmd, **rest}, commands,
                         st.dictionaries(keys, values, max_size=5))

    @settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(requests)
    def check(request: dict) -> None:
        reply = agent.handle(request)
        assert isinstance(reply, dict) and isinstance(reply.get("ok"), bool)
        assert reply["ok"] or isinstance(reply.get("error"), str)

    check()
    assert agent.started == []
