"""Two real ballu-syncd processes: a channel received under another local name (the robot's ``events`` as the
workstation's ``robot_events``: ``events`` has one writer per bus, the supervisor), on either side's option;
and a sender whose bus was recreated (its supervisor restarted, numbers from 1 again): the receiver writes the
new records after its head, not dropping them as duplicates, and a restarted receiver keeps that mapping."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from ballu_rt.bus import Bus, ChannelTable
from ballu_rt.config.paths import find_config_file
from ballu_rt.node import heartbeat as hb
from waiting import wait_for

from .test_syncd import Host, free_port, key_file


def table_with_robot_events() -> ChannelTable:
    doc = yaml.safe_load(Path(find_config_file("channels.yaml")).read_text())
    chans = doc.get("channels", doc)
    chans["robot_events"] = dict(chans["events"])
    return ChannelTable.from_dict(doc, "channels.yaml + robot_events")


@pytest.fixture
def pair(tmp_path):
    table = table_with_robot_events()
    robot, ws = Host("rrob", table), Host("rws", table)
    port = free_port()
    key = key_file(tmp_path / "sync.key")
    yield robot, ws, port, key, table
    for h in (robot, ws):
        if h.proc is not None:
            h.proc.kill()
            h.proc.wait()
        Bus.remove(h.ns)
        Path(f"/dev/shm/ballu-sync.{h.ns}.sync.epochs").unlink(missing_ok=True)


def event(w, code: int) -> None:
    rec = w.new_record()
    rec["code"] = code
    rec["severity"] = 1
    w.write(rec)


@pytest.mark.parametrize("spelling", ["receiver", "sender"])
def test_a_channel_is_received_under_another_name(tmp_path, pair, spelling) -> None:
    robot, ws, port, key, _ = pair
    send = "imu,events" if spelling == "receiver" else "imu,events=robot_events"
    recv = "imu,events=robot_events" if spelling == "receiver" else "imu,robot_events"
    robot.start(tmp_path, "--listen", f"127.0.0.1:{port}", "--key", str(key), "--send", send)
    wait_for(lambda: "listening" in robot.output(), 10, "the robot side listening")
    ws.start(tmp_path, "--connect", f"127.0.0.1:{port}", "--key", str(key), "--recv", recv)
    wait_for(lambda: (r := ws.link()) is not None and bool(r["connected"]), 10, "the link up")
    ev = robot.bus.writer("events")
    mine = ws.bus.writer("events")  # the workstation's own events: its supervisor's, untouched by the link
    event(mine, 7)
    for code in (100, 101, 102):
        event(ev, code)
    dst = ws.bus.reader("robot_events", start="oldest")
    got: list[int] = []

    def drain() -> bool:
        b = dst.read_new()
        got.extend(b.records["code"].tolist() if b is not None else [])
        return len(got) >= 3

    wait_for(drain, 10, "the robot's events as robot_events")
    assert got == [100, 101, 102]
    own = ws.bus.reader("events", start="oldest").read_new()
    assert own.records["code"].tolist() == [7]
    assert robot.stop() == 0 and ws.stop() == 0


def imu(w, first: int, count: int) -> None:
    rec = np.zeros(count, w.dtype)
    rec["temp_c"] = np.arange(first, first + count)
    w.write_many(rec)


def test_a_recreated_sender_bus_is_mirrored_after_the_receivers_head(tmp_path, pair) -> None:
    robot, ws, port, key, table = pair
    robot.start(tmp_path, "--listen", f"127.0.0.1:{port}", "--key", str(key), "--send", "imu")
    wait_for(lambda: "listening" in robot.output(), 10, "the robot side listening")
    ws_args = ("--connect", f"127.0.0.1:{port}", "--key", str(key), "--recv", "imu")
    ws.start(tmp_path, *ws_args)
    wait_for(lambda: (r := ws.link()) is not None and bool(r["connected"]), 10, "the link up")
    dst = ws.bus.reader("imu", start="oldest")
    temps: list[float] = []
    seqs: list[int] = []

    def drain(n: int):
        def more() -> bool:
            b = dst.read_new()
            if b is not None:
                temps.extend(b.records["temp_c"].tolist())
                seqs.extend(b.seqs.tolist())
            return len(temps) >= n
        return more

    imu(robot.bus.writer("imu"), 1, 40)
    wait_for(drain(40), 10, "40 records of the first bus")
    # The robot's supervisor restarts: the bus is recreated (numbers start at 1 again). The robot's daemon
    # stays up and attaches to the new bus; the workstation's sees a new bus epoch.
    Bus.remove(robot.ns)
    robot.bus = Bus.create(robot.ns, hb.with_heartbeats(table, ["sync"]))
    wait_for(lambda: "attached to the new bus" in robot.output(), 10, "the robot's daemon on the new bus")
    imu(robot.bus.writer("imu"), 1001, 25)
    wait_for(drain(65), 15, "25 records of the new bus")
    assert temps == [*range(1, 41), *range(1001, 1026)]
    # No loss is made up for the switch: local numbers go on 41, 42, ... (what the old bus never sent is
    # unknown to anyone now); the log says what happened.
    assert seqs == list(range(1, 66))
    assert "the peer's bus was recreated" in ws.output()
    # A restarted receiver keeps the mapping (its epoch file): new records land after its head, none twice.
    assert ws.stop() == 0
    ws.start(tmp_path, *ws_args)
    wait_for(lambda: (r := ws.link()) is not None and bool(r["connected"]), 10, "the link up again")
    imu(robot.bus.writer("imu"), 2001, 5)
    wait_for(drain(70), 10, "5 more records")
    assert temps[65:] == list(range(2001, 2006)) and seqs == list(range(1, 71))
    assert robot.stop() == 0 and ws.stop() == 0
