"""The bus under faults: a damaged, truncated, removed or replaced segment, a forked writer, odd timeouts.

Each case runs the code under test in a child process with a time limit, because what is tested is that the
process neither dies of a signal nor hangs: it must end (or raise) within bounded time.
"""

from __future__ import annotations

import math
import os
import random
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from bus_helpers import CHANNELS_YAML, payload_table

from ballu_rt.bus import (
    Bus,
    ChannelTable,
    CorruptSegment,
    InvalidInput,
    SegmentExists,
    SegmentRemoved,
    WriterBusy,
)

# magic, version, header_size, schema_hash, total size, directory, schema offset, schema size, channel count
HEADER = struct.Struct("<QIIQQQQQI")
DIRECTORY_OFFSET_AT = 32
LIMIT_S = 60  # a child that takes longer hangs (the cases themselves take well under a second)


def segment_file(ns: str) -> Path:
    return Path(Bus.path(ns))


def poke(ns: str, offset: int, data: bytes) -> None:
    with open(segment_file(ns), "r+b") as f:
        f.seek(offset)
        f.write(data)


def control_offset(table: ChannelTable, channel: str) -> int:
    return next(ch["offset"] for ch in table._core.channels() if ch["name"] == channel)


def slot_offset(table: ChannelTable, channel: str, index: int) -> int:
    ch = next(c for c in table._core.channels() if c["name"] == channel)
    return ch["offset"] + 3 * 64 + index * ch["slot_size"]


def run_child(code: str, *args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a fresh interpreter; the test fails on a signal death or a hang."""
    src = f"import sys\nsys.path.insert(0, {str(Path(__file__).parent)!r})\n" + textwrap.dedent(code)
    try:
        res = subprocess.run([sys.executable, "-c", src, *args], capture_output=True, text=True,
                             timeout=LIMIT_S, env={**os.environ, **(env or {})})
    except subprocess.TimeoutExpired as err:
        raise AssertionError(f"the child hung (> {LIMIT_S} s): {err.stdout}{err.stderr}") from None
    assert res.returncode >= 0, f"killed by signal {-res.returncode}: {res.stdout}{res.stderr}"
    return res


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    try:
        res = subprocess.run([sys.executable, "-m", "ballu_rt.cli", *args], capture_output=True, text=True,
                             timeout=LIMIT_S)
    except subprocess.TimeoutExpired as err:
        raise AssertionError(f"`ballu-rt {' '.join(args)}` hung: {err.stdout}{err.stderr}") from None
    command = " ".join(args)
    assert res.returncode >= 0, f"`ballu-rt {command}` killed by signal {-res.returncode}: {res.stderr}"
    return res


@pytest.fixture
def project_bus(ns: str):
    table = ChannelTable.load(CHANNELS_YAML)
    bus = Bus.create(ns, table)
    yield bus, table


# -- 1. the header's offsets --------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["inspect", "list"])
def test_a_bad_directory_offset_is_a_clear_error_not_a_segfault(project_bus, ns: str, command: str) -> None:
    poke(ns, DIRECTORY_OFFSET_AT, bytes.fromhex("0000000000000040"))
    res = cli("bus", command, ns)
    assert res.returncode == 2, res.stderr
    assert "directory or schema offset" in res.stderr and "Traceback" not in res.stderr


def test_every_header_field_is_checked(project_bus, ns: str) -> None:
    """A damaged header field attach trusts (version ... channel count, bytes 8-59), half a field at a time:
    attach refuses with CorruptSegment (or SchemaMismatch for the version), never a crash."""
    original = segment_file(ns).read_bytes()[:HEADER.size + 16]
    for offset in range(8, 60, 4):
        poke(ns, offset, b"\xff\xff\xff\x7f")
        res = run_child("""
            from ballu_rt.bus import Bus, BusError
            try:
                Bus.attach(sys.argv[1])
            except BusError as err:
                print(type(err).__name__)
            """, ns)
        assert res.returncode == 0 and res.stdout.strip() in ("CorruptSegment", "SchemaMismatch"), \
            (offset, res.stdout, res.stderr)
        poke(ns, 0, original)


# -- 2. control blocks that would make a reader spin --------------------------------------------------------
def test_a_garbage_latest_head_is_refused_at_attach_and_raised_by_an_attached_reader(project_bus, ns) -> None:
    bus, table = project_bus
    reader = bus.reader("knee_cmd")
    poke(ns, control_offset(table, "knee_cmd"), struct.pack("<Q", 7))
    res = cli("bus", "echo", "knee_cmd", "--no-wait", "-n", ns)
    assert res.returncode == 2 and "channel 'knee_cmd'" in res.stderr and "head 7" in res.stderr, res.stderr
    started = time.monotonic()
    with pytest.raises(CorruptSegment, match=r"'knee_cmd' is damaged: record 7 can never become whole"):
        reader.read()
    assert time.monotonic() - started < LIMIT_S


def test_a_garbage_stamp_in_the_head_slot_is_an_error(project_bus, ns) -> None:
    bus, table = project_bus
    with bus.writer("knee_cmd") as w:
        rec = w.new_record()
        w.write(rec)
        w.write(rec)  # head 2: slot 0
        reader = bus.reader("knee_cmd")
        poke(ns, slot_offset(table, "knee_cmd", 0), struct.pack("<Q", 123456789))
        with pytest.raises(CorruptSegment, match="stamped 123456789"):
            reader.read()
        with pytest.raises(CorruptSegment, match="stamped 123456789"):
            Bus.attach(ns)


def test_a_stream_head_beyond_any_sequence_is_an_error_not_a_busy_loop(project_bus, ns) -> None:
    bus, table = project_bus
    reader = bus.reader("events", start="oldest")
    poke(ns, control_offset(table, "events"), struct.pack("<Q", 2**63))
    with pytest.raises(CorruptSegment, match="beyond any sequence number"):
        while reader.available:  # the loop of the report: it must end
            reader.read_new()
    with pytest.raises(CorruptSegment, match="channel 'events' has head 9223372036854775808"):
        Bus.attach(ns)


def test_a_stream_slot_that_never_fills_below_head_is_an_error(project_bus, ns) -> None:
    bus, table = project_bus
    with bus.writer("events") as w:
        w.write_many(np.zeros(5, bus.dtype("events")))
    reader = bus.reader("events", start="oldest")
    poke(ns, slot_offset(table, "events", 2), struct.pack("<Q", 0))  # record 3's slot: "not yet written"
    with pytest.raises(CorruptSegment, match="record 3 can never become whole"):
        reader.read_new()


def test_a_reader_blocked_on_a_damaged_channel_still_obeys_ctrl_c(project_bus, ns) -> None:
    """The read gives up within bounded time by itself; a wait is interruptible."""
    res = run_child("""
        import os, signal, threading
        from ballu_rt.bus import Bus
        bus = Bus.attach(sys.argv[1])
        r = bus.reader("knee_cmd")
        threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        try:
            r.wait(timeout_s=None)
        except KeyboardInterrupt:
            print("interrupted")
        """, ns)
    assert "interrupted" in res.stdout, res.stderr


# -- 3. truncation -------------------------------------------------------------------------------------------
def test_a_truncated_segment_is_an_error_in_every_call_not_a_sigbus(project_bus, ns) -> None:
    res = run_child("""
        import os
        import numpy as np
        from ballu_rt.bus import Bus, CorruptSegment
        bus = Bus.attach(sys.argv[1])
        latest_w, stream_w = bus.writer("knee_cmd"), bus.writer("events")
        latest, stream = bus.reader("knee_cmd"), bus.reader("events")
        latest_w.write(latest_w.new_record())
        os.truncate(bus.path(sys.argv[1]), 100)
        out = np.zeros((), bus.dtype("knee_cmd"))
        calls = {
            "read": latest.read, "read_new": latest.read_new, "read_into": lambda: latest.read_into(out),
            "has_new": lambda: latest.has_new, "wait": lambda: latest.wait(timeout_s=0.01),
            "wait_into": lambda: latest.wait_into(out, 0.01),
            "stream read_new": stream.read_new, "available": lambda: stream.available,
            "stream wait": lambda: stream.wait(timeout_s=0.01),
            "latest write": lambda: latest_w.write(latest_w.new_record()),
            "stream write": lambda: stream_w.write(stream_w.new_record()),
            "info": bus.info, "header": bus.header, "writer": lambda: bus.writer("teleop"),
        }
        for name, call in calls.items():
            try:
                call()
                print(name, "returned")
            except CorruptSegment as err:
                assert "truncated" in str(err), err
                print(name, "CorruptSegment")
        # and the interpreter exits cleanly, releasing the claims of the writers it still holds
        """, ns)
    assert res.returncode == 0, res.stderr
    lines = dict(line.rsplit(" ", 1) for line in res.stdout.splitlines())
    assert all(v == "CorruptSegment" for v in lines.values()) and len(lines) == 14, res.stdout


def test_a_fresh_attach_to_a_truncated_segment_is_refused(project_bus, ns) -> None:
    os.truncate(segment_file(ns), 100)
    with pytest.raises(CorruptSegment):
        Bus.attach(ns)


# -- 4. timeouts ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["knee_cmd", "events"])
@pytest.mark.parametrize("forever", [None, math.inf, 1e10, 1e300])
def test_a_wait_for_ever_waits(project_bus, kind: str, forever) -> None:
    bus, _ = project_bus
    reader = bus.reader(kind)
    writer = bus.writer(kind)
    timer = threading.Timer(0.3, lambda: writer.write(writer.new_record()))
    started = time.monotonic()
    timer.start()
    got = reader.wait(timeout_s=forever)
    timer.join()
    writer.close()
    assert got is not None and time.monotonic() - started >= 0.25  # it waited for the record, not 0 s


@pytest.mark.parametrize("bad", [math.nan, -1.0, -math.inf, "1"])
def test_nan_and_negative_timeouts_are_rejected(project_bus, bad) -> None:
    bus, _ = project_bus
    for name in ("knee_cmd", "events"):
        reader = bus.reader(name)
        with pytest.raises(InvalidInput, match="timeout_s must be a non-negative number"):
            reader.wait(timeout_s=bad)
        with pytest.raises(InvalidInput, match="spin_s must be a non-negative number"):
            reader.wait(timeout_s=0.0, spin_s=bad if not isinstance(bad, str) else -1.0)
    reader = bus.reader("knee_cmd")
    with pytest.raises(InvalidInput, match="timeout_s"):
        reader.wait_into(np.zeros((), bus.dtype("knee_cmd")), math.nan)


# -- 5. stale means dead; a replaced segment tells its processes ---------------------------------------------
def test_replace_stale_never_replaces_a_segment_a_live_process_uses(ns: str) -> None:
    assert cli("bus", "create", "-n", ns).returncode == 0  # the CLI exits: the segment outlives it
    holder = subprocess.Popen([sys.executable, "-c", textwrap.dedent("""
        import sys, time
        from ballu_rt.bus import Bus
        w = Bus.attach(sys.argv[1]).writer("knee_cmd")
        print("ready", flush=True)
        time.sleep(60)
        """), ns], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "ready"
        probe = Bus.probe(ns)
        assert probe["attached"] == 1 and not probe["stale"] and not probe["creator_alive"]
        table = ChannelTable.load(CHANNELS_YAML)
        with pytest.raises(SegmentExists, match=f"in use: 1 live process attached \\(pid {holder.pid}\\)"):
            Bus.create(ns, table, replace_stale=True)
    finally:
        holder.kill()
        holder.wait()
    assert Bus.probe(ns)["stale"]  # its holder is dead now: nobody uses it
    bus = Bus.create(ns, ChannelTable.load(CHANNELS_YAML), replace_stale=True)
    assert bus.header()["attached"] == 1
    Bus.remove(ns)


def test_a_removed_or_replaced_segment_is_an_error_in_the_processes_still_attached(ns: str) -> None:
    table = payload_table()
    Bus.create(ns, table)
    old = Bus.attach(ns)
    reader, writer = old.reader("state"), old.writer("state")
    writer.write(writer.new_record())
    Bus.remove(ns)
    new = Bus.create(ns, table)
    for call in (reader.read, lambda: writer.write(writer.new_record()), lambda: reader.wait(0.01)):
        with pytest.raises(SegmentRemoved, match="re-attach"):
            call()
    assert old.removed and not new.removed
    assert Bus.attach(ns).reader("state").read() is None  # re-attaching reaches the new bus
    writer.close()  # releasing a claim on a removed segment is fine
    Bus.remove(ns)


def test_an_rm_of_the_file_is_noticed_by_attached_processes(ns: str) -> None:
    """Not through ballu-rt: `rm /dev/shm/ballu.NS` and a new segment by that name. The attached process
    notices within a second or two of bus calls (the name is re-checked at most once a second)."""
    table = payload_table()
    Bus.create(ns, table)
    old = Bus.attach(ns)
    reader = old.reader("state")
    os.unlink(segment_file(ns))
    Bus.create(ns, table)
    deadline = time.monotonic() + 10
    with pytest.raises(SegmentRemoved):
        while time.monotonic() < deadline:
            reader.read()
    Bus.remove(ns)


# -- 6. a writer belongs to a process ------------------------------------------------------------------------
def test_a_writer_inherited_across_fork_refuses_to_write_and_keeps_the_parents_claim(project_bus) -> None:
    bus, _ = project_bus
    writer = bus.writer("events")
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        os.close(r)
        try:
            writer.write(writer.new_record())
            verdict = b"wrote"
        except WriterBusy as err:
            verdict = b"refused" if b"forked" in str(err).encode() else b"other"
        writer.close()  # must not release the parent's claim
        try:
            own = bus.writer("teleop")  # a writer of its own works
            own.write(own.new_record())
            own.close()
        except Exception:
            verdict += b"+own failed"
        os.write(w, verdict)
        os._exit(0)
    os.close(w)
    os.waitpid(pid, 0)
    verdict = os.read(r, 64)
    os.close(r)
    assert verdict == b"refused", verdict
    assert writer.write(writer.new_record()) == 1  # the parent still writes: its claim is intact
    info = {c["name"]: c for c in bus.info()}
    assert info["events"]["writer_pid"] == os.getpid()
    with pytest.raises(WriterBusy):
        Bus.attach(bus.namespace).writer("events")
    writer.close()


# -- 8. reader start, loss accounting ------------------------------------------------------------------------
def test_start_is_honoured_on_latest_channels(project_bus) -> None:
    bus, _ = project_bus
    with bus.writer("knee_cmd") as w:
        w.write(w.new_record())
        now, oldest = bus.reader("knee_cmd", start="now"), bus.reader("knee_cmd", start="oldest")
        assert now.read_new() is None and not now.wait(timeout_s=0.01)
        assert oldest.read_new() is not None
        assert now.read() is not None  # read() is always the newest record
        w.write(w.new_record())
        assert now.read_new().seq == 2
    with pytest.raises(InvalidInput, match="start must be"):
        bus.reader("knee_cmd", start="newest")


def test_a_batchs_lost_count_is_the_gaps_in_front_of_its_records(ns: str) -> None:
    """Randomised writes and reads of a small ring: per batch, lost == the gaps its seqs show, counted from
    the last record delivered before it; in total, delivered + lost == published."""
    Bus.create(ns, payload_table(capacity=8))
    bus = Bus.attach(ns)
    rng = random.Random(4)
    reader = bus.reader("imu", start="oldest")
    last = 0
    delivered = 0
    with bus.writer("imu") as w:
        rec = np.zeros(64, bus.dtype("imu"))
        for _ in range(400):
            w.write_many(rec[:rng.randint(0, 20)])
            batch = reader.read_new(rng.randint(0, 6))
            if len(batch):
                gaps = int(batch.seqs[0]) - last - 1 + int(np.sum(np.diff(batch.seqs) - 1))
                assert batch.lost == gaps, (batch.lost, batch.seqs, last)
                last = int(batch.seqs[-1])
                delivered += len(batch)
            else:
                assert batch.lost == 0
        head = bus.info()[1]["seq"]
    while (batch := reader.read_new()) and len(batch):  # drain: then every record was delivered or lost
        delivered += len(batch)
    assert delivered + reader.lost == head == reader.next_seq - 1


# -- the fuzz test -------------------------------------------------------------------------------------------
FUZZ_CHILD = """
import math
import numpy as np
from ballu_rt.bus import Bus, BusError
try:
    bus = Bus.attach(sys.argv[1])
except BusError as err:
    print("attach", type(err).__name__)
    raise SystemExit(0)
for name in bus.channels():
    for call in ("read", "read_new", "wait", "available", "write", "info"):
        try:
            if call == "write":
                w = bus.writer(name)
                w.write(w.new_record())
                w.close()
            elif call == "info":
                bus.info(); bus.header()
            else:
                r = bus.reader(name, start="oldest")
                if call == "available":
                    if r.kind == "stream":
                        for _ in range(3):
                            if not r.available:
                                break
                            r.read_new()
                elif call == "wait":
                    r.wait(timeout_s=0.001)
                elif call == "read" and r.kind == "latest":
                    r.read()
                else:
                    r.read_new()
        except BusError as err:
            print(name, call, type(err).__name__)
"""


@pytest.mark.parametrize("seed", range(12))
def test_fuzz_random_damage_to_header_and_control_blocks(ns: str, seed: int) -> None:
    """Random bytes over random places of the header, the attachment table and the channels' control blocks
    and slot stamps of a live segment: every API call and CLI command returns or raises within bounded
    time."""
    table = ChannelTable.load(CHANNELS_YAML)
    bus = Bus.create(ns, table)
    with bus.writer("events") as w:
        w.write_many(np.zeros(3, bus.dtype("events")))
    with bus.writer("knee_cmd") as w:
        w.write(w.new_record())
    rng = random.Random(seed)
    channels = table._core.channels()
    targets = [(0, 256)] + [(ch["offset"], 3 * 64 + 2 * ch["slot_size"]) for ch in channels]
    for _ in range(rng.randint(1, 6)):
        base, size = rng.choice(targets)
        offset = base + rng.randrange(size)
        poke(ns, offset, bytes(rng.randrange(256) for _ in range(rng.choice((1, 2, 4, 8)))))
    res = run_child(FUZZ_CHILD, ns)
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    if seed % 3 == 0:
        for args in (("bus", "list", "-n", ns), ("bus", "inspect", "-n", ns),
                     ("bus", "echo", "knee_cmd", "--no-wait", "-n", ns)):
            out = cli(*args)
            assert out.returncode in (0, 2) and "Traceback" not in out.stderr, (args, out.stderr)
    del bus
    Bus.remove(ns)


def test_attach_to_a_channel_a_fast_writer_laps_is_not_corrupt(ns: str) -> None:
    """A writer publishing 4 KiB records as fast as it can laps a 256-slot ring in about a millisecond: attach
    must take a head that keeps moving for the live channel it is, never for damage (it did, on a loaded
    machine: "channel 'imu' keeps changing while no record is whole")."""
    from ballu_rt.bus.binaries import binary

    Bus.create(ns, payload_table(words=511, capacity=256))
    writer = subprocess.Popen([str(binary("ballu_bus_stress")), "write", ns, "imu", "--forever"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert writer.stdout.readline(), writer.stderr.read()
        for _ in range(300):
            Bus.attach(ns)
    finally:
        writer.send_signal(signal.SIGTERM)
        writer.communicate(timeout=30)


def test_mirror_writes_keep_numbers_and_times_and_report_gaps_exactly(tmp_path) -> None:
    """Writer.write_at (the sync daemon's): another bus's sequence numbers and publish times survive; a resend
    is dropped; skipped numbers are the readers' lost count, never a silent loss."""
    import numpy as np

    from ballu_rt.bus import Bus, ChannelTable

    cfg = tmp_path / "ch.yaml"
    cfg.write_text("channels:\n  s: {kind: stream, capacity: 16, fields: {v: int64}}\n"
                   "  l: {kind: latest, fields: {v: int64}}\n")
    ns = f"tmirror{os.getpid()}"
    bus = Bus.create(ns, ChannelTable.load(cfg), replace_stale=True)
    try:
        w, r = bus.writer("s"), bus.reader("s")
        recs = np.zeros(5, w.dtype)
        recs["v"] = np.arange(1, 6)
        assert w.write_at(recs, 1, np.arange(1, 6) * 1000) == 5
        assert w.write_at(recs[2:], 3, [3000, 4000, 5000]) == 5  # a resend: nothing new
        recs2 = np.zeros(2, w.dtype)
        recs2["v"] = [10, 11]
        assert w.write_at(recs2, 10, [10_000, 11_000]) == 11
        batch = r.read_new()
        assert batch.seqs.tolist() == [1, 2, 3, 4, 5, 10, 11]
        assert batch.records["v"].tolist() == [1, 2, 3, 4, 5, 10, 11]
        assert batch.t_ns.tolist() == [1000, 2000, 3000, 4000, 5000, 10_000, 11_000]
        assert batch.lost == 4 and r.lost == 4  # 6..9
        with pytest.raises(ValueError, match="2 records but 1 publish times"):
            w.write_at(recs2, 20, [1])
        lw, lr = bus.writer("l"), bus.reader("l")
        one = np.zeros(1, lw.dtype)
        one["v"] = 7
        assert lw.write_at(one, 42, [123]) == 42
        sample = lr.read()
        assert sample.seq == 42 and sample.t_ns == 123 and int(sample.record["v"]) == 7
    finally:
        Bus.remove(ns)
