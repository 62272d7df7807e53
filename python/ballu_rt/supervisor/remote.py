"""The workstation's side of ``ballu-rt status|up|stop|restart|logs --host ROBOT``: requests to the robot's
agent (``agent.py``) through the sync link.

    with AgentClient.connect("ballu3.local") as robot:     # HOST[:PORT], the agent's port 7448 by default
        robot.call("hello")["supervisors"]
        robot.forward("status", namespace="robot")

The link is ``ballu_rt._core.sync.ControlLink``: the sync daemon's handshake (mutual authentication from the
pre-shared key, the same key file as the data link), then every byte encrypted and authenticated
(cpp/include/ballu/sync/); the robot's ``ballu-syncd`` relays the session to the agent's Unix socket. On the
robot itself (or in tests) ``AgentClient.unix(path)`` talks to the agent's socket directly.
"""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol

from ballu_rt.errors import BalluError

DEFAULT_TIMEOUT_S = 10.0


class RemoteError(BalluError):
    """The robot could not be reached, or its agent refused a request (the message says which)."""


class Transport(Protocol):
    def send(self, data: bytes) -> None: ...
    def recv(self, timeout_s: float) -> bytes: ...
    def close(self) -> None: ...


class _UnixTransport:
    def __init__(self, path: Path, timeout_s: float) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout_s)
        try:
            self.sock.connect(str(path))
        except OSError as err:
            self.sock.close()
            raise RemoteError(f"no agent is listening on {path} ({err.strerror or err})") from None

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def recv(self, timeout_s: float) -> bytes:
        self.sock.settimeout(timeout_s)
        try:
            return self.sock.recv(65536)
        except TimeoutError:
            raise
        except OSError:
            return b""

    def close(self) -> None:
        self.sock.close()


def parse_host(text: str, default_port: int) -> tuple[str, int]:
    """``HOST``, ``HOST:PORT`` or ``[IPv6]:PORT`` -> (host, port); RemoteError saying what is wrong."""
    from ballu_rt.sync.config import parse_address

    if text.startswith("["):
        full = text if "]:" in text else f"{text}:{default_port}"
    elif text.count(":") == 1:
        full = text
    elif ":" in text:  # a bare IPv6 address
        full = f"[{text}]:{default_port}"
    else:
        full = f"{text}:{default_port}"
    try:
        return parse_address(full, bind=False)
    except ValueError as err:
        raise RemoteError(f"--host {text}: {err}") from None


class AgentClient:
    """JSON lines with the robot's agent over a transport (the encrypted link, or a Unix socket)."""

    def __init__(self, transport: Transport, where: str, timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        self.transport = transport
        self.where = where
        self.timeout_s = timeout_s
        self._buffer = b""

    @classmethod
    def connect(cls, host: str, key_file: str | Path | None = None,
                timeout_s: float = DEFAULT_TIMEOUT_S) -> AgentClient:
        """Through the sync link to ``HOST[:PORT]`` (port: the agent's, 7448), with the link's key file
        (default: where ``ballu-rt sync keygen`` writes it)."""
        from ballu_rt.sync import AGENT_PORT
        from ballu_rt.sync.keys import default_key_path, read_key

        address, port = parse_host(host, AGENT_PORT)
        key = Path(key_file).expanduser() if key_file is not None else default_key_path()
        read_key(key)  # the daemon's checks (mode 0600, ...), with the fix named, before connecting
        try:
            from ballu_rt._core.sync import ControlLink, LinkError
        except ImportError as err:  # pragma: no cover - a build without the sync daemon
            raise RemoteError(f"this build has no sync link ({err})") from None
        try:
            link = ControlLink(address, port, str(key), timeout_s)
        except (LinkError, OSError) as err:
            raise RemoteError(f"{host}: {err}") from None
        return cls(link, host, timeout_s)

    @classmethod
    def unix(cls, path: str | Path, timeout_s: float = DEFAULT_TIMEOUT_S) -> AgentClient:
        return cls(_UnixTransport(Path(path), timeout_s), str(path), timeout_s)

    # --- JSON lines ---------------------------------------------------------------------------------------
    def request(self, cmd: str, timeout_s: float | None = None, **fields: Any) -> dict[str, Any]:
        """One request and its reply, as the agent sent it (``ok`` may be false)."""
        try:
            self.transport.send((json.dumps({"cmd": cmd, **fields}) + "\n").encode())
        except (OSError, RuntimeError) as err:  # RuntimeError: the link's LinkError
            raise RemoteError(f"{self.where}: the link closed ({err})") from None
        return self._receive(self.timeout_s if timeout_s is None else timeout_s)

    def call(self, cmd: str, timeout_s: float | None = None, **fields: Any) -> dict[str, Any]:
        """``request``, and a RemoteError with the agent's message when ``ok`` is false."""
        reply = self.request(cmd, timeout_s, **fields)
        if not reply.get("ok"):
            raise RemoteError(f"{self.where}: {reply.get('error', 'the robot refused the request')}")
        return reply

    def forward(self, cmd: str, namespace: str | None = None, replies: int = 1,
                timeout_s: float | None = None, **fields: Any) -> list[dict[str, Any]]:
        """A request to the supervisor of ``namespace`` on the robot; its replies (``stop``: two)."""
        wait = self.timeout_s if timeout_s is None else timeout_s
        out = self.call("forward", timeout_s=wait * replies + self.timeout_s, namespace=namespace,
                        request={"cmd": cmd, **fields}, replies=replies, reply_timeout_s=wait)
        return list(out["replies"])

    def _receive(self, timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                raise RemoteError(f"{self.where}: no reply within {timeout_s:g} s")
            try:
                data = self.transport.recv(left)
            except TimeoutError:
                continue
            except (OSError, RuntimeError) as err:  # RuntimeError: the link's LinkError
                raise RemoteError(f"{self.where}: {err}") from None
            if not data:
                raise RemoteError(f"{self.where}: the robot closed the connection")
            self._buffer += data
        line, self._buffer = self._buffer.split(b"\n", 1)
        try:
            reply = json.loads(line)
        except ValueError:
            raise RemoteError(f"{self.where}: not a reply: {line[:80]!r}") from None
        if not isinstance(reply, dict):
            raise RemoteError(f"{self.where}: not a reply: {line[:80]!r}")
        return reply

    def close(self) -> None:
        self.transport.close()

    def __enter__(self) -> AgentClient:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
