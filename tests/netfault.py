"""A fault-injecting TCP proxy for tests of the sync link (``tc netem`` needs ``sch_netem``, which the test
machines lack, so the faults are made in userspace).

Between a client and a server on loopback; each direction (``c2s``: client -> server, ``s2c``: server ->
client) has its own settings, changed at any time from any thread:

- ``delay_ms`` and ``jitter_ms``: a chunk read at time t is forwarded at t + delay + U(-jitter, +jitter)
  (never before t), but never before the chunk read before it: jitter delays chunks, it never reorders them
  (as TCP would not);
- ``bandwidth_bps``: a cap in bits per second (None: none), paced in pieces of at most 5 ms of the cap;
- ``stall``: stop forwarding and keep the connection (the reader stops too once ``buffer_bytes`` are queued,
  so the sender's socket fills as on a dead WiFi link);
- ``corrupt_rate``: the probability that a forwarded byte has one of its bits flipped; which bytes and bits
  is decided by ``seed`` and the byte's position in the stream, not by how it was chunked;
- ``reset_connections()``: every connection is closed with an RST (``SO_LINGER`` 0) on both sides;
- counters (``stats()``): bytes read and forwarded, bytes corrupted, connections and resets.

A peer that resets its side gets the other side reset too; a half-close (EOF) is passed on once what was
queued before it has been forwarded.

    with NetFault(("127.0.0.1", server_port)) as proxy:      # listens on 127.0.0.1, a free port
        client.connect(proxy.address)
        proxy.set(delay_ms=5, jitter_ms=3)                   # both directions
        proxy.set("s2c", bandwidth_bps=1_000_000, stall=True)
        proxy.reset_connections()

Also a command: ``python tests/netfault.py --listen 127.0.0.1:0 --target HOST:PORT --delay-ms 5
--jitter-ms 3`` prints ``listening on HOST:PORT`` and runs until SIGINT/SIGTERM; lines on stdin change it:
``set [c2s|s2c] delay_ms=5 stall=1 ...``, ``reset``, ``stats`` (one JSON line), ``quit``.

Loopback only: it refuses to listen on, or connect to, any other address.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import ipaddress
import json
import math
import random
import selectors
import signal
import socket
import struct
import sys
import threading
import time
from collections.abc import Iterable
from typing import Any

DIRECTIONS = ("c2s", "s2c")
#: A bandwidth-capped direction sends pieces of at most this much of the cap's time, so that the rate is
#: smooth at the receiver (and a stall or a change of the cap takes effect within it).
PACING_QUANTUM_S = 0.005
READ_SIZE = 65536


@dataclasses.dataclass(frozen=True)
class Settings:
    """One direction's faults."""
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    bandwidth_bps: float | None = None
    stall: bool = False
    corrupt_rate: float = 0.0

    def check(self) -> Settings:
        for name in ("delay_ms", "jitter_ms", "corrupt_rate"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.corrupt_rate > 1:
            raise ValueError(f"corrupt_rate is a probability (0..1), got {self.corrupt_rate!r}")
        bw = self.bandwidth_bps
        if bw is not None and not (math.isfinite(bw) and bw > 0):
            raise ValueError(f"bandwidth_bps must be > 0 (or None: no cap), got {self.bandwidth_bps!r}")
        return self


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) -> (host, port)."""
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


def _loopback(host: str) -> str:
    """The loopback address ``host`` names (``localhost`` -> 127.0.0.1); ValueError for any other."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except socket.gaierror as err:
        raise ValueError(f"cannot resolve {host!r}: {err}") from None
    for info in infos:
        addr = str(info[4][0])
        if ipaddress.ip_address(addr.split("%")[0]).is_loopback:
            return addr
    raise ValueError(f"{host!r} is not a loopback address: the proxy is for loopback tests only")


class _Direction:
    """One direction of one connection: what was read from ``src`` and waits to be written to ``dst``."""

    def __init__(self, name: str, src: socket.socket, dst: socket.socket, proxy: NetFault) -> None:
        self.name, self.src, self.dst, self.proxy = name, src, dst, proxy
        self.queue: collections.deque[list[Any]] = collections.deque()  # [due time, memoryview]
        self.queued = 0
        self.last_due = 0.0
        self.next_free = 0.0          # bandwidth: the earliest time the next piece may go
        self.src_eof = False          # src sent FIN: pass it on once the queue is empty
        self.dst_shut = False
        self.blocked = False          # dst's socket buffer is full: wait until it is writable
        self.broken = False           # a send failed: the connection is reset

    def settings(self) -> Settings:
        return self.proxy._settings[self.name]

    def on_data(self, data: bytes, now: float) -> None:
        s = self.settings()
        delay = s.delay_ms
        if s.jitter_ms:
            delay += self.proxy._jitter_rng.uniform(-s.jitter_ms, s.jitter_ms)
        due = max(now + max(delay, 0.0) / 1e3, self.last_due)  # never before the chunk before it
        self.last_due = due
        self.proxy._count(self.name, "bytes_in", len(data))
        data = self.proxy._corrupt(self.name, data, s.corrupt_rate)
        self.queue.append([due, memoryview(data)])
        self.queued += len(data)

    def wants_read(self) -> bool:
        return not self.src_eof and self.queued < self.proxy.buffer_bytes

    def next_time(self, now: float) -> float | None:
        """When this direction next has something to do on a timer (None: nothing, or waiting on I/O)."""
        if not self.queue or self.blocked or self.settings().stall:
            return None
        return max(self.queue[0][0], self.next_free)

    def pump(self, now: float) -> None:
        """Forward what is due; stop at a full socket (``blocked``) or the bandwidth cap."""
        while self.queue and not self.blocked and not self.broken:
            s = self.settings()
            due, view = self.queue[0]
            if s.stall or due > now or self.next_free > now:
                return
            piece = view
            if s.bandwidth_bps is not None:
                piece = view[:max(1, int(s.bandwidth_bps / 8 * PACING_QUANTUM_S))]
            try:
                with self.proxy._lock:  # counted as it goes: whoever has read the bytes sees them counted
                    sent = self.dst.send(piece)
                    self.proxy._stats[self.name]["bytes_out"] += sent
            except BlockingIOError:
                self.blocked = True
                return
            except OSError:  # the peer is gone (it reset, or closed and then got data): reset the other side
                self.broken = True
                return
            if sent < len(piece):
                self.blocked = True
            self.queued -= sent
            if s.bandwidth_bps is not None:
                self.next_free = max(self.next_free, now) + sent * 8 / s.bandwidth_bps
            if sent == len(view):
                self.queue.popleft()
            else:
                self.queue[0][1] = view[sent:]
        if not self.queue and self.src_eof and not self.dst_shut:
            self.dst_shut = True
            with contextlib.suppress(OSError):
                self.dst.shutdown(socket.SHUT_WR)


class _Connection:
    def __init__(self, client: socket.socket, server: socket.socket, proxy: NetFault) -> None:
        self.client, self.server = client, server
        self.dirs = {"c2s": _Direction("c2s", client, server, proxy),
                     "s2c": _Direction("s2c", server, client, proxy)}

    @property
    def done(self) -> bool:
        return all(d.src_eof and d.dst_shut for d in self.dirs.values())


class NetFault:
    """The proxy: listens on ``listen`` (loopback), forwards each connection to ``target``."""

    def __init__(self, target: tuple[str, int], listen: tuple[str, int] = ("127.0.0.1", 0), *,
                 seed: int = 0, buffer_bytes: int = 1 << 20, **settings: Any) -> None:
        self.target = (_loopback(target[0]), int(target[1]))
        self.buffer_bytes = int(buffer_bytes)
        base = Settings(**settings).check()
        self._settings = {d: base for d in DIRECTIONS}
        self._jitter_rng = random.Random(f"{seed}:jitter")
        self._seed = seed
        self._corrupt_state = {d: self._new_corrupt_state(d) for d in DIRECTIONS}
        self._lock = threading.Lock()
        self._stats: dict[str, dict[str, int]] = {d: {"bytes_in": 0, "bytes_out": 0, "corrupted": 0}
                                                  for d in DIRECTIONS}
        self._stats["connections"] = {"accepted": 0, "open": 0, "reset": 0, "refused": 0}  # type: ignore
        host = _loopback(listen[0])
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._listener = socket.socket(family, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind((host, int(listen[1])))
        self._listener.listen(16)
        self._listener.setblocking(False)
        self.address: tuple[str, int] = self._listener.getsockname()[:2]
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._commands: collections.deque[tuple[str, threading.Event]] = collections.deque()
        self._conns: list[_Connection] = []
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="netfault", daemon=True)
        self._thread.start()

    # -- the API -------------------------------------------------------------------------------------------
    def set(self, direction: str = "both", **changes: Any) -> None:
        """Change ``direction``'s settings (``c2s``, ``s2c`` or ``both``): delay_ms, jitter_ms,
        bandwidth_bps (None: no cap), stall, corrupt_rate. Takes effect for data not yet forwarded."""
        names = DIRECTIONS if direction == "both" else (direction,)
        if any(n not in DIRECTIONS for n in names):
            raise ValueError(f"direction is one of c2s, s2c, both; got {direction!r}")
        with self._lock:
            for n in names:
                new = dataclasses.replace(self._settings[n], **changes).check()
                if new.corrupt_rate != self._settings[n].corrupt_rate:
                    self._corrupt_state[n]["skip"] = self._skip(n, new.corrupt_rate)
                self._settings[n] = new
        self._wake()

    def settings(self, direction: str) -> Settings:
        return self._settings[direction]

    def clear(self) -> None:
        """No faults in either direction."""
        self.set(**dataclasses.asdict(Settings()))

    def reset_connections(self, timeout_s: float = 5.0) -> int:
        """Reset every open connection (RST to both the client and the server); the number reset."""
        before = self._stats["connections"]["reset"]
        self._command("reset", timeout_s)
        return self._stats["connections"]["reset"] - before

    def stats(self) -> dict[str, dict[str, int]]:
        """Counters: per direction bytes_in (read), bytes_out (forwarded), corrupted; connections."""
        with self._lock:
            return {k: dict(v) for k, v in self._stats.items()}

    def wait_connections(self, count: int = 1, timeout_s: float = 5.0) -> None:
        """Until ``count`` connections have been accepted (and connected to the target) in all."""
        deadline = time.monotonic() + timeout_s
        while self._stats["connections"]["accepted"] < count:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self._stats['connections']['accepted']} connections, not {count}")
            time.sleep(0.001)

    def close(self) -> None:
        if self._thread.is_alive():
            self._command("stop", 5.0)
            self._thread.join(5.0)

    def __enter__(self) -> NetFault:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- corruption ----------------------------------------------------------------------------------------
    def _new_corrupt_state(self, direction: str) -> dict[str, Any]:
        rng = random.Random(f"{self._seed}:{direction}:corrupt")
        return {"rng": rng, "skip": self._skip_with(rng, self._settings[direction].corrupt_rate)}

    @staticmethod
    def _skip_with(rng: random.Random, rate: float) -> float:
        """Bytes before the next corrupted one: geometric, so that each byte is corrupted with ``rate``."""
        if rate <= 0:
            return math.inf
        if rate >= 1:
            return 0
        return math.floor(math.log(1.0 - rng.random()) / math.log1p(-rate))  # P(k) = (1-rate)^k rate

    def _skip(self, direction: str, rate: float) -> float:
        return self._skip_with(self._corrupt_state[direction]["rng"], rate)

    def _corrupt(self, direction: str, data: bytes, rate: float) -> bytes:
        """``data`` with a bit flipped in each byte the seeded stream of skips lands on."""
        state = self._corrupt_state[direction]
        if state["skip"] >= len(data):
            state["skip"] -= len(data)
            return data
        out = bytearray(data)
        i, flips = int(state["skip"]), 0
        while i < len(out):
            out[i] ^= 1 << state["rng"].randrange(8)
            flips += 1
            i += 1 + self._skip(direction, rate)
        state["skip"] = i - len(out)
        self._count(direction, "corrupted", flips)
        return bytes(out)

    # -- the loop ------------------------------------------------------------------------------------------
    def _count(self, direction: str, key: str, n: int) -> None:
        with self._lock:
            self._stats[direction][key] += n

    def _wake(self) -> None:
        with contextlib.suppress(OSError):  # full (a wake-up is pending anyway) or closed
            self._wake_w.send(b"x")

    def _command(self, what: str, timeout_s: float) -> None:
        done = threading.Event()
        self._commands.append((what, done))
        self._wake()
        if not done.wait(timeout_s):
            raise TimeoutError(f"the proxy did not {what} within {timeout_s} s")

    def _accept(self) -> None:
        try:
            client, _ = self._listener.accept()
        except BlockingIOError:
            return
        family = socket.AF_INET6 if ":" in self.target[0] else socket.AF_INET
        server = socket.socket(family, socket.SOCK_STREAM)
        try:
            server.settimeout(2.0)
            server.connect(self.target)
        except OSError:
            server.close()
            with self._lock:  # counted first: whoever sees the RST sees it counted
                self._stats["connections"]["refused"] += 1
            _reset(client)
            return
        for s in (client, server):
            s.setblocking(False)
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._conns.append(_Connection(client, server, self))
        with self._lock:
            self._stats["connections"]["accepted"] += 1
            self._stats["connections"]["open"] += 1

    def _drop(self, conn: _Connection, *, reset: bool) -> None:
        if conn not in self._conns:
            return
        self._conns.remove(conn)
        with self._lock:  # counted first: whoever sees the RST or the close sees it counted
            self._stats["connections"]["open"] -= 1
            if reset:
                self._stats["connections"]["reset"] += 1
        for s in (conn.client, conn.server):
            if reset:
                _reset(s)
            else:
                s.close()

    def _run(self) -> None:
        # select() takes a timeout in microseconds; epoll and poll round it up to whole milliseconds
        sel = selectors.SelectSelector()
        try:
            self._loop(sel)
        finally:
            for conn in list(self._conns):
                self._drop(conn, reset=False)
            self._listener.close()
            self._wake_r.close()
            sel.close()
            while self._commands:
                self._commands.popleft()[1].set()

    def _loop(self, sel: selectors.BaseSelector) -> None:
        sel.register(self._listener, selectors.EVENT_READ, "accept")
        sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        registered: dict[socket.socket, int] = {}
        while True:
            while self._commands:
                what, done = self._commands.popleft()
                if what == "reset":
                    for conn in list(self._conns):
                        self._drop(conn, reset=True)
                elif what == "stop":
                    self._stop = True
                done.set()
            if self._stop:
                return
            now = time.monotonic()
            for conn in list(self._conns):
                for d in conn.dirs.values():
                    d.pump(now)
                if any(d.broken for d in conn.dirs.values()):
                    self._drop(conn, reset=True)
                elif conn.done:
                    self._drop(conn, reset=False)
            # interest: read a source with room in its queue, write a destination that was full
            wanted: dict[socket.socket, int] = {}
            for conn in self._conns:
                for d in conn.dirs.values():
                    if d.wants_read():
                        wanted[d.src] = wanted.get(d.src, 0) | selectors.EVENT_READ
                    if d.blocked:
                        wanted[d.dst] = wanted.get(d.dst, 0) | selectors.EVENT_WRITE
            for s in list(registered):
                if s not in wanted or s.fileno() < 0:
                    sel.unregister(s)  # a closed socket too: the selector finds it by the object
                    del registered[s]
            for s, events in wanted.items():
                if s not in registered:
                    sel.register(s, events, None)
                elif registered[s] != events:
                    sel.modify(s, events, None)
                registered[s] = events
            times = [t for conn in self._conns for d in conn.dirs.values()
                     if (t := d.next_time(now)) is not None]
            timeout = max(0.0, min(times) - time.monotonic()) if times else None
            for key, events in sel.select(timeout):
                if key.data == "accept":
                    self._accept()
                elif key.data == "wake":
                    try:
                        while self._wake_r.recv(4096):
                            pass
                    except BlockingIOError:
                        pass
                else:
                    self._io(key.fileobj, events)  # type: ignore[arg-type]

    def _io(self, sock: socket.socket, events: int) -> None:
        conn = next((c for c in self._conns if sock in (c.client, c.server)), None)
        if conn is None:
            return
        now = time.monotonic()
        for d in conn.dirs.values():
            if events & selectors.EVENT_WRITE and d.dst is sock:
                d.blocked = False
            if events & selectors.EVENT_READ and d.src is sock and d.wants_read():
                try:
                    data = sock.recv(READ_SIZE)
                except BlockingIOError:
                    continue
                except OSError:  # the peer reset its side: reset the other side too
                    self._drop(conn, reset=True)
                    return
                if data:
                    d.on_data(data, now)
                else:
                    d.src_eof = True


def _reset(sock: socket.socket) -> None:
    """Close with an RST: SO_LINGER on, timeout 0."""
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()


# -- the command ---------------------------------------------------------------------------------------------
def _value(text: str) -> Any:
    if text.lower() in ("none", "null", "off"):
        return None
    if text.lower() in ("true", "yes", "on"):
        return True
    if text.lower() in ("false", "no"):
        return False
    return float(text)


def _apply(proxy: NetFault, words: Iterable[str]) -> None:
    words = list(words)
    direction = words.pop(0) if words and words[0] in (*DIRECTIONS, "both") else "both"
    changes = {}
    for word in words:
        key, sep, value = word.partition("=")
        if not sep:
            raise ValueError(f"expected KEY=VALUE, got {word!r}")
        changes[key] = _value(value)
    if "stall" in changes:
        changes["stall"] = bool(changes["stall"])
    proxy.set(direction, **changes)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="netfault", description=__doc__.splitlines()[0])
    p.add_argument("--listen", default="127.0.0.1:0", help="HOST:PORT to listen on, loopback (default "
                                                            "127.0.0.1:0, a free port)")
    p.add_argument("--target", required=True, help="HOST:PORT of the server, loopback")
    p.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay, each direction")
    p.add_argument("--jitter-ms", type=float, default=0.0, help="± uniform jitter (never reorders)")
    p.add_argument("--bandwidth-bps", type=float, default=None, help="cap in bits per second")
    p.add_argument("--corrupt-rate", type=float, default=0.0, help="probability a byte has a bit flipped")
    p.add_argument("--stall", action="store_true", help="start stalled")
    p.add_argument("--seed", type=int, default=0, help="seed of the jitter and the corruption")
    args = p.parse_args(argv)
    try:
        proxy = NetFault(parse_address(args.target), parse_address(args.listen), seed=args.seed,
                         delay_ms=args.delay_ms, jitter_ms=args.jitter_ms, bandwidth_bps=args.bandwidth_bps,
                         corrupt_rate=args.corrupt_rate, stall=args.stall)
    except (ValueError, OSError) as err:
        print(f"netfault: error: {err}", file=sys.stderr)
        return 2
    host, port = proxy.address
    print(f"listening on {'[' + host + ']' if ':' in host else host}:{port}", flush=True)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())

    def commands() -> None:
        for line in sys.stdin:
            words = line.split()
            if not words:
                continue
            try:
                if words[0] == "set":
                    _apply(proxy, words[1:])
                elif words[0] == "reset":
                    print(json.dumps({"reset": proxy.reset_connections()}), flush=True)
                elif words[0] == "stats":
                    print(json.dumps(proxy.stats()), flush=True)
                elif words[0] == "quit":
                    stop.set()
                    return
                else:
                    raise ValueError(f"unknown command {words[0]!r} (set, reset, stats, quit)")
            except (ValueError, TypeError) as err:
                print(f"netfault: error: {err}", file=sys.stderr, flush=True)

    threading.Thread(target=commands, daemon=True).start()
    while not stop.wait(0.5):
        pass
    proxy.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
