"""The pelvis orientation by a complementary filter (§2.3.4, Fig. 2.18; the dissertation's [28]).

Two sources: the integral of the gyroscope's rate, and the accelerometer's gravity direction. Fused as
Mahony's explicit complementary filter (proportional part): the rate that is integrated is the gyro's, minus
its bias, plus ``k·(f̂ × û)`` where f̂ is the measured specific force's direction and û the up direction the
current estimate predicts, both in the pelvis frame. With ``k = 1/τ`` a tilt error decays with the time
constant τ (``estimator.orientation_time_constant_s``); the gyro's noise is low-passed by the same τ.
The accelerometer speaks only while ``| |f| − g |`` is within ``estimator.accel_gravity_tolerance_m_per_s2``
(a foot strike's 3 g says nothing about gravity). Yaw has no absolute reference: it is the gyro's integral.

Gyro bias at rest: while every axis of the raw rate is within ``gyro_bias_rest_rate_dps`` and the specific
force is within ``gyro_bias_rest_accel_m_per_s2`` of g, for ``gyro_bias_rest_s``, the raw rate is the bias: it
is low-passed into the bias estimate (``gyro_bias_time_constant_s``). While walking, Mahony's integral term
(ḃ = −k_i·e, k_i = 1/(τ·``gyro_bias_walking_time_constant_s``)) keeps learning the roll and pitch axes' bias
from the accelerometer's correction: a robot that starts walking at once would otherwise keep a pitch error of
bias × τ (1 dps × 1 s ≈ 1°).

Plain-float arithmetic (no numpy per sample): it runs at the IMU rate on a Pi Zero 2 W.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ballu_rt.errors import BalluError


@dataclass(frozen=True)
class OrientationConfig:
    """The complementary filter's settings (from the robot file: ``from_robot``)."""

    time_constant_s: float
    gravity_m_per_s2: float
    gravity_tolerance_m_per_s2: float
    rest_rate_rad_per_s: float
    rest_accel_m_per_s2: float
    rest_s: float
    bias_time_constant_s: float
    bias_walking_time_constant_s: float
    gyro_noise_rad_per_s: float
    """One sample's white noise σ (sensors section), for the covariance."""
    accel_noise_m_per_s2: float
    gyro_bias_range_rad_per_s: float
    """The half-width of the turn-on bias (sensors section): the initial bias uncertainty."""

    @classmethod
    def from_robot(cls, robot: object) -> OrientationConfig:
        e, s = robot.estimator, robot.sensors  # type: ignore[attr-defined]
        return cls(time_constant_s=e.orientation_time_constant_s, gravity_m_per_s2=robot.gravity_m_per_s2,  # type: ignore[attr-defined]
                   gravity_tolerance_m_per_s2=e.accel_gravity_tolerance_m_per_s2,
                   rest_rate_rad_per_s=e.gyro_bias_rest_rate_rad_per_s,
                   rest_accel_m_per_s2=e.gyro_bias_rest_accel_m_per_s2, rest_s=e.gyro_bias_rest_s,
                   bias_time_constant_s=e.gyro_bias_time_constant_s,
                   bias_walking_time_constant_s=e.gyro_bias_walking_time_constant_s,
                   gyro_noise_rad_per_s=s.imu_gyro_noise_rad_per_s,
                   accel_noise_m_per_s2=s.imu_accel_noise_m_per_s2,
                   gyro_bias_range_rad_per_s=s.imu_gyro_bias_range_rad_per_s)


class ComplementaryFilter:
    """Orientation (pelvis → world quaternion, w x y z) from gyro and accelerometer samples in the pelvis
    frame. ``update`` once per IMU sample; ``initialise`` (or the first ``update``) levels it on gravity."""

    def __init__(self, config: OrientationConfig) -> None:
        self.config = config
        self.q = [1.0, 0.0, 0.0, 0.0]
        self.bias = [0.0, 0.0, 0.0]
        self.omega_world = [0.0, 0.0, 0.0]
        self.initialised = False
        self.at_rest_s = 0.0
        self.bias_learnt_s = 0.0
        self.accel_used = False
        # error variances of roll, pitch (tilt) and yaw, rad²: a scalar model of the filter (see covariance)
        b2 = config.gyro_bias_range_rad_per_s ** 2 / 3.0  # variance of the uniform turn-on bias
        self.bias_var = b2
        self.tilt_var = 0.0
        self.yaw_var = 0.0

    def initialise(self, accel: tuple[float, float, float], yaw_rad: float = 0.0) -> None:
        """Level the estimate on one specific-force sample (roll and pitch from gravity), yaw as given."""
        fx, fy, fz = accel
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        if not norm > 0.0:
            raise BalluError("cannot level the orientation on a zero accelerometer sample")
        roll = math.atan2(fy, fz)
        pitch = math.atan2(-fx, math.hypot(fy, fz))
        from ballu_rt.model.rotations import quat_from_rpy

        self.q = list(quat_from_rpy(roll, pitch, yaw_rad))
        self.initialised = True
        self.tilt_var = (self.config.accel_noise_m_per_s2 / self.config.gravity_m_per_s2) ** 2

    def update(self, gyro: tuple[float, float, float], accel: tuple[float, float, float],
               dt_s: float) -> None:
        """One IMU sample (pelvis frame: rate in rad/s, specific force in m/s², +g up at rest), ``dt_s`` since
        the previous one."""
        c = self.config
        if not self.initialised:
            self.initialise(accel)
            return
        if not dt_s > 0.0:
            return
        gx, gy, gz = gyro
        fx, fy, fz = accel
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        # bias at rest
        still = (abs(gx) < c.rest_rate_rad_per_s and abs(gy) < c.rest_rate_rad_per_s
                 and abs(gz) < c.rest_rate_rad_per_s and abs(fn - c.gravity_m_per_s2) < c.rest_accel_m_per_s2)
        self.at_rest_s = self.at_rest_s + dt_s if still else 0.0
        b = self.bias
        if self.at_rest_s >= c.rest_s:
            k_b = dt_s / (c.bias_time_constant_s + dt_s)
            b[0] += k_b * (gx - b[0])
            b[1] += k_b * (gy - b[1])
            b[2] += k_b * (gz - b[2])
            self.bias_learnt_s += dt_s
            # the low-pass's output variance: the gyro noise averaged over its time constant
            floor = c.gyro_noise_rad_per_s ** 2 * k_b / 2.0
            self.bias_var = (1.0 - k_b) ** 2 * self.bias_var + k_b ** 2 * c.gyro_noise_rad_per_s ** 2
            self.bias_var = max(self.bias_var, floor)
        wx, wy, wz = gx - b[0], gy - b[1], gz - b[2]
        w, x, y, z = self.q
        # accelerometer correction: measured up (f̂) against the estimate's up û = Rᵀ e_z
        self.accel_used = fn > 0.0 and abs(fn - c.gravity_m_per_s2) < c.gravity_tolerance_m_per_s2
        if self.accel_used:
            ux, uy, uz = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
            ax, ay, az = fx / fn, fy / fn, fz / fn
            ex, ey, ez = ay * uz - az * uy, az * ux - ax * uz, ax * uy - ay * ux
            k = 1.0 / c.time_constant_s
            wx += k * ex
            wy += k * ey
            wz += k * ez
            if self.at_rest_s < c.rest_s:   # walking: Mahony's integral term, ḃ = −k_i·e
                k_i = dt_s / (c.time_constant_s * c.bias_walking_time_constant_s)
                b[0] -= k_i * ex
                b[1] -= k_i * ey
                b[2] -= k_i * ez
        # q ← q ⊗ exp(ω dt / 2)
        h = 0.5 * dt_s
        dw, dx, dy, dz = 1.0, wx * h, wy * h, wz * h
        nw = w * dw - x * dx - y * dy - z * dz
        nx = w * dx + x * dw + y * dz - z * dy
        ny = w * dy - x * dz + y * dw + z * dx
        nz = w * dz + x * dy - y * dx + z * dw
        n = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        self.q = [nw * n, nx * n, ny * n, nz * n]
        # ω in the world frame (what the state record carries)
        w, x, y, z = self.q
        rx, ry, rz = gx - b[0], gy - b[1], gz - b[2]
        self.omega_world = [
            (1 - 2 * (y * y + z * z)) * rx + 2 * (x * y - w * z) * ry + 2 * (x * z + w * y) * rz,
            2 * (x * y + w * z) * rx + (1 - 2 * (x * x + z * z)) * ry + 2 * (y * z - w * x) * rz,
            2 * (x * z - w * y) * rx + 2 * (y * z + w * x) * ry + (1 - 2 * (x * x + y * y)) * rz,
        ]
        # error variances: the gyro noise and the bias uncertainty integrate; the accelerometer pulls tilt in
        grow = c.gyro_noise_rad_per_s ** 2 * dt_s * dt_s + self.bias_var * dt_s * dt_s
        self.yaw_var += grow
        self.tilt_var += grow
        if self.accel_used:
            k = dt_s / c.time_constant_s
            meas = (c.accel_noise_m_per_s2 / c.gravity_m_per_s2) ** 2
            self.tilt_var = (1.0 - k) ** 2 * self.tilt_var + k * k * meas

    def rotation(self) -> np.ndarray:
        """The pelvis → world rotation matrix."""
        from ballu_rt.model.rotations import quat_to_matrix

        return quat_to_matrix(*self.q)

    def covariance(self) -> np.ndarray:
        """Diagonal covariance of the roll, pitch, yaw error (rad²), from a scalar model of the filter: the
        gyro noise and bias uncertainty integrated, the tilt pulled in by the accelerometer. A guide for the
        consumer (which group to trust), not a Kalman covariance."""
        return np.diag([self.tilt_var, self.tilt_var, self.yaw_var])
