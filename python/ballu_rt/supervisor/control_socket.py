"""The supervisor's control socket: a Unix stream socket speaking JSON lines.

One request per line, one reply per line::

    {"cmd": "status"}                   -> {"ok": true, "namespace": "sim", "processes": [{...}, ...]}
    {"cmd": "restart", "name": "ctrl"}  -> {"ok": true}
    {"cmd": "logs", "name": "ctrl"}     -> {"ok": true, "path": "/.../proc/ctrl.log"}
    {"cmd": "event", "name": "ctrl", "text": "..."}  -> {"ok": true}  (a node's warning: logged, in events)
    {"cmd": "stop"}                     -> {"ok": true, "stopping": true} ... and, when everything is down,
                                           {"ok": true, "stopped": true}
    anything wrong                      -> {"ok": false, "error": "unknown process 'x' (known: a, b)"}

The server side is non-blocking and driven by the supervisor's own event loop (no threads): the daemon
registers the listening socket and every connection with its selector and calls ``on_readable``.
"""

from __future__ import annotations

import contextlib
import json
import os
import selectors
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ballu_rt.errors import BalluError

MAX_REQUEST_BYTES = 64 * 1024
#: The robot's agent (ballu_rt.supervisor.agent) listens on ``<runtime dir>/agent.sock``: not a supervisor.
AGENT_SOCKET_STEM = "agent"

Handler = Callable[[dict[str, Any], "Connection"], dict[str, Any] | None]


class Connection:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.buffer = b""
        self.open = True

    def send(self, reply: dict[str, Any]) -> None:
        if not self.open:
            return
        data = (json.dumps(reply) + "\n").encode()
        try:
            self.sock.setblocking(True)  # replies are small; a client that stopped reading is dropped
            self.sock.settimeout(1.0)
            self.sock.sendall(data)
            self.sock.setblocking(False)
        except OSError:
            self.close()

    def close(self) -> None:
        if self.open:
            self.open = False
            with contextlib.suppress(OSError):
                self.sock.close()


class ControlServer:
    """Accepts connections and hands each JSON request to ``handler``; its reply (if any) is sent back."""

    def __init__(self, path: Path, selector: selectors.BaseSelector, handler: Handler) -> None:
        self.path = path
        self.selector = selector
        self.handler = handler
        path.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileNotFoundError):
            path.unlink()  # left by a supervisor that was killed; we hold the namespace lock, so it is stale
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind(str(path))
        os.chmod(path, 0o660)
        self.sock.listen(16)
        self.sock.setblocking(False)
        selector.register(self.sock, selectors.EVENT_READ, self._accept)
        self.connections: list[Connection] = []

    def _accept(self) -> None:
        try:
            sock, _ = self.sock.accept()
        except BlockingIOError:
            return
        sock.setblocking(False)
        conn = Connection(sock)
        self.connections.append(conn)
        self.selector.register(sock, selectors.EVENT_READ, lambda: self._read(conn))

    def _read(self, conn: Connection) -> None:
        try:
            data = conn.sock.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._drop(conn)
            return
        conn.buffer += data
        if len(conn.buffer) > MAX_REQUEST_BYTES:
            conn.send({"ok": False, "error": "request too long"})
            self._drop(conn)
            return
        while b"\n" in conn.buffer and conn.open:
            line, conn.buffer = conn.buffer.split(b"\n", 1)
            try:
                request = json.loads(line)
                if not isinstance(request, dict) or not isinstance(request.get("cmd"), str):
                    raise ValueError("expected a JSON object with a 'cmd' string")
            except ValueError as err:
                conn.send({"ok": False, "error": f"bad request: {err}"})
                continue
            try:
                reply = self.handler(request, conn)
            except BalluError as err:
                reply = {"ok": False, "error": str(err)}
            if reply is not None:
                conn.send(reply)

    def _drop(self, conn: Connection) -> None:
        with contextlib.suppress(KeyError, ValueError):
            self.selector.unregister(conn.sock)
        conn.close()
        with contextlib.suppress(ValueError):
            self.connections.remove(conn)

    def close(self) -> None:
        for conn in list(self.connections):
            self._drop(conn)
        with contextlib.suppress(KeyError, ValueError):
            self.selector.unregister(self.sock)
        self.sock.close()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


class SupervisorNotRunning(BalluError):
    pass


class PermissionDenied(BalluError):
    """A supervisor's socket (or its folder) that this user may not use."""


def group_hint(path: Path) -> str:
    """`` (add yourself to group 'ballu': ...)`` for a socket or folder whose group would give access."""
    import grp

    try:
        group = grp.getgrgid(path.stat().st_gid if path.exists() else path.parent.stat().st_gid).gr_name
    except (OSError, KeyError):
        return ""
    if group in (grp.getgrgid(g).gr_name for g in os.getgroups()):
        return ""
    return (f" (its group is '{group}': `sudo usermod -aG {group} $USER`, then log in again)")


class ControlClient:
    """The CLI's side: connect to the supervisor of a namespace and exchange JSON lines."""

    def __init__(self, path: Path, timeout_s: float = 5.0) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout_s)
        try:
            self.sock.connect(str(path))
        except (FileNotFoundError, ConnectionRefusedError):
            self.sock.close()
            raise SupervisorNotRunning(f"no supervisor is listening on {path}") from None
        except PermissionError:
            self.sock.close()
            raise PermissionDenied(f"{path}: permission denied{group_hint(path)}") from None
        self._buffer = b""

    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        try:
            self.sock.sendall((json.dumps({"cmd": cmd, **fields}) + "\n").encode())
        except (BrokenPipeError, ConnectionResetError):
            raise SupervisorNotRunning(f"the supervisor closed the connection ({self.path})") from None
        return self.receive()

    def receive(self, timeout_s: float | None = None) -> dict[str, Any]:
        if timeout_s is not None:
            self.sock.settimeout(timeout_s)
        while b"\n" not in self._buffer:
            try:
                data = self.sock.recv(65536)
            except ConnectionResetError:
                data = b""
            if not data:
                raise SupervisorNotRunning(f"the supervisor closed the connection ({self.path})")
            self._buffer += data
        line, self._buffer = self._buffer.split(b"\n", 1)
        return json.loads(line)

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> ControlClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def live_supervisors(namespace: str | None = None) -> tuple[dict[str, Path], list[str]]:
    """The supervisors running on this machine: namespace -> control socket, looked for in every folder of
    ``paths.search_dirs()`` (the first folder that has a live one wins), and why some could not be used
    (permission denied, with the fix). ``namespace``: only that one."""
    from ballu_rt.supervisor import paths

    live: dict[str, Path] = {}
    denied: list[str] = []
    need = os.X_OK if namespace else os.R_OK | os.X_OK  # to reach a socket by name; to list the folder
    for d in paths.search_dirs():
        if d.exists() and not os.access(d, need):
            denied.append(f"{d}: permission denied{group_hint(d)}")
            continue
        for sock in [d / f"{namespace}.sock"] if namespace else sorted(d.glob("*.sock")):
            if sock.stem in live or sock.stem == AGENT_SOCKET_STEM:
                continue
            try:
                ControlClient(sock, timeout_s=1.0).close()
                live[sock.stem] = sock
            except SupervisorNotRunning:
                continue
            except PermissionDenied as err:
                denied.append(str(err))
    return live, denied


def connect_supervisor(namespace: str | None) -> ControlClient:
    """A client of the supervisor of ``namespace`` (None: the only one running); SupervisorNotRunning saying
    where it looked, or a BalluError when several run and none was named."""
    from ballu_rt.supervisor import paths

    live, denied = live_supervisors(namespace)
    looked = ", ".join(str(d) for d in paths.search_dirs())
    if not live:
        what = f"of namespace '{namespace}' " if namespace else ""
        reason = f"; {'; '.join(denied)}" if denied else ""
        raise SupervisorNotRunning(f"no supervisor {what}is running (looked in {looked}{reason})")
    if len(live) > 1:
        raise BalluError(f"several supervisors are running ({', '.join(live)}): "
                         "choose one with -n NAMESPACE")
    return ControlClient(next(iter(live.values())))
