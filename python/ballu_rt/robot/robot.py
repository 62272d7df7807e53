"""The robot file (``config/robots/<name>.yaml``) as a frozen, typed object: one dataclass per section.

Field names are the YAML key names, units included (``femurs.length_m``); values are exactly what the file
says.
Everything derived from them (total mass, net buoyancy, spring rate in N·m/rad, radians, ...) is a property
computed here, once. Loading checks every key (unknown, missing, wrong type, out of range) and reports the
file, line and key. ``Robot.with_overrides`` makes a changed copy for one run ("pelvis.mass_kg": "+6.4%").

Robot files are found in ``robots/`` of the configuration folders (``ballu_rt.config.paths``):
``$BALLU_CONFIG_DIR``, the source checkout's ``config/`` (also what an editable install sees), and the
installed package's ``ballu_rt/_config``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

from ballu_rt.config import LocatedDict, load_yaml
from ballu_rt.config.located_yaml import decode_utf8, read_config_bytes
from ballu_rt.config.paths import config_dirs
from ballu_rt.errors import BalluError, ConfigError
from ballu_rt.robot.drag_table import DragTable, load_drag_table
from ballu_rt.robot.units import (
    deg_to_rad,
    dps_to_rad_per_s,
    g_to_m_per_s2,
    gf_to_n,
    mdps_to_rad_per_s,
    mg_to_m_per_s2,
    n_to_gf,
    nmm_per_deg_to_nm_per_rad,
    ug_to_m_per_s2,
)

Problem = tuple[str, str]  # (key, what is wrong)

#: The largest integer a robot file (or an override) may give. Every integer of the file enters the models'
#: float arithmetic (balloon count × mass, 2π / encoder counts): beyond 2^53 it is no longer exact there, and
#: beyond 1.8e308 it overflows (OverflowError); the real ones are counts below 10^5.
MAX_INT = 2**53

DEFAULT_ROBOT = "ballu2"
"""The robot a command runs when none is named: BALLU2, the one the dissertation's chapter 4 walks."""


class OverrideError(BalluError):
    """A per-run parameter override names an unknown key or gives an unusable value."""


def _yaml_fields(cls: type) -> list[dataclasses.Field]:
    """The fields read from the YAML file; those with metadata "derived" are computed by the loader."""
    return [f for f in fields(cls) if not f.metadata.get("derived")]


def _positive(obj: Any, *keys: str) -> Iterator[Problem]:
    for key in keys:
        value = getattr(obj, key)
        values = value if isinstance(value, tuple) else (value,)
        if not all(v > 0 for v in values):
            yield key, f"must be > 0, got {value!r}"


def _non_negative(obj: Any, *keys: str) -> Iterator[Problem]:
    for key in keys:
        if getattr(obj, key) < 0:
            yield key, f"must be >= 0, got {getattr(obj, key)!r}"


def _interval(obj: Any, key: str) -> Iterator[Problem]:
    low, high = getattr(obj, key)
    if not low < high:
        yield key, f"must be [low, high] with low < high, got [{low}, {high}]"


class _RangeInRadians:
    """Sections with a ``range_deg`` limit pair: the same limits in radians, as MuJoCo and the models use."""

    range_deg: tuple[float, float]

    @property
    def range_rad(self) -> tuple[float, float]:
        return deg_to_rad(self.range_deg[0]), deg_to_rad(self.range_deg[1])


@dataclass(frozen=True)
class Environment:
    gravity_m_per_s2: float
    air_density_kg_per_m3: float
    air_viscosity_pa_s: float

    def check(self) -> Iterator[Problem]:
        yield from _positive(self, "gravity_m_per_s2", "air_density_kg_per_m3", "air_viscosity_pa_s")


@dataclass(frozen=True)
class Pelvis:
    mass_kg: float
    length_m: float
    box_size_m: tuple[float, float, float]

    def check(self) -> Iterator[Problem]:
        yield from _positive(self, "mass_kg", "length_m", "box_size_m")


@dataclass(frozen=True)
class Balloons:
    count: int
    mass_each_kg: float
    buoyancy_gf: float
    center_height_above_pelvis_m: float
    added_mass_coefficient: float

    @property
    def mass_kg(self) -> float:
        """All balloons together."""
        return self.count * self.mass_each_kg

    @property
    def buoyancy_n(self) -> float:
        return gf_to_n(self.buoyancy_gf)

    def check(self) -> Iterator[Problem]:
        if self.count < 0:
            yield "count", f"must be >= 0, got {self.count}"
        yield from _non_negative(self, "mass_each_kg", "buoyancy_gf", "added_mass_coefficient")


@dataclass(frozen=True)
class Neck(_RangeInRadians):
    enabled: bool
    range_deg: tuple[float, float]
    damping_nms_per_rad: float

    def check(self) -> Iterator[Problem]:
        yield from _interval(self, "range_deg")
        yield from _non_negative(self, "damping_nms_per_rad")


@dataclass(frozen=True)
class Hips(_RangeInRadians):
    mass_kg: float
    range_deg: tuple[float, float]
    damping_nms_per_rad: float

    def check(self) -> Iterator[Problem]:
        yield from _non_negative(self, "mass_kg", "damping_nms_per_rad")
        yield from _interval(self, "range_deg")


@dataclass(frozen=True)
class LegTube:
    """A femur or a tibia: a square carbon-fibre tube (§2.2.4), its mass centre measured from the knee."""

    PART: ClassVar[str] = "tube"
    mass_kg: float
    length_m: float
    com_from_knee_m: float
    tube_width_m: float

    def check(self) -> Iterator[Problem]:
        yield from _non_negative(self, "mass_kg")
        yield from _positive(self, "length_m", "tube_width_m")
        if not 0 <= self.com_from_knee_m <= self.length_m:
            yield "com_from_knee_m", f"must lie on the {self.PART}, within [0, length_m = {self.length_m}]"


@dataclass(frozen=True)
class Femurs(LegTube):
    PART: ClassVar[str] = "femur"


@dataclass(frozen=True)
class Knees(_RangeInRadians):
    mass_kg: float
    upper_mass_fraction: float
    range_deg: tuple[float, float]
    damping_nms_per_rad: float
    spring_stiffness_nmm_per_deg: float
    spring_preload_at_straight_knee_deg: float

    @property
    def upper_mass_kg(self) -> float:
        """Knee parts that move with the femur (Table B.1 m_ku)."""
        return self.mass_kg * self.upper_mass_fraction

    @property
    def lower_mass_kg(self) -> float:
        """Knee parts that move with the tibia (Table B.1 m_kl)."""
        return self.mass_kg * (1.0 - self.upper_mass_fraction)

    @property
    def spring_stiffness_nm_per_rad(self) -> float:
        """κ of (2.5) in SI."""
        return nmm_per_deg_to_nm_per_rad(self.spring_stiffness_nmm_per_deg)

    @property
    def spring_preload_rad(self) -> float:
        """θ0 of (2.5): spring deflection at a straight knee."""
        return deg_to_rad(self.spring_preload_at_straight_knee_deg)

    def spring_torque_nm(self, knee_angle_rad: Any) -> Any:
        """τ_k = κ(θ + θ0) of (2.5); positive straightens the knee. Works on numpy arrays."""
        return self.spring_stiffness_nm_per_rad * (knee_angle_rad + self.spring_preload_rad)

    def check(self) -> Iterator[Problem]:
        yield from _non_negative(self, "mass_kg", "damping_nms_per_rad", "spring_stiffness_nmm_per_deg")
        if not 0.0 <= self.upper_mass_fraction <= 1.0:
            yield "upper_mass_fraction", f"must be within [0, 1], got {self.upper_mass_fraction}"
        yield from _interval(self, "range_deg")
        if not (self.range_deg[0] >= 0.0 and self.range_deg[1] < 180.0):
            yield "range_deg", "must lie within [0, 180) deg (0 = straight, positive = bent)"


@dataclass(frozen=True)
class Tibias(LegTube):
    PART: ClassVar[str] = "tibia"


@dataclass(frozen=True)
class Feet:
    mass_kg: float
    com_from_knee_m: float
    box_size_m: tuple[float, float, float]

    def check(self) -> Iterator[Problem]:
        yield from _non_negative(self, "mass_kg", "com_from_knee_m")
        yield from _positive(self, "box_size_m")


@dataclass(frozen=True)
class Tendons:
    femur_attachment_from_knee_m: float
    servo_axis_from_knee_m: float
    knee_angle_at_relaxed_servo_deg: float
    limit_time_constant_s: float
    """Softness of the wire's length limit: MuJoCo's solreflimit (time constant, damping ratio)."""
    limit_damping_ratio: float

    @property
    def knee_angle_at_relaxed_servo_rad(self) -> float:
        return deg_to_rad(self.knee_angle_at_relaxed_servo_deg)

    def check(self) -> Iterator[Problem]:
        yield from _positive(self, "femur_attachment_from_knee_m", "servo_axis_from_knee_m",
                             "limit_time_constant_s", "limit_damping_ratio")


@dataclass(frozen=True)
class Servos(_RangeInRadians):
    speed_rad_per_s: float
    stall_torque_nm: float
    position_gain_nm_per_rad: float
    damping_ratio: float
    armature_kg_m2: float
    arm_length_m: float
    range_deg: tuple[float, float]
    relaxed_command_deg: float
    bent_command_deg: float

    @property
    def relaxed_command_rad(self) -> float:
        return deg_to_rad(self.relaxed_command_deg)

    @property
    def bent_command_rad(self) -> float:
        return deg_to_rad(self.bent_command_deg)

    @property
    def velocity_gain_nms_per_rad(self) -> float:
        """k_v = 2·ζ·sqrt(k_p·J): the position loop's damping at ``damping_ratio`` on the rotor armature."""
        return 2.0 * self.damping_ratio * math.sqrt(self.position_gain_nm_per_rad * self.armature_kg_m2)

    def check(self) -> Iterator[Problem]:
        yield from _positive(self, "speed_rad_per_s", "stall_torque_nm", "position_gain_nm_per_rad",
                             "arm_length_m")
        yield from _non_negative(self, "armature_kg_m2", "damping_ratio")
        yield from _interval(self, "range_deg")
        for key in ("relaxed_command_deg", "bent_command_deg"):
            if not self.range_deg[0] <= getattr(self, key) <= self.range_deg[1]:
                yield key, f"must lie within range_deg {list(self.range_deg)}, got {getattr(self, key)}"


@dataclass(frozen=True)
class Drag:
    linear_coefficient_ns_per_m: float
    pitch_yaw_table: str
    lateral_coefficient_ns_per_m: float
    vertical_coefficient_ns_per_m: float
    table: DragTable = field(default=None, metadata={"derived": True})  # type: ignore[assignment]
    """The table file, loaded (path relative to the robot file's folder)."""

    def heading_coefficient_ns_per_m(self, pitch_rad: Any, yaw_rad: Any) -> Any:
        """C_x(pitch, yaw) of §2.3.3.2: the linear coefficient times the table's factor."""
        return self.linear_coefficient_ns_per_m * self.table.scale_at(pitch_rad, yaw_rad)

    def check(self) -> Iterator[Problem]:
        yield from _non_negative(self, "linear_coefficient_ns_per_m", "lateral_coefficient_ns_per_m",
                                 "vertical_coefficient_ns_per_m")


@dataclass(frozen=True)
class Contact:
    foot_radius_m: float
    friction: float
    torsional_friction_m: float

    def check(self) -> Iterator[Problem]:
        yield from _positive(self, "foot_radius_m", "friction")
        yield from _non_negative(self, "torsional_friction_m")


@dataclass(frozen=True)
class Calibration:
    net_normal_weight_gf: float
    counterweight_kg: float = field(default=0.0, metadata={"derived": True})
    """Mass added on the pelvis so that the NOMINAL robot weighs net_normal_weight_gf on the scale (§2.2.2).
    Computed when the file is loaded; a mass or buoyancy override keeps it (that is the experiment)."""

    def check(self) -> Iterator[Problem]:
        yield from _positive(self, "net_normal_weight_gf")


@dataclass(frozen=True)
class Simulation:
    timestep_s: float
    integrator: str
    INTEGRATORS: ClassVar[tuple[str, ...]] = ("euler", "implicit", "implicitfast", "rk4")

    def check(self) -> Iterator[Problem]:
        yield from _positive(self, "timestep_s")
        if self.integrator not in self.INTEGRATORS:
            yield "integrator", f"must be one of {', '.join(self.INTEGRATORS)}, got {self.integrator!r}"


@dataclass(frozen=True)
class SpringDesign:
    leg_inclination_range_deg: tuple[float, float]

    @property
    def leg_inclination_range_rad(self) -> tuple[float, float]:
        return deg_to_rad(self.leg_inclination_range_deg[0]), deg_to_rad(self.leg_inclination_range_deg[1])

    def check(self) -> Iterator[Problem]:
        low, high = self.leg_inclination_range_deg
        if not (low <= high and low > -90 and high < 90):
            yield "leg_inclination_range_deg", f"must be [low, high], low <= high, in (-90, 90): {low, high}"


@dataclass(frozen=True)
class Sensors:
    """The on-board sensor kit of §2.2.8 as the simulator models it (``ballu_rt.sim.sensors``).

    ISM330DHCX IMU (mount in the pelvis frame; noise densities, turn-on bias and scale-factor ranges in the
    datasheet's units, converted once by the properties below), AM4096 joint encoders, two VL53L0X
    time-of-flight sensors under the pelvis (mount position and pointing axis in the pelvis frame).
    A "range" key is the half-width of a uniform distribution a per-run error is drawn from.
    """

    imu_position_m: tuple[float, float, float]
    imu_rpy_deg: tuple[float, float, float]
    imu_sample_rate_hz: float
    imu_accel_full_scale_g: int
    imu_gyro_full_scale_dps: int
    imu_accel_noise_density_ug_per_sqrt_hz: float
    imu_gyro_noise_density_mdps_per_sqrt_hz: float
    imu_accel_bias_range_mg: float
    imu_gyro_bias_range_dps: float
    imu_accel_scale_error_fraction: float
    imu_gyro_scale_error_fraction: float
    imu_die_temperature_c: float
    encoder_counts_per_turn: int
    encoder_noise_deg: float
    encoder_zero_offset_range_deg: float
    encoder_magnet_gap_m: float
    encoder_magnet_gap_range_m: tuple[float, float]
    tof_left_position_m: tuple[float, float, float]
    tof_right_position_m: tuple[float, float, float]
    tof_left_axis: tuple[float, float, float]
    tof_right_axis: tuple[float, float, float]
    tof_max_range_m: float
    tof_noise_m: float
    tof_noise_fraction: float
    tof_resolution_m: float

    # ISM330DHCX datasheet facts (the chip, not the robot): the selectable output data rates and full
    # scales and the sensitivity of one output LSB at each full scale (notes/hardware.md); temperature =
    # LSB/256 + 25 °C.
    IMU_SAMPLE_RATES_HZ: ClassVar[tuple[float, ...]] = (12.5, 26.0, 52.0, 104.0, 208.0, 416.0, 833.0, 1666.0,
                                                        3332.0, 6667.0)
    ACCEL_SENSITIVITY_MG_PER_LSB: ClassVar[dict[int, float]] = {2: 0.061, 4: 0.122, 8: 0.244, 16: 0.488}
    GYRO_SENSITIVITY_MDPS_PER_LSB: ClassVar[dict[int, float]] = {125: 4.375, 250: 8.75, 500: 17.5, 1000: 35.0,
                                                                 2000: 70.0, 4000: 140.0}
    TEMP_LSB_PER_C: ClassVar[float] = 256.0
    TEMP_AT_ZERO_LSB_C: ClassVar[float] = 25.0

    # ---- IMU in SI ----
    @property
    def imu_rpy_rad(self) -> tuple[float, float, float]:
        roll, pitch, yaw = self.imu_rpy_deg
        return deg_to_rad(roll), deg_to_rad(pitch), deg_to_rad(yaw)

    @property
    def imu_accel_lsb_m_per_s2(self) -> float:
        """One output LSB at the configured full scale (the quantisation step)."""
        return mg_to_m_per_s2(self.ACCEL_SENSITIVITY_MG_PER_LSB[self.imu_accel_full_scale_g])

    @property
    def imu_gyro_lsb_rad_per_s(self) -> float:
        return mdps_to_rad_per_s(self.GYRO_SENSITIVITY_MDPS_PER_LSB[self.imu_gyro_full_scale_dps])

    @property
    def imu_accel_full_scale_m_per_s2(self) -> float:
        """The nominal range (the output saturates at the int16 limit: 32767 LSB ≈ this for the
        accelerometer, 1.147 × it for the gyroscope)."""
        return g_to_m_per_s2(self.imu_accel_full_scale_g)

    @property
    def imu_gyro_full_scale_rad_per_s(self) -> float:
        return dps_to_rad_per_s(self.imu_gyro_full_scale_dps)

    @property
    def imu_noise_bandwidth_hz(self) -> float:
        """Bandwidth of the white noise in one sample: ODR/2, where the accelerometer's digital low-pass
        (LPF1) sits by default; the gyroscope's chain is taken to be the same (an approximation)."""
        return self.imu_sample_rate_hz / 2.0

    @property
    def imu_accel_noise_m_per_s2(self) -> float:
        """Standard deviation of one sample's white noise: density × √bandwidth."""
        return (ug_to_m_per_s2(self.imu_accel_noise_density_ug_per_sqrt_hz)
                * math.sqrt(self.imu_noise_bandwidth_hz))

    @property
    def imu_gyro_noise_rad_per_s(self) -> float:
        return (mdps_to_rad_per_s(self.imu_gyro_noise_density_mdps_per_sqrt_hz)
                * math.sqrt(self.imu_noise_bandwidth_hz))

    @property
    def imu_accel_bias_range_m_per_s2(self) -> float:
        return mg_to_m_per_s2(self.imu_accel_bias_range_mg)

    @property
    def imu_gyro_bias_range_rad_per_s(self) -> float:
        return dps_to_rad_per_s(self.imu_gyro_bias_range_dps)

    # ---- encoders in SI ----
    @property
    def encoder_count_rad(self) -> float:
        """One encoder count: 2π / counts per turn."""
        return 2.0 * math.pi / self.encoder_counts_per_turn

    @property
    def encoder_noise_rad(self) -> float:
        return deg_to_rad(self.encoder_noise_deg)

    @property
    def encoder_zero_offset_range_rad(self) -> float:
        return deg_to_rad(self.encoder_zero_offset_range_deg)

    def check(self) -> Iterator[Problem]:
        if self.imu_sample_rate_hz not in self.IMU_SAMPLE_RATES_HZ:
            yield "imu_sample_rate_hz", (f"must be an ISM330DHCX output data rate "
                                         f"({', '.join(f'{r:g}' for r in self.IMU_SAMPLE_RATES_HZ)}), "
                                         f"got {self.imu_sample_rate_hz!r}")
        for key, table in (("imu_accel_full_scale_g", self.ACCEL_SENSITIVITY_MG_PER_LSB),
                           ("imu_gyro_full_scale_dps", self.GYRO_SENSITIVITY_MDPS_PER_LSB)):
            if getattr(self, key) not in table:
                yield key, f"must be one of {', '.join(map(str, table))}, got {getattr(self, key)!r}"
        yield from _non_negative(self, "imu_accel_noise_density_ug_per_sqrt_hz",
                                 "imu_gyro_noise_density_mdps_per_sqrt_hz", "imu_accel_bias_range_mg",
                                 "imu_gyro_bias_range_dps", "encoder_noise_deg", "tof_noise_m",
                                 "tof_noise_fraction")
        for key in ("imu_accel_scale_error_fraction", "imu_gyro_scale_error_fraction"):
            if not 0.0 <= getattr(self, key) < 1.0:
                yield key, f"must be within [0, 1), got {getattr(self, key)!r}"
        if self.encoder_counts_per_turn < 2:
            yield "encoder_counts_per_turn", f"must be >= 2, got {self.encoder_counts_per_turn}"
        if not 0.0 <= self.encoder_zero_offset_range_deg < 180.0:
            yield "encoder_zero_offset_range_deg", (f"must be within [0, 180), got "
                                                    f"{self.encoder_zero_offset_range_deg!r}")
        yield from _positive(self, "encoder_magnet_gap_m", "tof_max_range_m", "tof_resolution_m")
        yield from _interval(self, "encoder_magnet_gap_range_m")
        if self.encoder_magnet_gap_range_m[0] < 0.0:
            yield "encoder_magnet_gap_range_m", f"must be >= 0, got {list(self.encoder_magnet_gap_range_m)}"
        for key in ("tof_left_axis", "tof_right_axis"):
            if math.hypot(*getattr(self, key)) < 1e-9:
                yield key, f"must be a direction (not the zero vector), got {list(getattr(self, key))}"


@dataclass(frozen=True)
class Hardware:
    """How the on-board computer reaches the chips and the servos (the sensor poller, the servo driver and
    ``ballu-rt hw``; ``ballu_rt.hw``). I²C addresses are 7-bit; pulse widths are the servo's high time per
    period. Encoder order: left hip, right hip, left knee, right knee (the ``joint_enc`` channel's)."""

    i2c_bus: int
    i2c_clock_hz: int
    imu_address: int
    tof_left_address: int
    tof_right_address: int
    tof_timing_budget_ms: float
    encoder_left_hip_address: int
    encoder_right_hip_address: int
    encoder_left_knee_address: int
    encoder_right_knee_address: int
    encoder_rate_hz: float
    encoder_zero_deg: tuple[float, float, float, float]
    servo_output: str
    pwm_chip: int
    pwm_left_channel: int
    pwm_right_channel: int
    pca9685_address: int
    pca9685_left_channel: int
    pca9685_right_channel: int
    servo_period_us: float
    servo_calibration_deg: tuple[float, float]
    servo_left_pulse_us: tuple[float, float]
    servo_right_pulse_us: tuple[float, float]
    servo_pulse_limits_us: tuple[float, float]
    servo_max_rate_deg_per_s: float
    servo_safe_state: str
    servo_watchdog_timeout_ms: float

    SERVO_OUTPUTS: ClassVar[tuple[str, ...]] = ("sysfs", "pca9685")
    SAFE_STATES: ClassVar[tuple[str, ...]] = ("relaxed", "hold", "limp")
    I2C_CLOCKS_HZ: ClassVar[tuple[int, ...]] = (100_000, 400_000)  # standard and fast mode
    ENCODER_ADDRESS_KEYS: ClassVar[tuple[str, ...]] = (
        "encoder_left_hip_address", "encoder_right_hip_address", "encoder_left_knee_address",
        "encoder_right_knee_address")

    @property
    def encoder_addresses(self) -> tuple[int, int, int, int]:
        a = tuple(getattr(self, k) for k in self.ENCODER_ADDRESS_KEYS)
        return a[0], a[1], a[2], a[3]

    @property
    def tof_addresses(self) -> tuple[int, int]:
        return self.tof_left_address, self.tof_right_address

    @property
    def servo_calibration_rad(self) -> tuple[float, float]:
        return deg_to_rad(self.servo_calibration_deg[0]), deg_to_rad(self.servo_calibration_deg[1])

    @property
    def servo_max_rate_rad_per_s(self) -> float:
        return deg_to_rad(self.servo_max_rate_deg_per_s)

    @property
    def encoder_zero_rad(self) -> tuple[float, ...]:
        return tuple(deg_to_rad(v) for v in self.encoder_zero_deg)

    def check(self) -> Iterator[Problem]:
        if self.i2c_bus < 0:
            yield "i2c_bus", f"must be >= 0 (/dev/i2c-N), got {self.i2c_bus}"
        if self.i2c_clock_hz not in self.I2C_CLOCKS_HZ:
            yield "i2c_clock_hz", f"must be one of {list(self.I2C_CLOCKS_HZ)}, got {self.i2c_clock_hz}"
        i2c_keys = ("imu_address", "tof_left_address", "tof_right_address", *self.ENCODER_ADDRESS_KEYS)
        seen: dict[int, str] = {}
        for key in i2c_keys:
            addr = getattr(self, key)
            if not 0x08 <= addr <= 0x77:
                yield key, f"must be a 7-bit device address 0x08..0x77, got {addr:#x}"
            elif addr in seen:
                yield key, f"{addr:#x} is already {seen[addr]}'s address (one bus: every chip its own)"
            seen[addr] = key
        if not 0x08 <= self.pca9685_address <= 0x77:
            yield "pca9685_address", (f"must be a 7-bit device address 0x08..0x77, got "
                                      f"{self.pca9685_address:#x}")
        elif self.servo_output == "pca9685" and self.pca9685_address in seen:
            yield "pca9685_address", (f"{self.pca9685_address:#x} is already "
                                      f"{seen[self.pca9685_address]}'s address")
        yield from _positive(self, "tof_timing_budget_ms", "encoder_rate_hz", "servo_period_us",
                             "servo_watchdog_timeout_ms", "servo_max_rate_deg_per_s")
        if self.tof_timing_budget_ms < 20.0:
            yield "tof_timing_budget_ms", f"must be >= 20 (the VL53L0X's high-speed budget), got " \
                                          f"{self.tof_timing_budget_ms}"
        if self.servo_output not in self.SERVO_OUTPUTS:
            yield "servo_output", f"must be one of {list(self.SERVO_OUTPUTS)}, got {self.servo_output!r}"
        if self.servo_safe_state not in self.SAFE_STATES:
            yield "servo_safe_state", (f"must be one of {list(self.SAFE_STATES)}, got "
                                       f"{self.servo_safe_state!r}")
        for key in ("pwm_chip", "pwm_left_channel", "pwm_right_channel"):
            if getattr(self, key) < 0:
                yield key, f"must be >= 0, got {getattr(self, key)}"
        if self.pwm_left_channel == self.pwm_right_channel:
            yield "pwm_right_channel", "must differ from pwm_left_channel (one channel per servo)"
        for key in ("pca9685_left_channel", "pca9685_right_channel"):
            if not 0 <= getattr(self, key) <= 15:
                yield key, f"must be a PCA9685 channel 0..15, got {getattr(self, key)}"
        if self.pca9685_left_channel == self.pca9685_right_channel:
            yield "pca9685_right_channel", "must differ from pca9685_left_channel (one channel per servo)"
        if self.servo_calibration_deg[0] == self.servo_calibration_deg[1]:
            yield "servo_calibration_deg", "needs two different servo angles"
        low, high = self.servo_pulse_limits_us
        if not 0.0 < low < high < self.servo_period_us:
            yield "servo_pulse_limits_us", (f"must satisfy 0 < low < high < servo_period_us "
                                            f"({self.servo_period_us}), got "
                                            f"{list(self.servo_pulse_limits_us)}")
        for key in ("servo_left_pulse_us", "servo_right_pulse_us"):
            a, b = getattr(self, key)
            if a == b:
                yield key, "needs two different pulse widths (one per calibration angle)"
            elif not (low <= a <= high and low <= b <= high):
                yield key, f"must lie within servo_pulse_limits_us {list(self.servo_pulse_limits_us)}, " \
                           f"got {[a, b]}"
        if self.servo_watchdog_timeout_ms < 5.0:
            yield "servo_watchdog_timeout_ms", f"must be >= 5 (the servo driver ticks every 2 ms), got " \
                                               f"{self.servo_watchdog_timeout_ms}"


@dataclass(frozen=True)
class Estimator:
    """The on-board state estimator's tuning (§2.3.4, Fig. 2.18; ``ballu_rt.estimation``). The sensors' own
    noise figures are not repeated here: the filters take them from the ``sensors`` section."""

    orientation_time_constant_s: float
    accel_gravity_tolerance_m_per_s2: float
    gyro_bias_rest_rate_dps: float
    gyro_bias_rest_accel_m_per_s2: float
    gyro_bias_rest_s: float
    gyro_bias_time_constant_s: float
    gyro_bias_walking_time_constant_s: float
    jerk_noise_m_per_s3_per_sqrt_hz: float
    accel_measurement_noise_m_per_s2: float
    tof_nis_gate: float
    odometry_noise_m: float
    contact_height_m: float
    contact_speed_m_per_s: float
    joint_rate_time_constant_s: float
    stale_after_periods: float

    @property
    def gyro_bias_rest_rate_rad_per_s(self) -> float:
        return dps_to_rad_per_s(self.gyro_bias_rest_rate_dps)

    def check(self) -> Iterator[Problem]:
        yield from _positive(self, "orientation_time_constant_s", "accel_gravity_tolerance_m_per_s2",
                             "gyro_bias_rest_rate_dps", "gyro_bias_rest_accel_m_per_s2",
                             "gyro_bias_time_constant_s", "gyro_bias_walking_time_constant_s",
                             "jerk_noise_m_per_s3_per_sqrt_hz",
                             "accel_measurement_noise_m_per_s2", "tof_nis_gate", "odometry_noise_m",
                             "contact_height_m", "contact_speed_m_per_s", "joint_rate_time_constant_s")
        yield from _non_negative(self, "gyro_bias_rest_s")
        if self.stale_after_periods < 1.0:
            yield "stale_after_periods", f"must be >= 1 (a sample period), got {self.stale_after_periods}"


SECTIONS: dict[str, type] = {
    "environment": Environment, "pelvis": Pelvis, "balloons": Balloons, "neck": Neck, "hips": Hips,
    "femurs": Femurs, "knees": Knees, "tibias": Tibias, "feet": Feet, "tendons": Tendons, "servos": Servos,
    "drag": Drag, "contact": Contact, "calibration": Calibration, "simulation": Simulation,
    "spring_design": SpringDesign, "sensors": Sensors, "hardware": Hardware, "estimator": Estimator,
}
TOP_LEVEL_SCALARS = ("name", "description")


@dataclass(frozen=True)
class Robot:
    """One robot's parameters. Paired parts (hips ... tendons) describe one of the two identical legs."""

    name: str
    description: str
    path: str
    environment: Environment
    pelvis: Pelvis
    balloons: Balloons
    neck: Neck
    hips: Hips
    femurs: Femurs
    knees: Knees
    tibias: Tibias
    feet: Feet
    tendons: Tendons
    servos: Servos
    drag: Drag
    contact: Contact
    calibration: Calibration
    simulation: Simulation
    spring_design: SpringDesign
    sensors: Sensors
    hardware: Hardware
    estimator: Estimator
    overrides: tuple[tuple[str, str], ...] = ()
    """The overrides applied to the file's values, in order, as (key, value as given)."""

    # ---- derived quantities: computed here and nowhere else ----
    @property
    def gravity_m_per_s2(self) -> float:
        return self.environment.gravity_m_per_s2

    @property
    def leg_mass_kg(self) -> float:
        """One leg: hip + femur + knee + tibia + foot (m_leg of (2.2))."""
        return (self.hips.mass_kg + self.femurs.mass_kg + self.knees.mass_kg + self.tibias.mass_kg
                + self.feet.mass_kg)

    @property
    def leg_length_m(self) -> float:
        """Straight leg, hip to foot tip: femur + tibia (A.2)."""
        return self.femurs.length_m + self.tibias.length_m

    @property
    def standing_height_m(self) -> float:
        """Pelvis height with both legs straight and vertical, the foot spheres touching the floor."""
        return self.leg_length_m + self.contact.foot_radius_m

    @property
    def pelvis_mass_with_counterweight_kg(self) -> float:
        """What the pelvis body weighs in a simulation: Table 2.1's m_p plus the calibration counterweight."""
        return self.pelvis.mass_kg + self.calibration.counterweight_kg

    @property
    def mass_without_balloons_kg(self) -> float:
        """Pelvis (with counterweight) and both legs: what hangs under the balloons."""
        return self.pelvis_mass_with_counterweight_kg + 2.0 * self.leg_mass_kg

    @property
    def total_mass_kg(self) -> float:
        return self.mass_without_balloons_kg + self.balloons.mass_kg

    @property
    def net_buoyancy_n(self) -> float:
        """F_b of Table 2.1: the balloons' buoyancy minus their own weight."""
        return self.balloons.buoyancy_n - self.balloons.mass_kg * self.gravity_m_per_s2

    @property
    def net_buoyancy_gf(self) -> float:
        return n_to_gf(self.net_buoyancy_n)

    @property
    def normal_weight_n(self) -> float:
        """What the scale reads in double support, standing still (§2.2.2): weight minus net buoyancy."""
        return self.mass_without_balloons_kg * self.gravity_m_per_s2 - self.net_buoyancy_n

    @property
    def normal_weight_gf(self) -> float:
        return n_to_gf(self.normal_weight_n)

    @property
    def balloon_volume_m3(self) -> float:
        """Air displaced by the balloon set (Archimedes: F_B is the weight of that air)."""
        return self.balloons.buoyancy_n / (self.environment.air_density_kg_per_m3 * self.gravity_m_per_s2)

    @property
    def balloon_equivalent_diameter_m(self) -> float:
        """Diameter of a sphere of the displaced volume (for visuals, fluid shape and added mass)."""
        return (6.0 * self.balloon_volume_m3 / math.pi) ** (1.0 / 3.0)

    @property
    def balloon_added_mass_kg(self) -> float:
        """m_A = C_A·ρ_air·V: the air the balloons drag along when they accelerate."""
        air = self.environment.air_density_kg_per_m3
        return self.balloons.added_mass_coefficient * air * self.balloon_volume_m3

    # ---- per-run changes ----
    def with_overrides(self, overrides: Mapping[str, Any]) -> Robot:
        """A copy with some parameters changed, e.g. ``{"pelvis.mass_kg": "+6.4%",
        "balloons.buoyancy_gf": "-10%", "drag.linear_coefficient_ns_per_m": 0.3}``.

        A value is either absolute (a number, or a string that parses as one, a bool for flags, a list for
        intervals and vectors, also as a string "a,b,c" or "[a, b, c]") or relative: a string ``"+x%"`` /
        ``"-x%"`` (applied to every element of an interval).
        Overriding ``calibration.net_normal_weight_gf`` recalibrates the counterweight with the changed
        masses; otherwise the counterweight stays that of the nominal robot.
        """
        robot, recalibrate, applied = self, False, list(self.overrides)
        for key, value in overrides.items():
            section_name, _, field_name = key.partition(".")
            if section_name not in SECTIONS:
                raise OverrideError(f"override {key!r}: unknown section {section_name!r} "
                                    f"(sections: {', '.join(SECTIONS)})")
            section = getattr(robot, section_name)
            names = [f.name for f in _yaml_fields(type(section))]
            if field_name not in names:
                raise OverrideError(f"override {key!r}: unknown key {field_name!r} in section "
                                    f"{section_name!r} "
                                    f"(keys: {', '.join(names)})")
            kind = typing.get_type_hints(type(section))[field_name]
            new_value = _override_value(key, kind, getattr(section, field_name), value)
            changes: dict[str, Any] = {field_name: new_value}
            if section_name == "drag" and field_name == "pitch_yaw_table":
                try:
                    changes["table"] = _load_drag_table(_resolve_table(self.path, new_value))
                except ConfigError as err:
                    raise OverrideError(f"override {key!r}: {err}") from None
            new_section = dataclasses.replace(section, **changes)
            for bad_key, problem in new_section.check():
                raise OverrideError(f"override {key!r} = {value!r}: {section_name}.{bad_key} {problem}")
            robot = dataclasses.replace(robot, **{section_name: new_section})
            recalibrate |= key == "calibration.net_normal_weight_gf"
            applied.append((key, str(value)))
        if recalibrate:
            try:
                robot = _calibrated(robot)
            except ValueError as err:
                raise OverrideError(f"override 'calibration.net_normal_weight_gf': {err}") from None
        return dataclasses.replace(robot, overrides=tuple(applied))


def _override_value(key: str, kind: Any, old: Any, value: Any) -> Any:
    """Turn an override value into the field's type, applying "+x%" / "-x%" to the old value."""
    relative = _parse_percent(value)
    if kind is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "false"):
            return value.lower() == "true"
        raise OverrideError(f"override {key!r}: expected true or false, got {value!r}")
    if kind is str:
        if isinstance(value, str) and relative is None:
            if "\0" in value:
                raise OverrideError(f"override {key!r}: a NUL character is not allowed, got {value!r}")
            return value
        raise OverrideError(f"override {key!r}: expected a string, got {value!r}")
    if kind is int:
        if relative is not None:
            raise OverrideError(f"override {key!r}: give a count, not a relative change of an integer")
        number: Any = value
        if isinstance(value, str):  # "6", and "6.0" or "1e3" when they are whole numbers
            try:
                number = int(value.strip())
            except ValueError:
                try:
                    number = float(value)
                except ValueError:
                    number = None
        if isinstance(number, float) and math.isfinite(number) and number.is_integer():
            number = int(number)
        if isinstance(number, bool) or not isinstance(number, int):
            raise OverrideError(f"override {key!r}: expected an integer, got {value!r}")
        if abs(number) > MAX_INT:
            raise OverrideError(f"override {key!r}: integer out of range (at most ±2**53), got {value!r}")
        return number
    if kind is float:
        if relative is not None:
            return _finite(key, value, old * (1.0 + relative))
        return _as_float(key, value)
    # tuple[float, ...]
    if relative is not None:
        return tuple(_finite(key, value, v * (1.0 + relative)) for v in old)
    if isinstance(value, str):  # from a command line: "0,0.03,-0.025" or "[0, 0.03, -0.025]"
        value = value.strip().removeprefix("[").removesuffix("]").split(",")
    if not isinstance(value, list | tuple) or len(value) != len(old):
        raise OverrideError(f"override {key!r}: expected a list of {len(old)} numbers or '+x%'/'-x%', "
                            f"got {value!r}")
    return tuple(_as_float(key, v) for v in value)


def _finite(key: str, value: Any, number: float) -> float:
    """A relative change's result: finite, or the override is refused (1e300 × +1e10% overflows)."""
    if not math.isfinite(number):
        raise OverrideError(f"override {key!r} = {value!r}: the result is not a finite number ({number})")
    return number


def _parse_percent(value: Any) -> float | None:
    """'+6.4%' -> 0.064, '-10%' -> -0.1; None if the value is not a relative change."""
    if not isinstance(value, str) or not value.strip().endswith("%"):
        return None
    text = value.strip()[:-1].strip()
    if not text or text[0] not in "+-":
        raise OverrideError(f"relative override {value!r} needs an explicit sign: '+x%' or '-x%'")
    try:
        relative = float(text) / 100.0
    except ValueError:
        raise OverrideError(f"relative override {value!r} is not a number followed by %") from None
    if not math.isfinite(relative):
        raise OverrideError(f"relative override {value!r}: the change must be a finite number")
    return relative


def _as_float(key: str, value: Any) -> float:
    if isinstance(value, bool):
        raise OverrideError(f"override {key!r}: expected a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        raise OverrideError(f"override {key!r}: expected a number or '+x%'/'-x%', got {value!r}") from None
    if not math.isfinite(number):
        raise OverrideError(f"override {key!r}: expected a finite number, got {value!r}")
    return number


def parse_override(text: str) -> tuple[str, str]:
    """'pelvis.mass_kg=+6.4%' -> ('pelvis.mass_kg', '+6.4%'), for command lines."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip() or not value.strip():
        raise OverrideError(f"override {text!r} must look like section.key=value (e.g. pelvis.mass_kg=+6.4%)")
    return key.strip(), value.strip()


# ---- loading ----
def robots_dirs() -> list[Path]:
    """Where robot files are looked up, in order: ``robots/`` of every configuration folder
    (``ballu_rt.config.paths``: ``$BALLU_CONFIG_DIR``, the checkout's ``config/``, the installed
    package's)."""
    return [d / "robots" for d in config_dirs()]


def available_robots() -> list[str]:
    names: set[str] = set()
    for d in robots_dirs():
        if d.is_dir():
            names.update(p.stem for p in d.glob("*.yaml"))
    return sorted(names)


def find_robot_file(name_or_path: str | os.PathLike[str]) -> Path:
    """A robot name ('ballu2') -> its file in the first robots folder that has it; a path is taken as is."""
    text = os.fspath(name_or_path)
    if isinstance(name_or_path, os.PathLike) or "/" in text or text.endswith((".yaml", ".yml")):
        return Path(text)
    for d in robots_dirs():
        candidate = d / f"{text}.yaml"
        if candidate.is_file():
            return candidate
    searched = ", ".join(str(d) for d in robots_dirs())
    raise ConfigError(f"no robot named {text!r} (available: {', '.join(available_robots()) or 'none'}; "
                      f"searched {searched})")


def load_robot(name_or_path: str | os.PathLike[str], overrides: Mapping[str, Any] | None = None) -> Robot:
    """Load ``config/robots/<name>.yaml`` (or a path), check it completely, apply optional overrides."""
    path = find_robot_file(name_or_path)
    root = load_yaml(path)
    if not isinstance(root, LocatedDict):
        raise ConfigError("a robot file must be a mapping of sections", path=str(path), line=1)
    root.check_keys(set(SECTIONS) | set(TOP_LEVEL_SCALARS), set(SECTIONS) | set(TOP_LEVEL_SCALARS))
    sections: dict[str, Any] = {}
    for name, cls in SECTIONS.items():
        node = root[name]
        if not isinstance(node, LocatedDict):
            raise root.error(name, f"expected a mapping of keys, got {type(node).__name__}")
        sections[name] = _load_section(cls, node, root, name)
    try:
        table = _load_drag_table(_resolve_table(str(path), sections["drag"].pitch_yaw_table))
    except ConfigError as err:
        raise root["drag"].error("pitch_yaw_table", str(err)) from None
    sections["drag"] = dataclasses.replace(sections["drag"], table=table)
    sections["calibration"] = dataclasses.replace(sections["calibration"], counterweight_kg=0.0)
    robot = Robot(name=root.get_typed("name", str), description=root.get_typed("description", str),
                  path=str(path), **sections)
    try:
        robot = _calibrated(robot)
    except ValueError as err:
        raise root["calibration"].error("net_normal_weight_gf", str(err)) from None
    return robot.with_overrides(overrides) if overrides else robot


def _calibrated(robot: Robot) -> Robot:
    """Set the counterweight so that the scale reads calibration.net_normal_weight_gf (§2.2.2)."""
    bare = dataclasses.replace(robot.calibration, counterweight_kg=0.0)
    without = dataclasses.replace(robot, calibration=bare)
    missing_n = gf_to_n(robot.calibration.net_normal_weight_gf) - without.normal_weight_n
    counterweight_kg = missing_n / robot.gravity_m_per_s2
    if counterweight_kg < -1e-9:
        raise ValueError(f"the robot already weighs {without.normal_weight_gf:.2f} gf on the scale, more "
                         "than "
                         f"{robot.calibration.net_normal_weight_gf} gf; counterweights cannot remove weight "
                         f"(raise balloons.buoyancy_gf or lower a mass)")
    return dataclasses.replace(robot, calibration=dataclasses.replace(
        robot.calibration, counterweight_kg=max(counterweight_kg, 0.0)))


def _load_drag_table(path: Path) -> DragTable:
    """``load_drag_table``, the file checked first as a config file is (size, UTF-8: a ConfigError naming
    the line of a bad byte, not a UnicodeDecodeError)."""
    decode_utf8(read_config_bytes(path, what="drag table"), str(path))
    return load_drag_table(path)


def _resolve_table(robot_path: str, table: str) -> Path:
    table_path = Path(table)
    return table_path if table_path.is_absolute() else Path(robot_path).parent / table_path


def _load_section(cls: type, node: LocatedDict, parent: LocatedDict, section: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in _yaml_fields(cls)]
    node.check_keys(set(names))
    for name in names:
        if name not in node:  # reported at the section's own line, where the key belongs
            raise parent.error(section, f"missing required key '{section}.{name}'")
    values = {name: _read_value(node, name, hints[name]) for name in names}
    obj = cls(**values)
    for key, problem in obj.check():
        raise node.error(key, problem)
    return obj


def _read_value(node: LocatedDict, key: str, kind: Any) -> Any:
    if kind in (float, int, bool, str):
        value = node.get_typed(key, kind)
        if kind is float and not math.isfinite(value):
            raise node.error(key, f"expected a finite number, got {value!r}")
        if kind is int and abs(value) > MAX_INT:
            raise node.error(key, f"integer out of range (at most ±2**53), got {value}")
        if kind is str and "\0" in value:
            raise node.error(key, f"a NUL character is not allowed, got {value!r}")
        return value
    if typing.get_origin(kind) is tuple:
        items = typing.get_args(kind)
        value = node[key]
        if not isinstance(value, list) or len(value) != len(items):
            raise node.error(key, f"expected a list of {len(items)} numbers, got {value!r}")
        out = []
        for i, item in enumerate(value):
            if isinstance(item, int) and not isinstance(item, bool) and abs(item) > MAX_INT:
                raise node.error(key, f"item {i} is out of range (at most ±2**53), got {item}")
            if isinstance(item, bool) or not isinstance(item, int | float) or not math.isfinite(item):
                raise node.error(key, f"item {i} must be a finite number, got {item!r}")
            out.append(float(item))
        return tuple(out)
    raise TypeError(f"unsupported field type {kind!r} for {key}")  # a bug in this module, not in the file

