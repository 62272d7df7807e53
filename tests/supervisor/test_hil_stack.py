"""`config/hil.yaml` end to end: the on-board stack (the C++ sensor poller and servo driver, emulated chips
fed by MuJoCo) walks as the truth-fed simulation does, logs every sensor sample at its rate, and the servo
watchdog fires when the controller is killed with -9."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from ballu_rt.log import read_log
from ballu_rt.log.summary import event_lines

from .conftest import REPO, wait_for

pytestmark = pytest.mark.slow

DURATION_S = 30.0
#: HIL runs in real time on a shared machine: its speed may differ from the deterministic in-process run by
#: the scheduling of its processes; measured here: pattern −5 %, data-driven +4 % (issue 12's note).
SPEED_TOLERANCE = 0.25
#: The pattern generator is open loop on the wall clock: when the simulator falls behind real time (six
#: processes on two loaded cores, the estimator among them since issue 14), its actuation periods shrink in
#: simulated time and the gait changes. Measured with the estimator in the stack: 0.119-0.183 m/s against the
#: in-process 0.132. The band: no slower than 0.6x (a stalled or sinking robot) and no faster than 1.5x.
PATTERN_BAND = (0.6, 1.5)


def reference_speed(controller: str, **kw) -> float:
    """The truth-fed simulation's speed after the settle window (in process, same robot, seed and start)."""
    from ballu_rt.analysis.metrics import settle_window, summarize
    from ballu_rt.control.policy import make_controller
    from ballu_rt.robot import load_robot
    from ballu_rt.sim.simulator import BalluSim
    from ballu_rt.sim.walk import simulate

    robot = load_robot("ballu2")
    trace = simulate(BalluSim(robot, "2d"), make_controller(controller, **kw), DURATION_S, seed=0)
    settle_s, _ = settle_window(DURATION_S)
    return summarize(trace.as_dict(), leg_length_m=robot.leg_length_m, mode="2d",
                     settle_s=settle_s)["mean_forward_speed_after_settle_m_per_s"]


def check_sensor_streams(run_dir) -> None:
    log = read_log(run_dir / "log")
    for name, rate_hz, per_record in (("imu", 104.0, 1), ("joint_enc", 200.0, 1), ("tof", 1e3 / 33.0, 2)):
        ch = log[name]
        seq = ch.seq
        assert np.all(np.diff(seq) == 1), f"{name}: the log has gaps"
        t = ch.records["t_ns"] * 1e-9
        rate = (len(t) - 1) / (t[-1] - t[0]) / per_record
        assert rate == pytest.approx(rate_hz, rel=0.05), f"{name}: {rate:.1f} Hz, configured {rate_hz:.1f}"
    health = log["sensor_health"].records
    assert (health["state"][-1] == 0).all(), f"sensor health at the end: {health['state'][-1]}"


@pytest.mark.parametrize("config, controller, kw", [
    ("config/hil.yaml", "pattern", {}),
    ("config/hil-data-driven.yaml", "data-driven",
     {"model": str(REPO / "config/controllers/ballu2-2d.npz"), "speed_m_per_s": 0.18,
      "speed_trim_gain": 0.5}),
])
def test_hil_walks_like_the_truth_fed_simulation(launch_file, config, controller, kw) -> None:
    import json

    up = launch_file(config, ["--duration", str(DURATION_S), "--no-after-stop"], wait=False)
    assert up.wait_exit(timeout_s=DURATION_S + 90) == 0, up.output()
    summary = json.loads((up.run_dir / "summary.json").read_text())
    speed = summary["walk"]["mean_forward_speed_after_settle_m_per_s"]
    reference = reference_speed(controller, **kw)
    if controller == "pattern":
        low, high = PATTERN_BAND
        assert low * reference <= speed <= high * reference, (speed, reference)
    else:
        assert speed == pytest.approx(reference, rel=SPEED_TOLERANCE), (speed, reference)
    check_sensor_streams(up.run_dir)


def test_the_servo_watchdog_fires_when_the_controller_is_killed(launch_file) -> None:
    from ballu_rt.bus import Bus

    up = launch_file("config/hil.yaml", ["--duration", "12", "--no-after-stop"], wait=False)
    up.wait_socket()
    ctrl = up.wait_state("controller", "running", timeout_s=60)
    bus = Bus.attach(up.namespace)
    servo = bus.reader("servo_cmd")
    knee = bus.reader("knee_cmd")
    wait_for(lambda: (s := servo.read()) is not None and not bool(s.record["watchdog_tripped"]), 30,
             what="servo_cmd following the controller")
    time.sleep(1.0)
    os.kill(ctrl["pid"], signal.SIGKILL)
    last_cmd_ns = knee.read().t_ns
    tripped = wait_for(lambda: (s := servo.read()) is not None and bool(s.record["watchdog_tripped"]) and s,
                       5, what="the watchdog")
    trip_after_ms = (int(tripped.record["t_ns"]) - last_cmd_ns) * 1e-6
    # The knee_cmd read just after the kill may be one the controller wrote before dying: its publish stamp is
    # the last command's. The trip is stamped by the servo driver's step (2 ms ticks).
    assert 100.0 <= trip_after_ms < 100.0 + 50.0, trip_after_ms
    from ballu_rt import hw
    from ballu_rt.robot import load_robot

    robot = load_robot("ballu2")
    relaxed = hw.servo_calibrations(robot)[0].pulse_us(robot.servos.relaxed_command_rad)
    time.sleep(0.15)  # the knees move to the safe state at the driver's slew limit (80° in 67 ms)
    safe = servo.read().record
    if bool(safe["watchdog_tripped"]):  # (the supervisor restarts the controller after 0.5 s)
        assert safe["pulse_us"][0] == pytest.approx(relaxed, abs=1.0)
    assert up.wait_exit(timeout_s=90) == 0, up.output()
    events = "\n".join(event_lines(read_log(up.run_dir / "log")))
    assert "watchdog: no knee_cmd for" in events, events
