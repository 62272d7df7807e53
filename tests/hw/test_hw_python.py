"""The hardware layer from Python: the robot file's hardware section reaches the drivers (every key changes
something), the emulated bus's faults, `ballu-rt hw scan|probe|read`, the servo core's calibration and the
fake sysfs PWM tree's kernel rules, and the sensor poller / servo driver on a real bus."""

from __future__ import annotations

import errno
import math
import time

import numpy as np
import pytest

from ballu_rt import hw
from ballu_rt.cli import main
from ballu_rt.errors import ConfigError
from ballu_rt.robot import load_robot
from ballu_rt.robot.robot import OverrideError

hwm = hw.core()


@pytest.fixture(scope="module")
def robot():
    return load_robot("ballu3")


# -- the robot file's hardware section -------------------------------------------------------------------
def test_two_chips_at_one_address_are_refused_naming_the_key(robot) -> None:
    with pytest.raises(OverrideError, match=r"tof_right_address.*0x29 is already tof_left_address"):
        robot.with_overrides({"hardware.tof_right_address": 0x29})
    with pytest.raises(OverrideError, match=r"servo_safe_state.*relaxed"):
        robot.with_overrides({"hardware.servo_safe_state": "floppy"})
    with pytest.raises(OverrideError, match="i2c_clock_hz"):
        robot.with_overrides({"hardware.i2c_clock_hz": 123})


def test_a_bad_hardware_key_in_a_file_names_file_line_and_key(tmp_path) -> None:
    from pathlib import Path

    src = Path(load_robot("ballu3").path)
    text = src.read_text().replace("  imu_address: 0x6A", "  imu_address: 0x90")
    robots = tmp_path / "robots"
    robots.mkdir()
    (robots / "drag_pitch_yaw.csv").write_text((src.parent / "drag_pitch_yaw.csv").read_text())
    bad = robots / "bad.yaml"
    bad.write_text(text)
    line = next(i for i, t in enumerate(text.splitlines(), 1) if t.startswith("  imu_address:"))
    with pytest.raises(ConfigError, match=rf"bad.yaml:{line}.*imu_address.*7-bit"):
        load_robot(str(bad))


def test_every_hardware_key_reaches_a_driver_config(robot) -> None:
    """Each key of the section changes the poller's, the servo driver's or the bus's configuration."""
    h = robot.hardware
    def configs(r):
        return (hw.poller_config(r), hw.servo_config(r), hw.hil_config(r), hw.chips(r),
                [(c.pulse_us(0.3), c.pulse_us(1.2)) for c in hw.servo_calibrations(r)],
                r.hardware.i2c_bus, r.hardware.i2c_clock_hz, r.hardware.servo_output)
    base = configs(robot)
    changes = {"i2c_bus": 3, "i2c_clock_hz": 100_000, "imu_address": 0x6B, "tof_left_address": 0x2A,
               "tof_right_address": 0x31, "tof_timing_budget_ms": 50.0, "encoder_left_hip_address": 0x20,
               "encoder_right_hip_address": 0x21, "encoder_left_knee_address": 0x22,
               "encoder_right_knee_address": 0x23, "encoder_rate_hz": 100.0, "encoder_zero_deg": [1, 2, 3, 4],
               "servo_output": "pca9685", "pwm_chip": 1, "pwm_left_channel": 2, "pwm_right_channel": 3,
               "pca9685_address": 0x41, "pca9685_left_channel": 4, "pca9685_right_channel": 5,
               "servo_period_us": 10000.0, "servo_calibration_deg": [10.0, 170.0],
               "servo_left_pulse_us": [600.0, 2400.0], "servo_right_pulse_us": [2400.0, 600.0],
               "servo_pulse_limits_us": [450.0, 2550.0], "servo_max_rate_deg_per_s": 300.0,
               "servo_safe_state": "limp", "servo_watchdog_timeout_ms": 50.0}
    import dataclasses
    assert set(changes) == {f.name for f in dataclasses.fields(h)}, "a key without a test of its effect"
    for key, value in changes.items():
        changed = robot.with_overrides({f"hardware.{key}": value})
        if key in ("servo_output", "pca9685_left_channel", "pca9685_right_channel", "pca9685_address"):
            r = changed.with_overrides({"hardware.servo_output": "pca9685"})
            bus = hwm.EmulatedI2c()
            bus.attach("pca9685", r.hardware.pca9685_address)
            names = [o.name() for o in hw.servo_outputs(r, i2c=bus)[0]]
            default = ["pwmchip0/pwm0", "pwmchip0/pwm1"] if key == "servo_output" else ["pca9685@0x40/ch0",
                                                                                      "pca9685@0x40/ch1"]
            assert names != default, f"hardware.{key} changes nothing"
            continue
        if key in ("pwm_chip", "pwm_left_channel", "pwm_right_channel"):  # the servo outputs' names
            names = [o.name() for o in hw.servo_outputs(changed, "fake")[0]]
            assert names != ["pwmchip0/pwm0", "pwmchip0/pwm1"], f"hardware.{key} changes nothing"
            continue
        assert configs(changed) != base, f"hardware.{key} changes nothing"


def test_the_knee_servo_table_inverts_the_four_bar(robot) -> None:
    from ballu_rt.model.four_bar import FourBar

    knee, servo = hw.knee_servo_table(robot)
    assert np.all(np.diff(knee) > 0)
    fb = FourBar.from_robot(robot)
    for s in (0.2, 0.8, robot.servos.bent_command_rad):
        k = float(fb.knee_angle(np.array([s]))[0])
        assert np.interp(k, knee, servo) == pytest.approx(s, abs=2e-3)


# -- calibration and the fake sysfs tree -----------------------------------------------------------------
def test_calibration_round_trip_and_reversed_servo(robot) -> None:
    left, right = hw.servo_calibrations(robot)
    for a in np.linspace(0, math.pi, 37):
        assert left.angle_rad(left.pulse_us(a)) == pytest.approx(a, abs=1e-9)
        assert right.angle_rad(right.pulse_us(a)) == pytest.approx(a, abs=1e-9)
    assert left.pulse_us(0) == pytest.approx(500) and right.pulse_us(0) == pytest.approx(2500)
    with pytest.raises(ValueError):
        hwm.ServoCalibration(0.0, 1000.0, 0.0, 2000.0)  # one angle twice


def test_fake_sysfs_tree_enforces_the_kernels_rules() -> None:
    fs = hwm.FakePwmSysfs(npwm=2)
    root = "/sys/class/pwm/pwmchip0"
    assert fs.write(f"{root}/export", "0") == 0
    assert fs.write(f"{root}/export", "0") == errno.EBUSY  # exported twice
    assert fs.write(f"{root}/export", "7") != 0            # no such channel
    assert fs.write(f"{root}/pwm0/duty_cycle", "1000") == errno.EINVAL  # duty > period (0)
    assert fs.write(f"{root}/pwm0/period", "20000000") == 0
    assert fs.write(f"{root}/pwm0/duty_cycle", "1500000") == 0
    assert fs.write(f"{root}/pwm0/period", "1000000") == errno.EINVAL  # below the duty
    assert fs.write(f"{root}/pwm0/duty_cycle", "abc") == errno.EINVAL
    assert fs.channel_state(0, 0)["duty_ns"] == 1_500_000
    slow = hwm.FakePwmSysfs(permission_delay_s=0.05)
    assert slow.write(f"{root}/export", "1") == 0
    assert slow.write(f"{root}/pwm1/period", "20000000") == errno.EACCES  # udev has not fixed it yet
    out = hwm.SysfsPwm(slow, "/sys/class/pwm", 0, 0)
    out.open(20_000_000)  # waits out the permission delay (bounded)
    out.set_pulse(1_500_000)
    with pytest.raises(OSError, match="Invalid argument"):
        out.set_pulse(30_000_000)  # longer than the period: refused, never clamped
    assert slow.channel_state(0, 0)["duty_ns"] == 1_500_000
    with pytest.raises(OSError):
        hwm.SysfsPwm(slow, "/sys/class/pwm", 0, 0).open(20_000_000)  # a second owner in this process


# -- the emulated bus and the tools ----------------------------------------------------------------------
def test_emulated_bus_faults_from_python(robot) -> None:
    bus = hw.open_i2c(robot, emulated=True, sleep=False)
    a = robot.hardware.imu_address
    assert bus.read_regs(a, 0x0F, 1) == ("ok", b"\x6b")
    bus.set_faults(a, nack_next=1)
    assert bus.read_regs(a, 0x0F, 1)[0] == "nack"
    assert bus.read_regs(a, 0x0F, 1) == ("ok", b"\x6b")
    bus.set_faults(a, stuck_byte=0xFF)
    assert bus.read_regs(a, 0x0F, 1) == ("ok", b"\xff")
    bus.set_faults(a, absent=True)
    assert bus.read_regs(a, 0x0F, 1)[0] == "nack"
    bus.clear_faults(a)
    assert bus.read_regs(a, 0x0F, 1) == ("ok", b"\x6b")
    with pytest.raises(ValueError):
        bus.set_faults(a, stuck_byte=300)


def test_hw_cli_on_the_emulated_bus(capsys) -> None:
    assert main(["hw", "probe", "--emulated", "--robot", "ballu3"]) == 0
    out = capsys.readouterr().out
    assert "7 of 7 chips ok" in out and "WHO_AM_I 0x6b" in out
    assert main(["hw", "scan", "--emulated"]) == 0
    assert "7 device(s) answer" in capsys.readouterr().out
    assert main(["hw", "read", "--emulated", "--count", "3"]) == 0
    out = capsys.readouterr().out
    assert "+9.807] m/s²" in out and "range 0.620 m (status 11)" in out
    assert "imu             3 samples, health ok" in out


def test_hw_cli_without_a_bus_is_a_clear_error(capsys, tmp_path) -> None:
    assert main(["hw", "probe", "--device", str(tmp_path / "i2c-9")]) == 2
    err = capsys.readouterr().err
    assert "cannot open" in err and "i2c-9" in err


def test_probe_reports_an_absent_and_a_wrong_chip(robot) -> None:
    from ballu_rt.hw.probe import CoreAccess, probe

    bus = hw.open_i2c(robot, emulated=True, sleep=False)
    bus.set_faults(robot.hardware.tof_left_address, absent=True)
    bus.detach(robot.hardware.imu_address)
    bus.attach("vl53l0x", robot.hardware.imu_address)  # the wrong chip where the IMU should be
    results = {r.name: r for r in probe(CoreAccess(bus), robot)}
    assert not results["tof_left"].answers
    assert results["imu"].answers and not results["imu"].identified
    assert results["tof_right"].identified


def test_drivers_report_health_through_faults(robot) -> None:
    bus = hw.open_i2c(robot, emulated=True, sleep=False)
    enc = hwm.Am4096(bus, address=robot.hardware.encoder_addresses[2])
    bus.feed_encoder(robot.hardware.encoder_addresses[2], 0.5)
    assert enc.init()
    s = enc.read()
    assert s["valid"] and s["angle_rad"] == pytest.approx(0.5, abs=2 * math.pi / 4096)
    bus.set_faults(robot.hardware.encoder_addresses[2], absent=True)
    for _ in range(10):
        assert enc.read() is None
    assert enc.health()["state"] == "failed"
    bus.clear_faults(robot.hardware.encoder_addresses[2])
    for _ in range(40):
        if enc.read() is not None:
            break
    assert enc.health()["state"] in ("ok", "degraded")
    bus.feed_encoder(robot.hardware.encoder_addresses[2], 0.5, magnet_too_far=True)
    s = enc.read()
    assert s is not None and not s["valid"] and s["magnet_too_far"]


# -- the poller and the servo driver on a real bus -------------------------------------------------------
@pytest.fixture
def bus(tmp_path):
    from ballu_rt.bus import Bus, ChannelTable
    from ballu_rt.config.paths import find_config_file

    ns = f"t{id(tmp_path) % 100000}hw"
    table = ChannelTable.load(find_config_file("channels.yaml"))
    b = Bus.create(ns, table, replace_stale=True)
    yield b
    Bus.remove(ns)


def test_the_poller_follows_the_robot_files_rates(robot, bus) -> None:
    def rates(r):
        i2c = hw.open_i2c(r, emulated=True)
        poller = hwm.SensorPoller(i2c, bus._core, hw.poller_config(r))
        assert poller.init() == 7
        poller.start()
        time.sleep(0.6)
        poller.stop()
        rep = {s["name"]: s for s in poller.report()["sensors"]}
        assert not poller.report()["error"]
        return {n: s["samples"] / 0.6 for n, s in rep.items()}, i2c.bus_busy_ns
    base, busy = rates(robot)
    assert 70 < base["imu"] <= 110 and 100 < base["enc_left_hip"] <= 205 and 15 < base["tof_left"] <= 32
    slow, busy_slow = rates(robot.with_overrides({"hardware.encoder_rate_hz": 50.0,
                                                  "hardware.tof_timing_budget_ms": 100.0,
                                                  "sensors.imu_sample_rate_hz": 52.0,
                                                  "hardware.i2c_clock_hz": 100_000}))
    assert slow["enc_left_hip"] < 60 and slow["tof_left"] < 12 and slow["imu"] < 60
    assert busy_slow / max(1, sum(slow.values())) > busy / sum(base.values())  # 100 kHz: longer transfers


def test_the_servo_driver_follows_knee_cmd_and_trips(robot, bus) -> None:
    fs = hwm.FakePwmSysfs()
    outs = [hwm.SysfsPwm(fs, "/sys/class/pwm", 0, ch) for ch in (0, 1)]
    driver = hwm.ServoDriver(outs, hw.servo_config(robot, watchdog_timeout_ms=50.0))
    driver.open()
    driver.start()
    knee, servo = hw.knee_servo_table(robot)
    bridge = hwm.ServoBridge(driver, bus._core, {"knee_table_rad": knee, "servo_table_rad": servo})
    bridge.start()
    w = bus.writer("knee_cmd")
    rec = w.new_record()
    target = np.interp(1.0, servo, knee)  # the knee angle of servo angle 1 rad
    rec["knee_target_rad"] = [target, target]
    rec["enable"] = True
    reader = bus.reader("servo_cmd")
    for _ in range(40):
        w.write(rec)
        time.sleep(0.01)
    st = driver.status()
    assert not st["watchdog_tripped"]
    left, right = hw.servo_calibrations(robot)
    assert st["pulse_us"][0] == pytest.approx(left.pulse_us(1.0), abs=2.0)
    assert st["pulse_us"][1] == pytest.approx(right.pulse_us(1.0), abs=2.0)
    assert fs.channel_state(0, 0)["duty_ns"] == pytest.approx(left.pulse_us(1.0) * 1e3, abs=2000)
    time.sleep(0.3)
    sample = reader.read()
    assert bool(sample.record["watchdog_tripped"])
    relaxed = left.pulse_us(robot.servos.relaxed_command_rad)
    assert sample.record["pulse_us"][0] == pytest.approx(relaxed, abs=2.0)
    bridge.stop()
    driver.stop()
    assert bridge.report()["error"] == ""


def test_the_imu_divisor_divides_the_imu_rate(robot, bus) -> None:
    i2c = hw.open_i2c(robot, emulated=True)
    cfg = hw.poller_config(robot, imu_divisor=4, channels={"tof": "", "joint_enc": ""})
    poller = hwm.SensorPoller(i2c, bus._core, cfg)
    poller.init()
    poller.start()
    time.sleep(1.0)
    poller.stop()
    imu = next(s for s in poller.report()["sensors"] if s["name"] == "imu")
    assert imu["rate_hz"] == pytest.approx(104.0 / 4)
    assert 12 <= imu["samples"] <= 27  # 26 Hz for 1 s (a loaded machine may miss a few)
    assert imu["period"]["p50_ns"] == pytest.approx(4e9 / 104, rel=0.05)
    with pytest.raises(ValueError, match="imu"):
        hwm.SensorPoller(i2c, bus._core, {**cfg, "imu_odr_hz": 100.0})  # not a rate of the chip


def test_the_servo_node_on_a_sysfs_root_goes_safe_on_sigterm(robot, bus, tmp_path) -> None:
    """`--pwm sysfs --pwm-root DIR`: the node writes the kernel's files under DIR (regular files here), and a
    SIGTERM leaves the knees in the safe state."""
    import signal
    import subprocess
    import sys

    chip = tmp_path / "pwmchip0"
    for ch in (0, 1):
        (chip / f"pwm{ch}").mkdir(parents=True)
        for name in ("period", "duty_cycle", "enable", "polarity"):
            (chip / f"pwm{ch}" / name).write_text("0\n")
    (chip / "export").write_text("")
    (chip / "unexport").write_text("")
    proc = subprocess.Popen([sys.executable, "-m", "ballu_rt.nodes.servo_driver", "-n", bus.namespace,
                             "--robot", "ballu3", "--pwm", "sysfs", "--pwm-root", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        w = bus.writer("knee_cmd")
        rec = w.new_record()
        knee, servo = hw.knee_servo_table(robot)
        rec["knee_target_rad"] = [np.interp(1.2, servo, knee)] * 2
        rec["enable"] = True
        left = hw.servo_calibrations(robot)[0]
        bent_ns = round(left.pulse_us(1.2) * 1e3)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            w.write(rec)
            if (chip / "pwm0" / "duty_cycle").read_text().strip() == str(bent_ns):
                break
            time.sleep(0.01)
        assert (chip / "pwm0" / "duty_cycle").read_text().strip() == str(bent_ns)
        assert (chip / "pwm0" / "period").read_text().strip() == "20000000"
        assert (chip / "pwm0" / "enable").read_text().strip() == "1"
        proc.send_signal(signal.SIGTERM)
        out = proc.communicate(timeout=20)[0].decode()
        assert proc.returncode == 0, out
    finally:
        if proc.poll() is None:
            proc.kill()
    relaxed_ns = round(left.pulse_us(robot.servos.relaxed_command_rad) * 1e3)
    assert (chip / "pwm0" / "duty_cycle").read_text().strip() == str(relaxed_ns), out
    assert "stopped in the safe state (relaxed)" in out
