"""The fault-injecting proxy itself (tests/netfault.py): each fault does what it says, on loopback.

The timing checks are loose where the machine is shared (2 cores, other jobs): a median, not a maximum."""

from __future__ import annotations

import socket
import statistics
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from netfault import NetFault, parse_address
from waiting import wait_for

HERE = Path(__file__).resolve().parents[1]


class Server:
    """A loopback server that accepts connections and hands them to the test."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.address = self.sock.getsockname()

    def accept(self, timeout_s: float = 5.0) -> socket.socket:
        self.sock.settimeout(timeout_s)
        conn, _ = self.sock.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(timeout_s)
        return conn

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def link() -> Iterator[tuple[NetFault, socket.socket, socket.socket]]:
    """(proxy, client, server-side socket), connected through the proxy."""
    server = Server()
    proxy = NetFault(server.address, seed=1)
    client = socket.create_connection(proxy.address, timeout=5.0)
    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    peer = server.accept()
    yield proxy, client, peer
    for s in (client, peer):
        s.close()
    proxy.close()
    server.close()


def recv_exactly(sock: socket.socket, n: int) -> bytes:
    out = bytearray()
    while len(out) < n:
        chunk = sock.recv(min(65536, n - len(out)))
        if not chunk:
            raise EOFError(f"EOF after {len(out)} of {n} bytes")
        out += chunk
    return bytes(out)


def one_way_delays_ms(src: socket.socket, dst: socket.socket, count: int, spacing_s: float) -> list[float]:
    """Send ``count`` timestamped messages ``spacing_s`` apart; the delay of each, as ``dst`` reads it."""
    delays: list[float] = []

    def receive() -> None:
        for _ in range(count):
            (sent,) = struct.unpack("<q", recv_exactly(dst, 8))
            delays.append((time.perf_counter_ns() - sent) / 1e6)

    reader = threading.Thread(target=receive)
    reader.start()
    for _ in range(count):
        src.sendall(struct.pack("<q", time.perf_counter_ns()))
        time.sleep(spacing_s)
    reader.join(10)
    assert len(delays) == count
    return delays


def test_no_faults_forwards_both_ways_and_counts(link) -> None:
    proxy, client, peer = link
    client.sendall(b"hello")
    assert recv_exactly(peer, 5) == b"hello"
    peer.sendall(b"world!")
    assert recv_exactly(client, 6) == b"world!"
    # the counters are updated just after the send: the peer may read the bytes first
    stats = wait_for(lambda: (s := proxy.stats())["s2c"]["bytes_out"] == 6 and s, 5, "the counters")
    assert stats["c2s"]["bytes_out"] == stats["c2s"]["bytes_in"] == 5
    assert stats["connections"] == {"accepted": 1, "open": 1, "reset": 0, "refused": 0}


def test_delay_per_direction(link) -> None:
    proxy, client, peer = link
    proxy.set("c2s", delay_ms=5)
    proxy.set("s2c", delay_ms=15)
    up = statistics.median(one_way_delays_ms(client, peer, 25, 0.01))
    down = statistics.median(one_way_delays_ms(peer, client, 25, 0.01))
    assert abs(up - 5) < 2, up
    assert abs(down - 15) < 2, down
    proxy.set(delay_ms=0)
    assert statistics.median(one_way_delays_ms(client, peer, 10, 0.005)) < 2


def test_jitter_spreads_the_delay_but_never_reorders(link) -> None:
    proxy, client, peer = link
    proxy.set("c2s", delay_ms=6, jitter_ms=4)
    delays = one_way_delays_ms(client, peer, 40, 0.012)  # sparse: each message's own delay
    assert 1.5 < statistics.median(delays) < 8.5, delays
    assert max(delays) - min(delays) > 2.0, delays       # it does jitter
    assert min(delays) >= 2.0, delays  # never earlier than delay - jitter (a load only adds to it)
    # dense: 3000 small writes; every byte arrives, in order, though each chunk drew its own delay
    payload = b"".join(struct.pack("<I", i) for i in range(3000))
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(recv_exactly(peer, len(payload))))
    reader.start()
    for i in range(0, len(payload), 4):
        client.send(payload[i:i + 4])
    reader.join(10)
    assert got and got[0] == payload


def test_bandwidth_cap(link) -> None:
    proxy, client, peer = link
    rate_bps = 4_000_000
    proxy.set("c2s", bandwidth_bps=rate_bps)
    size = 400_000
    arrivals: list[tuple[float, int]] = []

    def receive() -> None:
        n = 0
        while n < size:
            chunk = peer.recv(65536)
            n += len(chunk)
            arrivals.append((time.perf_counter(), n))

    reader = threading.Thread(target=receive)
    reader.start()
    client.sendall(bytes(size))
    reader.join(10)
    (t0, n0), (t1, n1) = arrivals[0], arrivals[-1]
    measured = (n1 - n0) * 8 / (t1 - t0)
    assert abs(measured - rate_bps) / rate_bps < 0.2, measured
    wait_for(lambda: proxy.stats()["c2s"]["bytes_out"] == size, 5, "the counters")


def test_stall_keeps_the_connection_then_resumes(link) -> None:
    proxy, client, peer = link
    proxy.set(stall=True)
    client.sendall(b"held back")
    peer.settimeout(0.3)
    with pytest.raises(TimeoutError):
        peer.recv(100)
    assert proxy.stats()["c2s"] == {"bytes_in": 9, "bytes_out": 0, "corrupted": 0}
    proxy.set(stall=False)
    peer.settimeout(5)
    assert recv_exactly(peer, 9) == b"held back"
    peer.sendall(b"still up")
    assert recv_exactly(client, 8) == b"still up"


def test_a_stall_pushes_back_on_the_sender() -> None:
    """Stalled with a small buffer: the proxy stops reading, so the client's socket fills (as on WiFi)."""
    server = Server()
    with NetFault(server.address, buffer_bytes=64 * 1024, stall=True) as proxy:
        client = socket.create_connection(proxy.address, timeout=5.0)
        client.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 64 * 1024)
        peer = server.accept()
        client.setblocking(False)
        sent = 0
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            try:
                sent += client.send(bytes(65536))
            except BlockingIOError:
                time.sleep(0.05)
                try:
                    sent += client.send(bytes(65536))
                except BlockingIOError:
                    break
        assert time.monotonic() < deadline, "the sender never blocked"
        assert proxy.stats()["c2s"]["bytes_in"] < sent  # the rest waits in the client's and proxy's buffers
        proxy.set(stall=False)
        assert len(recv_exactly(peer, sent)) == sent
        client.close()
        peer.close()
    server.close()


def test_reset_is_seen_by_both_ends(link) -> None:
    proxy, client, peer = link
    client.sendall(b"ping")
    assert recv_exactly(peer, 4) == b"ping"
    assert proxy.reset_connections() == 1
    for sock in (client, peer):
        with pytest.raises(ConnectionResetError):
            sock.recv(100)
    stats = proxy.stats()["connections"]
    assert stats["reset"] == 1 and stats["open"] == 0


def test_a_reset_from_one_peer_resets_the_other_and_new_connections_work() -> None:
    server = Server()
    with NetFault(server.address) as proxy:
        client = socket.create_connection(proxy.address, timeout=5.0)
        peer = server.accept()
        client.sendall(b"x")
        assert recv_exactly(peer, 1) == b"x"
        peer.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        peer.close()  # the server resets its side
        with pytest.raises(ConnectionResetError):
            client.recv(100)
        client.close()
        again = socket.create_connection(proxy.address, timeout=5.0)
        peer2 = server.accept()
        again.sendall(b"y")
        assert recv_exactly(peer2, 1) == b"y"
        again.close()
        peer2.close()
    server.close()


def test_a_peer_that_closed_and_gets_data_resets_the_other_side() -> None:
    """The client closes (FIN) and the server still sends: the client's RST reaches the proxy, which resets
    the server's side too (and does not spin on the failing send)."""
    server = Server()
    with NetFault(server.address) as proxy:
        client = socket.create_connection(proxy.address, timeout=5.0)
        peer = server.accept()
        client.close()
        with pytest.raises((ConnectionResetError, BrokenPipeError)):
            for _ in range(200):
                peer.sendall(b"z" * 1000)
                time.sleep(0.005)
        wait_for(lambda: proxy.stats()["connections"]["open"] == 0, 5, "the connection to be dropped")
        peer.close()
    server.close()


def test_a_refused_target_resets_the_client() -> None:
    spare = socket.socket()
    spare.bind(("127.0.0.1", 0))
    port = spare.getsockname()[1]
    spare.close()  # nobody listens there now
    with NetFault(("127.0.0.1", port)) as proxy, pytest.raises(ConnectionResetError):
        try:  # on loopback the RST may come before connect() returns
            with socket.create_connection(proxy.address, timeout=5.0) as client:
                client.recv(10)
        finally:
            assert proxy.stats()["connections"]["refused"] == 1


def test_eof_is_passed_on_after_the_queued_bytes(link) -> None:
    proxy, client, peer = link
    proxy.set("c2s", delay_ms=20)
    client.sendall(b"last words")
    client.shutdown(socket.SHUT_WR)
    assert recv_exactly(peer, 10) == b"last words"
    assert peer.recv(100) == b""
    peer.sendall(b"reply")  # half-closed: the other direction still works
    assert recv_exactly(client, 5) == b"reply"


def corrupted(rate: float, seed: int, size: int, chunk: int) -> bytes:
    server = Server()
    with NetFault(server.address, seed=seed, corrupt_rate=rate) as proxy:
        client = socket.create_connection(proxy.address, timeout=5.0)
        peer = server.accept()
        got: list[bytes] = []
        reader = threading.Thread(target=lambda: got.append(recv_exactly(peer, size)))
        reader.start()
        for i in range(0, size, chunk):
            client.sendall(bytes(min(chunk, size - i)))
        reader.join(10)
        assert proxy.stats()["c2s"]["corrupted"] == sum(b != 0 for b in got[0])  # counted as read
        client.close()
        peer.close()
    server.close()
    return got[0]


def test_corruption_flips_one_bit_in_bytes_at_the_rate_seeded() -> None:
    size, rate = 200_000, 0.01
    data = corrupted(rate, seed=7, size=size, chunk=4096)
    changed = [b for b in data if b]
    assert abs(len(changed) - rate * size) < 0.2 * rate * size, len(changed)
    assert all(bin(b).count("1") == 1 for b in changed)  # one bit flipped per corrupted byte
    # the same seed corrupts the same bytes, however the stream is chunked; another seed others
    assert corrupted(rate, seed=7, size=size, chunk=1000) == data
    assert corrupted(rate, seed=8, size=size, chunk=4096) != data
    assert corrupted(0.0, seed=7, size=10_000, chunk=4096) == bytes(10_000)


def test_only_loopback_and_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="loopback"):
        NetFault(("8.8.8.8", 53))
    with pytest.raises(ValueError, match="loopback"):
        NetFault(("127.0.0.1", 9), listen=("0.0.0.0", 0))
    with NetFault(("127.0.0.1", 9)) as proxy:
        for bad in ({"delay_ms": -1}, {"corrupt_rate": 2}, {"bandwidth_bps": 0}, {"jitter_ms": float("nan")}):
            with pytest.raises(ValueError):
                proxy.set(**bad)
        with pytest.raises(ValueError, match="direction"):
            proxy.set("up", delay_ms=1)
    assert parse_address("[::1]:80") == ("::1", 80)
    with pytest.raises(ValueError):
        parse_address("localhost")


def test_runs_as_a_command_with_commands_on_stdin() -> None:
    server = Server()
    proc = subprocess.Popen([sys.executable, str(HERE / "netfault.py"), "--listen", "127.0.0.1:0", "--target",
                             f"127.0.0.1:{server.address[1]}", "--delay-ms", "5", "--jitter-ms", "3"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdin is not None
        line = proc.stdout.readline()
        assert line.startswith("listening on 127.0.0.1:"), line
        client = socket.create_connection(parse_address(line.split()[-1]), timeout=5.0)
        peer = server.accept()
        client.sendall(b"abc")
        assert recv_exactly(peer, 3) == b"abc"
        proc.stdin.write("set c2s stall=1\nstats\n")
        proc.stdin.flush()
        stats = proc.stdout.readline()
        assert '"bytes_out": 3' in stats, stats
        proc.stdin.write("reset\n")
        proc.stdin.flush()
        assert proc.stdout.readline().strip() == '{"reset": 1}'
        with pytest.raises(ConnectionResetError):
            client.recv(10)
        proc.stdin.write("quit\n")
        proc.stdin.flush()
        assert proc.wait(10) == 0
    finally:
        proc.kill()
        proc.wait()
        server.close()
