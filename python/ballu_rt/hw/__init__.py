"""The hardware layer seen from Python: the robot file's ``hardware`` and ``sensors`` sections turned into the
configuration of the C++ drivers (``ballu_rt._core.hw``: the I²C buses, the chips' drivers and emulators, the
sensor poller, the servo driver), and the chips wired up on an emulated bus as they are on the robot.

Nothing heavy: numpy and the C++ core (this runs on the Pi).

    from ballu_rt import hw
    i2c = hw.open_i2c(robot, emulated=True)     # the robot's chips, register-level emulated
    poller = hw.core().SensorPoller(i2c, bus._core, hw.poller_config(robot))
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ballu_rt.errors import BalluError

if TYPE_CHECKING:
    from ballu_rt.robot import Robot

#: joint_enc order (the channel's): the encoders' names in reports.
ENCODER_NAMES = ("enc_left_hip", "enc_right_hip", "enc_left_knee", "enc_right_knee")
TOF_NAMES = ("tof_left", "tof_right")
SENSOR_NAMES = ("imu", *TOF_NAMES, *ENCODER_NAMES)
HEALTH_STATES = ("ok", "degraded", "failed")


def core() -> Any:
    """The C++ hardware module (``ballu_rt._core.hw``)."""
    from ballu_rt._core import hw as _hw

    return _hw


def chips(robot: Robot) -> list[tuple[str, str, int]]:
    """(name, chip, 7-bit address) of every I²C chip the robot's sensors use."""
    h = robot.hardware
    out = [("imu", "ism330dhcx", h.imu_address)]
    out += [(n, "vl53l0x", a) for n, a in zip(TOF_NAMES, h.tof_addresses, strict=True)]
    out += [(n, "am4096", a) for n, a in zip(ENCODER_NAMES, h.encoder_addresses, strict=True)]
    if h.servo_output == "pca9685":
        out.append(("servos", "pca9685", h.pca9685_address))
    return out


def open_i2c(robot: Robot, *, emulated: bool, device: str | None = None, sleep: bool = True) -> Any:
    """The robot's I²C bus: ``/dev/i2c-N`` (``hardware.i2c_bus``, or ``device``), or an emulated bus with the
    robot's chips attached at their addresses and the transfer time of ``hardware.i2c_clock_hz``."""
    hw = core()
    if not emulated:
        path = device or f"/dev/i2c-{robot.hardware.i2c_bus}"
        try:
            return hw.LinuxI2c(path)
        except OSError as err:
            raise BalluError(f"cannot open the I²C bus: {err.strerror or err} (is I²C enabled, "
                             "`dtparam=i2c_arm=on`, and the user in group i2c? `--i2c emulated` for no "
                             "hardware)") from None
    bus = hw.EmulatedI2c(clock_hz=robot.hardware.i2c_clock_hz, sleep=sleep)
    for _name, chip, address in chips(robot):
        bus.attach(chip, address)
    return bus


def poller_config(robot: Robot, *, imu_divisor: int = 1, rt_priority: int = 0,
                  channels: dict[str, str] | None = None) -> dict[str, Any]:
    """The sensor poller's configuration from the robot file (rates, addresses, full scales, zeros)."""
    s, h = robot.sensors, robot.hardware
    if imu_divisor < 1:
        raise BalluError(f"imu divisor must be >= 1, got {imu_divisor}")
    ch = {"imu": "imu", "tof": "tof", "joint_enc": "joint_enc", **(channels or {})}
    return {
        "imu": bool(ch["imu"]),
        "imu_address": h.imu_address,
        "imu_odr_hz": s.imu_sample_rate_hz,
        "imu_accel_full_scale_g": s.imu_accel_full_scale_g,
        "imu_gyro_full_scale_dps": s.imu_gyro_full_scale_dps,
        "imu_divisor": imu_divisor,
        "tof_addresses": list(h.tof_addresses) if ch["tof"] else [],
        "tof_timing_budget_us": round(h.tof_timing_budget_ms * 1000),
        "encoders": bool(ch["joint_enc"]),
        "encoder_addresses": list(h.encoder_addresses),
        "encoder_rate_hz": h.encoder_rate_hz,
        "encoder_zero_rad": list(h.encoder_zero_rad),
        "rt_priority": rt_priority,
        "imu_channel": ch["imu"] or "",
        "tof_channel": ch["tof"] or "",
        "joint_enc_channel": ch["joint_enc"] or "",
    }


def hil_config(robot: Robot) -> dict[str, Any]:
    """Where the hardware-in-the-loop feeder writes each physical quantity: the chips' addresses."""
    h = robot.hardware
    return {"imu_address": h.imu_address, "tof_addresses": list(h.tof_addresses),
            "encoder_addresses": list(h.encoder_addresses)}


def servo_outputs(robot: Robot, kind: str | None = None, *, pwm_root: str = "/sys/class/pwm",
                  device: str | None = None, i2c: Any = None) -> tuple[list[Any], list[Any]]:
    """The two knee servos' PWM outputs (left, right) and what they refer to (keep it alive with them).

    ``kind`` (default ``hardware.servo_output``): ``sysfs`` — chip ``hardware.pwm_chip``, channels
    ``hardware.pwm_left/right_channel`` under ``pwm_root``; ``fake`` — the same on an in-memory tree that
    enforces the kernel's rules; ``pca9685`` — channels ``hardware.pca9685_left/right_channel`` of the PCA9685
    at ``hardware.pca9685_address`` on /dev/i2c-``hardware.i2c_bus`` (or ``device``, or the bus ``i2c``)."""
    h, hwm = robot.hardware, core()
    kind = kind or h.servo_output
    if kind in ("sysfs", "fake"):
        files = (hwm.FakePwmSysfs(chips=h.pwm_chip + 1, npwm=max(2, h.pwm_left_channel + 1,
                                                              h.pwm_right_channel + 1))
                 if kind == "fake" else hwm.PosixSysfsFiles())
        root = "/sys/class/pwm" if kind == "fake" else pwm_root
        channels = (h.pwm_left_channel, h.pwm_right_channel)
        return [hwm.SysfsPwm(files, root, h.pwm_chip, ch) for ch in channels], [files]
    if kind == "pca9685":
        i2c = i2c if i2c is not None else open_i2c(robot, emulated=False, device=device)
        chip = hwm.Pca9685(i2c, h.pca9685_address)
        channels = (h.pca9685_left_channel, h.pca9685_right_channel)
        return [hwm.Pca9685Pwm(chip, ch) for ch in channels], [i2c, chip]
    raise BalluError(f"unknown servo output {kind!r} (sysfs, pca9685, fake)")


def servo_calibrations(robot: Robot) -> list[Any]:
    """Each knee servo's angle ↔ pulse map (left, right), from ``hardware.servo_*``."""
    h = robot.hardware
    a, b = h.servo_calibration_rad
    low, high = h.servo_pulse_limits_us
    return [core().ServoCalibration(a, pulses[0], b, pulses[1], low, high)
            for pulses in (h.servo_left_pulse_us, h.servo_right_pulse_us)]


def servo_config(robot: Robot, *, watchdog_timeout_ms: float | None = None) -> dict[str, Any]:
    """The servo driver's configuration: period, calibration, limits (``servos.range_deg`` and
    ``hardware.servo_max_rate_deg_per_s``), the safe state and the watchdog."""
    h, sv = robot.hardware, robot.servos
    a, b = h.servo_calibration_rad
    low, high = h.servo_pulse_limits_us
    lo, hi = sv.range_rad
    timeout_ms = h.servo_watchdog_timeout_ms if watchdog_timeout_ms is None else watchdog_timeout_ms
    return {
        "period_us": h.servo_period_us,
        "calibration": [(a, p[0], b, p[1], low, high)
                        for p in (h.servo_left_pulse_us, h.servo_right_pulse_us)],
        "limits": [(lo, hi, h.servo_max_rate_rad_per_s)] * 2,
        "safe_state": h.servo_safe_state,
        "safe_angle_rad": sv.relaxed_command_rad,
        "watchdog_timeout_ns": round(timeout_ms * 1e6),
    }


def knee_servo_table(robot: Robot, points: int = 181) -> tuple[list[float], list[float]]:
    """The tendon four-bar's map from knee angle to servo angle, as increasing knee angles and the servo
    angles that give them (``ballu_rt.model.four_bar``, sampled over ``servos.range_deg``): what the servo
    driver inverts a knee target with."""
    from ballu_rt.model.four_bar import FourBar

    lo, hi = robot.servos.range_rad
    servo = np.linspace(lo, hi, points)
    knee = np.asarray(FourBar.from_robot(robot).knee_angle(servo), dtype=float)
    ok = np.isfinite(knee)
    servo, knee = servo[ok], knee[ok]
    order = np.argsort(knee)
    knee, servo = knee[order], servo[order]
    keep = np.concatenate(([True], np.diff(knee) > 1e-9))
    knee, servo = knee[keep], servo[keep]
    if len(knee) < 2:
        raise BalluError(f"{robot.name}: the four-bar gives no usable knee range over servos.range_deg")
    return [float(k) for k in knee], [float(s) for s in servo]


def pulse_to_binary(robot: Robot, pulse_us: Any, enabled: bool, calibrations: list[Any] | None = None
                    ) -> tuple[int, int]:
    """What a simulated servo does with a pulse width: the servo angle it means (calibration), as the binary
    command of the simulator's servos (nearer the bent command angle than the relaxed one: bent). A disabled
    output is a limp servo: relaxed."""
    if not enabled:
        return 0, 0
    cal = calibrations or servo_calibrations(robot)
    middle = 0.5 * (robot.servos.relaxed_command_rad + robot.servos.bent_command_rad)
    sign = 1.0 if robot.servos.bent_command_rad >= robot.servos.relaxed_command_rad else -1.0
    out = []
    for c, p in zip(cal, pulse_us, strict=True):
        p = float(p)
        out.append(int(math.isfinite(p) and p > 0 and sign * (c.angle_rad(p) - middle) > 0))
    return out[0], out[1]
