"""The off-board architecture end to end, here (config/hil-offboard-*.yaml): the simulated robot with its
on-board drivers in one namespace, the controller and the logger in another, ballu-syncd between them
through a proxy at 5 ± 3 ms one way. The robot walks with the controller on the workstation's side of the
link, and the workstation's log holds every robot sensor record."""

from __future__ import annotations

import json
import os
import secrets
import socket

import numpy as np
import pytest

from ballu_rt.log import read_log
from netfault import NetFault

from .conftest import REPO

pytestmark = pytest.mark.slow


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def launch_copy(tmp_path, name: str, key, address: str) -> object:
    """The repository's launch file, in tmp_path, with this test's key and addresses."""
    text = (REPO / "config" / f"hil-offboard-{name}.yaml").read_text()
    text = text.replace("channels: channels.yaml", f"channels: {REPO / 'config' / 'channels.yaml'}")
    text = text.replace("key_file: ~/.config/ballu-rt/sync.key", f"key_file: {key}")
    text = text.replace("127.0.0.1:7447", address)
    path = tmp_path / f"hil-offboard-{name}.yaml"
    path.write_text(text)
    return path


def test_the_robot_walks_with_its_controller_across_the_link(tmp_path, start_up) -> None:
    key = tmp_path / "sync.key"
    fd = os.open(key, os.O_CREAT | os.O_WRONLY | os.O_EXCL, 0o600)
    os.write(fd, (secrets.token_hex(32) + "\n").encode())
    os.close(fd)
    port = free_port()
    with NetFault(("127.0.0.1", port)) as proxy:
        proxy.set(delay_ms=5, jitter_ms=3)
        host, pport = proxy.address
        robot = start_up(launch_copy(tmp_path, "robot", key, f"127.0.0.1:{port}"), ["--duration", "26",
                                                                                      "--no-after-stop"])
        ws = start_up(launch_copy(tmp_path, "workstation", key, f"{host}:{pport}"), ["--duration", "20",
                                                                                      "--no-after-stop"])
        assert ws.wait_exit(timeout_s=120) == 0, ws.output()
        assert robot.wait_exit(timeout_s=120) == 0, robot.output()
    log = read_log(ws.run_dir / "log")
    for name in ("imu", "joint_enc", "tof"):
        seq = log[name].seq
        assert len(seq) > 100, name
        assert np.all(np.diff(seq) == 1), f"{name}: the workstation's log misses robot records"
    imu_t = log["imu"].records["t_ns"] * 1e-9
    assert (len(imu_t) - 1) / (imu_t[-1] - imu_t[0]) == pytest.approx(104.0, rel=0.05)
    summary = json.loads((ws.run_dir / "summary.json").read_text())
    walk = summary["walk"]
    assert walk["mean_forward_speed_after_settle_m_per_s"] > 0.08, walk  # on the estimate, off board
    # The robot's events (its supervisor's lines: its processes starting) arrive as robot_events.
    from ballu_rt.bus.text import decode_text

    texts = [decode_text(t) for t in log["robot_events"].records["text"]]
    assert any("sim_bridge" in t for t in texts), texts[:10]  # a process only the robot runs
    assert not any("sim_bridge" in decode_text(t) for t in log["events"].records["text"])
    # The robot's node heartbeats arrive as robot_node_<name>: the poller's, the bridge's, beating.
    for name in ("sensor_poller", "servo_driver", "sim_bridge"):
        beats = log[f"robot_node_{name}"].records
        assert len(beats) > 10 and beats["pid"][-1] > 0 and beats["loops"][-1] > beats["loops"][0], name
    link = log["link"].records
    # the proxy's 2 × (5 ± 3) ms are in the RTT: its median is near 10 ms (one sample may be as low as 4)
    assert bool(link["connected"][-1]) and np.median(link["rtt_ns"][link["rtt_ns"] > 0]) > 8e6
