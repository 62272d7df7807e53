"""The robot's agent: what a workstation talks to for ``ballu-rt status|up|stop|restart|logs --host``.

A supervisor runs one launch file and goes away with it, so something must stay on the robot to start the next
one. The agent is that: a small standing process (``ballu-rt agent``, its own systemd unit on the Pi) that

- listens on ``<runtime dir>/agent.sock`` (a Unix stream socket, JSON lines, like a supervisor's control
  socket, ``control_socket.py``; mode 0660: operators in the service's group may use it on the robot);
- runs ``ballu-syncd --listen HOST:PORT --control-socket <agent.sock>`` as its child (restarted when it
  exits): the sync daemon authenticates a workstation with the link's pre-shared key and relays each control
  session, encrypted, to this socket (cpp/include/ballu/sync/daemon.hpp). Nothing reaches the agent from the
  network without the key.

Requests, one JSON object per line, one reply per line::

    {"cmd": "hello"}     -> {"ok": true, "host": "ballu3", "version": "0.4.0", "config_dir": "/etc/ballu-rt",
                             "supervisors": ["robot"]}
    {"cmd": "list"}      -> {"ok": true, "supervisors": [{"namespace": "robot", "status": {...},
                                                          "sync": {...} | null}, ...]}
    {"cmd": "up", "name": "offboard-robot.yaml", "text": "<the launch file>", "namespace": null,
     "duration_s": null, "check": false}
                         -> {"ok": true, "namespace": "robot", "pid": 812, "run_dir": "...", "output": "..."}
    {"cmd": "forward", "namespace": "robot" | null, "request": {"cmd": "status"}, "replies": 1,
     "reply_timeout_s": 10}    -> {"ok": true, "namespace": "robot", "replies": [{...}]}
    {"cmd": "log_read", "namespace": "robot" | null, "name": "controller", "offset": 0, "max_bytes": 65536}
                         -> {"ok": true, "path": "...", "data_b64": "...", "offset": 1234, "size": 1234,
                             }  (offset < 0: the last bytes; a gone supervisor: ok false)
    anything wrong       -> {"ok": false, "error": "..."}

``up`` checks the sent launch file against the robot's own files — the channel table, the robot files and
everything a relative path or ``{config_dir}`` names is the robot's (``load_launch(file, config_dir)``), so a
workstation cannot run a file the robot's configuration does not support — then starts ``ballu-rt up`` in a
session of its own and replies once the supervisor answers on its control socket (or with the error and the
output's last lines when it exits first). ``check: true`` only runs ``ballu-rt up --check`` there and returns
its output. The sent file is kept in ``<agent dir>/launch/`` (the run's record of what ran).

Stopping the agent (SIGTERM) stops the supervisors it started, in an orderly way, then its sync daemon.
"""

from __future__ import annotations

import base64
import contextlib
import json
import logging
import os
import re
import signal
import socket
import socketserver
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ballu_rt.errors import BalluError, ConfigError
from ballu_rt.supervisor import paths
from ballu_rt.supervisor.control_socket import (
    AGENT_SOCKET_STEM,
    MAX_REQUEST_BYTES,
    ControlClient,
    SupervisorNotRunning,
    connect_supervisor,
    live_supervisors,
)
from ballu_rt.sync import AGENT_PORT

log = logging.getLogger("ballu_rt.supervisor.agent")
__all__ = ["AGENT_PORT", "Agent", "AgentProcess", "agent_socket_path"]

#: A launch file sent to the agent is at most this large (a request line is MAX_REQUEST_BYTES).
MAX_LAUNCH_BYTES = 48 * 1024
#: How long ``up`` waits for the new supervisor to answer on its control socket.
UP_TIMEOUT_S = 60.0
#: The most a ``log_read`` returns at once.
MAX_LOG_CHUNK = 256 * 1024
_FILE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}\.ya?ml$")


def agent_socket_path() -> Path:
    return paths.runtime_dir() / f"{AGENT_SOCKET_STEM}.sock"


class AgentError(BalluError):
    pass


@dataclass
class Started:
    """A supervisor this agent started."""
    namespace: str
    proc: subprocess.Popen[bytes]
    output: Path
    launch_file: Path


@dataclass
class Agent:
    """The request handlers (thread-safe: every connection is served by its own thread)."""
    config_dir: Path
    launch_dir: Path
    python: str = sys.executable
    up_timeout_s: float = UP_TIMEOUT_S
    started: list[Started] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def handle(self, request: dict[str, Any]) -> dict[str, Any]:
        cmd = request.get("cmd")
        handler = {"hello": self.hello, "list": self.list, "up": self.up, "forward": self.forward,
                   "log_read": self.log_read}.get(str(cmd))
        if handler is None:
            return {"ok": False,
                    "error": f"unknown request {cmd!r} (known: hello, list, up, forward, log_read)"}
        try:
            return handler(request)
        except (BalluError, OSError, ValueError, TypeError) as err:
            return {"ok": False, "error": str(err)}

    # --- requests ---------------------------------------------------------------------------------------
    def hello(self, request: dict[str, Any]) -> dict[str, Any]:
        import ballu_rt

        live, _ = live_supervisors()
        return {"ok": True, "host": socket.gethostname(), "version": ballu_rt.__version__, "pid": os.getpid(),
                "config_dir": str(self.config_dir), "supervisors": sorted(live)}

    def list(self, request: dict[str, Any]) -> dict[str, Any]:
        live, denied = live_supervisors()
        out = []
        for namespace, sock in sorted(live.items()):
            try:
                with ControlClient(sock, timeout_s=5.0) as client:
                    st = client.request("status")
            except (SupervisorNotRunning, OSError, ValueError):
                continue
            out.append({"namespace": namespace, "status": st, "sync": _sync_section(st)})
        return {"ok": True, "supervisors": out, "denied": denied}

    def forward(self, request: dict[str, Any]) -> dict[str, Any]:
        inner = request.get("request")
        if not isinstance(inner, dict) or not isinstance(inner.get("cmd"), str):
            raise AgentError("forward needs a 'request' object with a 'cmd' string")
        replies = _int(request, "replies", 1, 1, 2)
        timeout_s = _number(request, "reply_timeout_s", 10.0, 0.1, 3600.0)
        namespace = _namespace(request)
        with connect_supervisor(namespace) as client:
            st = client.request("status")
            if inner["cmd"] == "status":
                from ballu_rt.sync.status import link_status

                out = [{**st, "link": link_status(st["namespace"])}] if st.get("namespace") else [st]
            else:
                out = [client.request(inner.pop("cmd"), **inner)]
            while len(out) < replies and out[-1].get("ok"):
                try:
                    out.append(client.receive(timeout_s=timeout_s))
                except TimeoutError:
                    out.append({"ok": False, "error": f"no reply within {timeout_s:g} s"})
        return {"ok": True, "namespace": st.get("namespace"), "replies": out}

    def log_read(self, request: dict[str, Any]) -> dict[str, Any]:
        name = request.get("name")
        if not isinstance(name, str):
            raise AgentError("log_read needs a process 'name'")
        offset = _int(request, "offset", 0, -(1 << 40), 1 << 40)
        max_bytes = _int(request, "max_bytes", 64 * 1024, 1, MAX_LOG_CHUNK)
        with connect_supervisor(_namespace(request)) as client:
            reply = client.request("logs", name=name)
        if not reply.get("ok"):
            return reply
        path = Path(reply["path"])
        data, size = b"", 0
        if path.exists():
            with open(path, "rb") as f:
                size = os.fstat(f.fileno()).st_size
                start = max(0, size + offset) if offset < 0 else min(offset, size)  # < 0: the last bytes
                f.seek(start)
                data = f.read(max_bytes)
                offset = start + len(data)
        return {"ok": True, "path": str(path), "data_b64": base64.b64encode(data).decode(), "offset": offset,
                "size": size}

    def up(self, request: dict[str, Any]) -> dict[str, Any]:
        from ballu_rt.supervisor.config import load_launch

        name, text = request.get("name"), request.get("text")
        if not isinstance(name, str) or not _FILE_NAME.match(name):
            raise AgentError(f"up needs the launch file's 'name' (a file name ending in .yaml), got {name!r}")
        if not isinstance(text, str) or len(text.encode()) > MAX_LAUNCH_BYTES:
            raise AgentError(f"up needs the launch file's 'text' (at most {MAX_LAUNCH_BYTES} bytes)")
        namespace = request.get("namespace")
        if namespace is not None and not isinstance(namespace, str):
            raise AgentError("'namespace' is a string or null")
        duration = request.get("duration_s")
        if duration is not None:
            duration = _number(request, "duration_s", None, 1e-3, 1e7)
        self.launch_dir.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        path = self.launch_dir / f"{stamp}-{name}"
        path.write_text(text)
        cfg = load_launch(path, self.config_dir)  # a ConfigError names the file (the sent one), line and key
        ns = namespace or cfg.namespace
        argv = [self.python, "-m", "ballu_rt.cli", "up", str(path), "--config-dir", str(self.config_dir),
                "-q", "--no-progress"]
        if namespace:
            argv += ["-n", namespace]
        if duration is not None:
            argv += ["--duration", repr(duration)]
        if request.get("check"):
            done = subprocess.run([*argv, "--check"], capture_output=True, text=True, timeout=300)
            return {"ok": done.returncode == 0, "namespace": ns, "output": done.stdout + done.stderr,
                    **({} if done.returncode == 0 else {"error": _tail(done.stdout + done.stderr, 20)})}
        live, _ = live_supervisors(ns)
        if live:
            raise AgentError(f"namespace '{ns}' is already running on this robot: stop it first "
                             f"(ballu-rt stop --host ... -n {ns})")
        output = path.with_suffix(".out")
        with open(output, "wb") as out:
            proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                    start_new_session=True, cwd=self.launch_dir.parent)
        with self.lock:
            self.started.append(Started(ns, proc, output, path))
        deadline = time.monotonic() + self.up_timeout_s
        while time.monotonic() < deadline:
            code = proc.poll()
            if code is not None:
                text_out = output.read_text(errors="replace")
                return {"ok": False, "namespace": ns, "output": text_out,
                        "error": f"the supervisor exited with status {code}: {_tail(text_out, 12)}"}
            try:
                with connect_supervisor(ns) as client:
                    st = client.request("status")
                if st.get("ok", True) and not st.get("stopping"):
                    return {"ok": True, "namespace": ns, "pid": proc.pid, "run_dir": st.get("run_dir"),
                            "launch_file": str(path), "output": output.read_text(errors="replace")}
            except (SupervisorNotRunning, BalluError, OSError, ValueError):
                pass
            time.sleep(0.1)
        return {"ok": False, "namespace": ns, "pid": proc.pid,
                "error": f"the supervisor did not answer within {self.up_timeout_s:g} s (it still runs: "
                         f"pid {proc.pid}, output {output})"}

    # --- lifetime ---------------------------------------------------------------------------------------
    def reap(self) -> None:
        with self.lock:
            for s in list(self.started):
                if s.proc.poll() is not None:
                    log.info("supervisor of '%s' (pid %d) exited with status %s", s.namespace, s.proc.pid,
                             s.proc.returncode)
                    self.started.remove(s)

    def stop_started(self, timeout_s: float = 30.0) -> None:
        """An orderly stop of every supervisor this agent started (SIGTERM, then SIGKILL after timeout_s)."""
        with self.lock:
            running = [s for s in self.started if s.proc.poll() is None]
        for s in running:
            with contextlib.suppress(ProcessLookupError):
                s.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for s in running:
            try:
                s.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("supervisor of '%s' did not stop within %g s: killed", s.namespace, timeout_s)
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(s.proc.pid, signal.SIGKILL)
                s.proc.wait()


def _sync_section(st: dict[str, Any]) -> dict[str, Any] | None:
    """The running launch file's ``sync:`` section as the daemon reads it (None: it has none)."""
    from ballu_rt.supervisor.config import load_launch

    try:
        cfg = load_launch(st["config"], st.get("config_dir"))
    except (ConfigError, OSError, KeyError):
        return None
    if cfg.sync is None:
        return None
    section = cfg.sync.to_daemon_dict(st.get("namespace"))
    for entry, channel in zip(section["channels"], cfg.sync.channels, strict=True):
        entry["receiver"] = channel.receiver_name  # where the receiving host writes it (a rename: {FROM: TO})
    section["heartbeats"] = list(cfg.sync.heartbeats)  # their channels are in "channels" too (node_<name>)
    return section


def _tail(text: str, lines: int) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])


def _namespace(request: dict[str, Any]) -> str | None:
    ns = request.get("namespace")
    if ns is not None and not isinstance(ns, str):
        raise AgentError("'namespace' is a string or null")
    return ns


def _number(request: dict[str, Any], key: str, default: float | None, low: float, high: float) -> Any:
    value = request.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not low <= value <= high:
        raise AgentError(f"'{key}' must be a number in [{low:g}, {high:g}], got {value!r}")
    return float(value)


def _int(request: dict[str, Any], key: str, default: int, low: int, high: int) -> int:
    value = request.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise AgentError(f"'{key}' must be an integer in [{low}, {high}], got {value!r}")
    return value


def iter_lines(sock: socket.socket, limit: int = MAX_REQUEST_BYTES) -> Iterator[bytes]:
    """Lines from a stream socket until it closes; a line longer than ``limit`` ends it (ValueError)."""
    buffer = b""
    while True:
        data = sock.recv(65536)
        if not data:
            return
        buffer += data
        while b"\n" in buffer:
            line, buffer = buffer.split(b"\n", 1)
            yield line
        if len(buffer) > limit:
            raise ValueError("request too long")


class _Handler(socketserver.BaseRequestHandler):
    server: _Server

    def handle(self) -> None:
        sock: socket.socket = self.request
        try:
            for line in iter_lines(sock):
                try:
                    request = json.loads(line)
                    if not isinstance(request, dict) or not isinstance(request.get("cmd"), str):
                        raise ValueError("expected a JSON object with a 'cmd' string")
                except ValueError as err:
                    reply: dict[str, Any] = {"ok": False, "error": f"bad request: {err}"}
                else:
                    reply = self.server.agent.handle(request)
                sock.sendall((json.dumps(reply) + "\n").encode())
        except ValueError as err:
            with contextlib.suppress(OSError):
                sock.sendall((json.dumps({"ok": False, "error": str(err)}) + "\n").encode())
        except OSError:
            pass


class _Server(socketserver.ThreadingMixIn, socketserver.UnixStreamServer):
    daemon_threads = True

    def __init__(self, path: Path, agent: Agent) -> None:
        self.agent = agent
        super().__init__(str(path), _Handler)


@dataclass
class AgentProcess:
    """``ballu-rt agent``: the socket server, the sync daemon child, the reaper; until SIGTERM/SIGINT."""
    agent: Agent
    socket_path: Path
    listen: str | None                      # HOST:PORT for the sync daemon; None: local socket only
    key_file: Path | None
    syncd_args: tuple[str, ...] = ()

    def run(self) -> int:
        from ballu_rt.bus.binaries import binary
        from ballu_rt.supervisor.notify import Notifier

        # systemd (ballu-rt-agent.service, Type=notify): READY once the socket is up, WATCHDOG from the loop.
        # The variables are taken out of the environment: the supervisors it starts are not the unit's main.
        notifier = Notifier.from_environ()
        stop = threading.Event()
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
        self.socket_path.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileNotFoundError):
            if _live(self.socket_path):
                raise AgentError(f"an agent already listens on {self.socket_path}")
            self.socket_path.unlink()
        server = _Server(self.socket_path, self.agent)
        os.chmod(self.socket_path, 0o660)
        threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.2}, name="agent-socket",
                         daemon=True).start()
        syncd: subprocess.Popen[bytes] | None = None
        argv: list[str] = []
        if self.listen is not None:
            argv = [str(binary("ballu-syncd")), "--name", "agent", "--listen", self.listen,
                    "--control-socket", str(self.socket_path)]
            if self.key_file is not None:
                argv += ["--key", str(self.key_file)]
            argv += list(self.syncd_args)
        log.info("agent listening on %s%s", self.socket_path,
                 f"; workstations reach it through ballu-syncd on {self.listen}" if self.listen else "")
        notifier.send("READY=1", f"STATUS=serving {self.socket_path}"
                      + (f" and workstations on {self.listen}" if self.listen else ""))
        next_watchdog = 0.0
        backoff, next_start = 0.5, 0.0
        try:
            while not stop.is_set():
                if notifier.watchdog_s is not None and time.monotonic() >= next_watchdog:
                    notifier.send("WATCHDOG=1")
                    next_watchdog = time.monotonic() + notifier.watchdog_s
                if argv and syncd is None and time.monotonic() >= next_start:
                    syncd = subprocess.Popen(argv, stdin=subprocess.DEVNULL)
                    started_at = time.monotonic()
                if syncd is not None and syncd.poll() is not None:
                    code = syncd.returncode
                    if code == 2:  # a configuration error (the key refused, the port taken): said once
                        log.error("ballu-syncd refused its configuration (status 2); the agent serves only "
                                  "its local socket")
                        argv = []
                    else:
                        backoff = 0.5 if time.monotonic() - started_at > 10 else min(backoff * 2, 10.0)
                        log.warning("ballu-syncd exited with status %s; restarting in %.1f s", code, backoff)
                        next_start = time.monotonic() + backoff
                    syncd = None
                self.agent.reap()
                stop.wait(0.2)
        finally:
            log.info("agent stopping")
            notifier.send("STOPPING=1", "STATUS=stopping the supervisors it started")
            if syncd is not None and syncd.poll() is None:
                syncd.terminate()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    syncd.wait(5)
                if syncd.poll() is None:
                    syncd.kill()
            self.agent.stop_started()
            server.shutdown()
            server.server_close()
            with contextlib.suppress(FileNotFoundError):
                self.socket_path.unlink()
        return 0


def _live(path: Path) -> bool:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        s.connect(str(path))
        return True
    except OSError:
        return False
    finally:
        s.close()
