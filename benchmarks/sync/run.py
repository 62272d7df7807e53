"""The sync link measured against its peers, one run, written as JSON.

    .venv/bin/python benchmarks/sync/run.py --out benchmarks/results/sync.json [--quick] [-q]
    ballu-rt bench sync --out benchmarks/results/sync.json

- one-way latency (p50/p99) of a 64 B and a 4 KiB record from a writer on one bus to a reader on the other,
  through two ballu-syncd over loopback (encrypted: that is the only mode), and through the fault proxy
  (tests/netfault.py) at 5 ± 3 ms one way; the sender puts its CLOCK_MONOTONIC time in the record, the
  receiver subtracts it on arrival (one host: one clock), one record every 5 ms;
- stream throughput: records/s of 64 B records written as fast as the writer can, received complete;
- CPU of the two daemons per 1000 records/s (user + system time, at a paced 1000 records/s);
- side by side, in the same run and with the same records and pacing: raw TCP (a Python sender and
  receiver on loopback, length-prefixed: the floor of any TCP link), ZeroMQ PUSH/PULL over tcp (pyzmq) and
  Zenoh peer-to-peer put/subscribe (eclipse-zenoh), when installed.

Goal (issue 13): within 1.5× of raw TCP and ahead of ZeroMQ and Zenoh at p50, with encryption on. The machine
is shared (2 cores): read the numbers as this machine's.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import secrets
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

REPO = Path(__file__).resolve().parents[2]
SIZES = (64, 4096)
CLK_TCK = os.sysconf("SC_CLK_TCK")
QUIET = False


def summary_us(lat_ns: list[int]) -> dict[str, float]:
    v = np.asarray(lat_ns, dtype=float) * 1e-3
    if not len(v):
        return {"n": 0}
    return {"n": len(v), "p50_us": float(np.percentile(v, 50)), "p99_us": float(np.percentile(v, 99)),
            "max_us": float(v.max())}


def netfault() -> Any:
    """tests/netfault.py, the fault proxy of the test suite (a file of the checkout, not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("ballu_netfault", REPO / "tests" / "netfault.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cpu_s(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / CLK_TCK


def channels_file(tmp: Path) -> Path:
    text = "channels:\n"
    for size in SIZES:
        text += f"  b{size}:\n    kind: stream\n    capacity: 4096\n    fields:\n      t_ns: int64\n"
        text += f"      pad: \"uint8[{size - 8}]\"\n"
    path = tmp / "channels.yaml"
    path.write_text(text)
    return path


class Link:
    """Two buses and two ballu-syncd between them (through a proxy when given)."""

    def __init__(self, tmp: Path, proxy: dict[str, Any] | None = None, spin_us: int = 0,
                 cpus: set[int] | None = None) -> None:
        from ballu_rt.bus import Bus, ChannelTable
        from ballu_rt.bus.binaries import binary

        table = ChannelTable.load(channels_file(tmp))
        tag = f"{os.getpid()}{secrets.token_hex(2)}"
        self.a_ns, self.b_ns = f"bsa{tag}", f"bsb{tag}"
        self.a = Bus.create(self.a_ns, table, replace_stale=True)
        self.b = Bus.create(self.b_ns, table, replace_stale=True)
        key = tmp / f"key{tag}"
        fd = os.open(key, os.O_CREAT | os.O_WRONLY | os.O_EXCL, 0o600)
        os.write(fd, (secrets.token_hex(32) + "\n").encode())
        os.close(fd)
        port = free_port()
        self.proxy = None
        target = ("127.0.0.1", port)
        if proxy is not None:
            self.proxy = netfault().NetFault(target)
            self.proxy.set(**proxy)
            target = self.proxy.address
        chans = ",".join(f"b{s}" for s in SIZES)
        exe = str(binary("ballu-syncd"))
        common = ["--key", str(key), "--link-channel", "", "-q", "--spin-us", str(spin_us)]
        pin = None if cpus is None else (lambda: os.sched_setaffinity(0, cpus))
        self.procs = [
            subprocess.Popen([exe, "-n", self.a_ns, "--listen", f"127.0.0.1:{port}", "--send", chans,
                              *common], preexec_fn=pin),
            subprocess.Popen([exe, "-n", self.b_ns, "--connect", f"{target[0]}:{target[1]}", "--recv", chans,
                              *common], preexec_fn=pin),
        ]
        self.wait_up()

    def wait_up(self) -> None:
        w, r = self.a.writer("b64"), self.b.reader("b64")
        rec = np.zeros(1, w.dtype)
        end = time.monotonic() + 20
        while time.monotonic() < end:
            w.write_many(rec)
            if (b := r.wait(timeout_s=0.1)) is not None and len(b.seqs):
                break
        else:
            raise RuntimeError("the sync link did not come up")
        self.writers = {s: (w if s == 64 else self.a.writer(f"b{s}")) for s in SIZES}
        time.sleep(0.2)

    def close(self) -> None:
        from ballu_rt.bus import Bus

        for p in self.procs:
            p.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=10)
        if self.proxy is not None:
            self.proxy.close()
        Bus.remove(self.a_ns)
        Bus.remove(self.b_ns)


def sync_latency(link: Link, size: int, n: int, period_s: float) -> dict[str, float]:
    w = link.writers[size]
    r = link.b.reader(f"b{size}")
    lat: list[int] = []
    rec = np.zeros(1, w.dtype)
    for _ in tqdm(range(n), desc=f"sync {size} B", disable=QUIET, leave=False):
        rec["t_ns"] = time.monotonic_ns()
        w.write_many(rec)
        b = r.wait(timeout_s=2.0)
        now = time.monotonic_ns()
        if b is not None:
            lat.extend(int(now - t) for t in b.records["t_ns"].tolist())
        time.sleep(period_s)
    return summary_us(lat)


def sync_throughput(link: Link, total: int) -> dict[str, float]:
    """Records/s through the link, the writer kept at most half a ring ahead of the far reader (so that no
    record is lost to the sender's ring lapping its own reader: a loss would not be throughput)."""
    w, r = link.writers[64], link.b.reader("b64")
    recs = np.zeros(256, w.dtype)
    got = lost = sent = 0
    t0 = time.monotonic()
    while got + lost < total and time.monotonic() - t0 < 120:
        if sent < total and sent - (got + lost) < 2048:
            w.write_many(recs)
            sent += len(recs)
        b = r.wait(timeout_s=0.5) if sent - (got + lost) >= 2048 or sent >= total else r.read_new()
        if b is not None:
            got += len(b.seqs)
            lost += b.lost
    dt = time.monotonic() - t0
    return {"records": sent, "received": got, "lost": lost, "seconds": dt, "records_per_s": got / dt,
            "mb_per_s": got * 64 / dt / 1e6}


def sync_cpu(link: Link, rate_hz: float, seconds: float) -> dict[str, float]:
    w, r = link.writers[64], link.b.reader("b64")
    rec = np.zeros(1, w.dtype)
    c0 = [cpu_s(p.pid) for p in link.procs]
    t0 = time.monotonic()
    k = 0
    while (now := time.monotonic()) - t0 < seconds:
        target = t0 + k / rate_hz
        if now < target:
            time.sleep(target - now)
        w.write_many(rec)
        r.read_new()
        k += 1
    dt = time.monotonic() - t0
    cpu = sum(cpu_s(p.pid) - c for p, c in zip(link.procs, c0, strict=True)) / dt
    return {"rate_hz": k / dt, "cpu_fraction_of_one_core_both_daemons": cpu,
            "cpu_per_1k_records_per_s": cpu / (k / dt / 1000)}


# -- peers ------------------------------------------------------------------------------------------------
def raw_tcp_latency(size: int, n: int, period_s: float) -> dict[str, float]:
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    lat: list[int] = []
    ready = threading.Event()

    def receiver() -> None:
        conn, _ = srv.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        ready.set()
        buf = b""
        while len(lat) < n:
            chunk = conn.recv(65536)
            if not chunk:
                return
            buf += chunk
            while len(buf) >= 4 + size:
                (ln,) = struct.unpack_from("<I", buf)
                frame, buf = buf[4:4 + ln], buf[4 + ln:]
                lat.append(time.monotonic_ns() - struct.unpack_from("<q", frame)[0])
        conn.close()

    th = threading.Thread(target=receiver)
    th.start()
    c = socket.create_connection(srv.getsockname())
    c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    ready.wait(5)
    pad = bytes(size - 8)
    for _ in range(n):
        c.sendall(struct.pack("<Iq", size, time.monotonic_ns()) + pad)
        time.sleep(period_s)
    th.join(10)
    c.close()
    srv.close()
    return summary_us(lat)


def zmq_latency(size: int, n: int, period_s: float) -> dict[str, Any]:
    try:
        import zmq
    except ModuleNotFoundError:
        return {"skipped": "pyzmq not installed"}
    ctx = zmq.Context()
    pull = ctx.socket(zmq.PULL)
    port = pull.bind_to_random_port("tcp://127.0.0.1")
    push = ctx.socket(zmq.PUSH)
    push.connect(f"tcp://127.0.0.1:{port}")
    time.sleep(0.2)
    pad = bytes(size - 8)
    lat: list[int] = []
    for _ in range(n):
        push.send(struct.pack("<q", time.monotonic_ns()) + pad)
        if pull.poll(2000):
            m = pull.recv()
            lat.append(time.monotonic_ns() - struct.unpack_from("<q", m)[0])
        time.sleep(period_s)
    push.close(0)
    pull.close(0)
    ctx.term()
    return summary_us(lat)


def zenoh_latency(size: int, n: int, period_s: float) -> dict[str, Any]:
    try:
        import zenoh
    except ModuleNotFoundError:
        return {"skipped": "eclipse-zenoh not installed"}
    port = free_port()
    c1, c2 = zenoh.Config(), zenoh.Config()
    c1.insert_json5("mode", '"peer"')
    c1.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c1.insert_json5("scouting/multicast/enabled", "false")
    c2.insert_json5("mode", '"peer"')
    c2.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c2.insert_json5("scouting/multicast/enabled", "false")
    lat: list[int] = []
    got = threading.Event()
    with zenoh.open(c1) as s1, zenoh.open(c2) as s2:
        def on(sample: Any) -> None:
            lat.append(time.monotonic_ns() - struct.unpack_from("<q", bytes(sample.payload.to_bytes()))[0])
            got.set()

        sub = s1.declare_subscriber("ballu/bench", on)
        pub = s2.declare_publisher("ballu/bench")
        time.sleep(1.0)
        pad = bytes(size - 8)
        for _ in range(n):
            got.clear()
            pub.put(struct.pack("<q", time.monotonic_ns()) + pad)
            got.wait(2.0)
            time.sleep(period_s)
        sub.undeclare()
    return summary_us(lat)


def main() -> int:
    global QUIET
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--out", type=Path, default=REPO / "benchmarks" / "results" / "sync.json")
    p.add_argument("--quick", action="store_true", help="fewer samples (a smoke run)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.add_argument("--spin-us", type=int, default=0, help="ballu-syncd --spin-us: busy-wait before sleeping")
    a = p.parse_args()
    QUIET = a.quiet
    n = 200 if a.quick else 1000
    period = 0.005
    tmp = Path(tempfile.mkdtemp(prefix="ballu-bench-sync-"))
    result: dict[str, Any] = {
        "machine": {"platform": platform.platform(), "cores": os.cpu_count(),
                    "python": platform.python_version()},
        "samples": n, "period_s": period, "spin_us": a.spin_us, "latency": {}, "throughput": {}, "cpu": {}}
    lat = result["latency"]
    link = Link(tmp, spin_us=a.spin_us)
    try:
        for size in SIZES:
            lat[f"ballu-syncd loopback {size} B"] = sync_latency(link, size, n, period)
        result["throughput"]["ballu-syncd loopback 64 B"] = sync_throughput(link,
                                                                            20_000 if a.quick else 200_000)
        result["cpu"]["ballu-syncd 1000 records/s"] = sync_cpu(link, 1000.0, 3.0 if a.quick else 10.0)
    finally:
        link.close()
    link = Link(tmp, proxy={"delay_ms": 5, "jitter_ms": 3}, spin_us=a.spin_us)
    try:
        for size in SIZES:
            lat[f"ballu-syncd proxy 5±3 ms {size} B"] = sync_latency(link, size, n // 2, period)
    finally:
        link.close()
    for size in SIZES:
        lat[f"raw TCP loopback {size} B"] = raw_tcp_latency(size, n, period)
        lat[f"ZeroMQ PUSH/PULL tcp loopback {size} B"] = zmq_latency(size, n, period)
        lat[f"Zenoh peer tcp loopback {size} B"] = zenoh_latency(size, n, period)
    # The same rows with every process and thread on one CPU: what a wake-up costs when it need not cross to
    # another (on this VM a cross-CPU wake-up of an idle vCPU is slow; a record through ballu-syncd takes
    # three of them, raw TCP's receiver one, in the writer's own process).
    pinned = result["pinned_cpu0"] = {}
    everything = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {0})
    try:
        link = Link(tmp, spin_us=a.spin_us, cpus={0})
        try:
            pinned["ballu-syncd loopback 64 B"] = sync_latency(link, 64, n, period)
        finally:
            link.close()
        pinned["raw TCP loopback 64 B"] = raw_tcp_latency(64, n, period)
        pinned["ZeroMQ PUSH/PULL tcp loopback 64 B"] = zmq_latency(64, n, period)
        pinned["Zenoh peer tcp loopback 64 B"] = zenoh_latency(64, n, period)
    finally:
        os.sched_setaffinity(0, everything)
    goal = {}
    for size in SIZES:
        ours = lat[f"ballu-syncd loopback {size} B"].get("p50_us")
        floor = lat[f"raw TCP loopback {size} B"].get("p50_us")
        peers = {k: v.get("p50_us") for k, v in lat.items()
                 if str(size) in k and ("ZeroMQ" in k or "Zenoh" in k)}
        goal[f"{size} B"] = {"ballu_p50_over_raw_tcp": ours / floor if ours and floor else None,
                             "within_1_5x_of_raw_tcp": bool(ours and floor and ours <= 1.5 * floor),
                             "ahead_of": {k: bool(ours and v and ours < v) for k, v in peers.items()}}
    one_cpu = result["pinned_cpu0"]
    ours, floor = (one_cpu[f"{k} loopback 64 B"].get("p50_us") for k in ("ballu-syncd", "raw TCP"))
    goal["64 B on CPU 0"] = {"ballu_p50_over_raw_tcp": ours / floor if ours and floor else None,
                             "within_1_5x_of_raw_tcp": bool(ours and floor and ours <= 1.5 * floor),
                             "ahead_of": {k: bool(ours and v.get("p50_us") and ours < v["p50_us"])
                                          for k, v in result["pinned_cpu0"].items()
                                          if "ZeroMQ" in k or "Zenoh" in k}}
    result["goal"] = goal
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=2) + "\n")
    for k, v in [*lat.items(), *((f"{k} (CPU 0)", v) for k, v in result["pinned_cpu0"].items())]:
        if "p50_us" in v:
            print(f"{k:<48} p50 {v['p50_us']:8.1f} µs  p99 {v['p99_us']:8.1f} µs")
        else:
            print(f"{k:<48} {v}")
    t = result["throughput"]["ballu-syncd loopback 64 B"]
    c = result["cpu"]["ballu-syncd 1000 records/s"]
    print(f"throughput {t['records_per_s']:.0f} records/s; "
          f"CPU {c['cpu_per_1k_records_per_s'] * 100:.1f} % of a "
          f"core per 1k records/s (both daemons); results: {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
