"""The pelvis position, velocity and acceleration by a Kalman filter (§2.3.4, Fig. 2.18; [32]).

``filterpy.kalman.KalmanFilter`` on the state ``[p, v, a]`` per world axis (x, y, z: nine states, the axes
uncoupled), a constant-acceleration model driven by white jerk
(``estimator.jerk_noise_m_per_s3_per_sqrt_hz``).
Measurements:

- the accelerometer, once per IMU sample: the world acceleration ``R·f − g·e_z`` (R from the complementary
  filter), noise ``estimator.accel_measurement_noise_m_per_s2``;
- each ToF range, corrected for the sensor's tilt with the orientation (``tof_height``: exact for a flat floor
  at z = 0), noise from the sensors section's model (√(tof_noise_m² + (tof_noise_fraction·range)²)); a reading
  whose status is not valid is dropped, one whose normalised innovation squared exceeds
  ``estimator.tof_nis_gate`` (χ²(1)) is rejected and counted (off the floor's edge, something in the beam);
- leg odometry: the pelvis position a foot in contact implies (``ballu_rt.estimation.legs``), noise
  ``estimator.odometry_noise_m``.

The predict step's F and Q depend on dt only; they are cached per multiple of ``DT_STEP_S`` (0.1 ms), the
remainder carried to the next predict: the IMU's sample period jitters by a few of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

#: Index of each axis' position, velocity, acceleration in the state vector.
POS, VEL, ACC = (0, 3, 6), (1, 4, 7), (2, 5, 8)
_POS, _VEL, _ACC = np.array(POS), np.array(VEL), np.array(ACC)
_POS_POS, _VEL_VEL = np.ix_(POS, POS), np.ix_(VEL, VEL)
#: The predict step's time quantum (F and Q are cached per multiple of it; the remainder is carried over).
DT_STEP_S = 1e-4


@dataclass(frozen=True)
class PelvisFilterConfig:
    jerk_noise_m_per_s3_per_sqrt_hz: float
    accel_noise_m_per_s2: float
    tof_noise_m: float
    tof_noise_fraction: float
    tof_nis_gate: float
    odometry_noise_m: float
    gravity_m_per_s2: float
    initial_height_m: float

    @classmethod
    def from_robot(cls, robot: object) -> PelvisFilterConfig:
        e, s = robot.estimator, robot.sensors  # type: ignore[attr-defined]
        return cls(jerk_noise_m_per_s3_per_sqrt_hz=e.jerk_noise_m_per_s3_per_sqrt_hz,
                   accel_noise_m_per_s2=e.accel_measurement_noise_m_per_s2, tof_noise_m=s.tof_noise_m,
                   tof_noise_fraction=s.tof_noise_fraction, tof_nis_gate=e.tof_nis_gate,
                   odometry_noise_m=e.odometry_noise_m, gravity_m_per_s2=robot.gravity_m_per_s2,  # type: ignore[attr-defined]
                   initial_height_m=robot.standing_height_m)  # type: ignore[attr-defined]


def tof_height(range_m: float, rotation: np.ndarray, mount_m: np.ndarray, axis: np.ndarray) -> float:
    """The pelvis centre's height above a flat floor at z = 0 from one range along a tilted beam.

    The sensor at ``mount_m`` (pelvis frame) looks along the unit ``axis`` (pelvis frame); ``rotation`` is
    pelvis → world. The beam hits the floor where p_z + (R·m)_z + r·(R·a)_z = 0.
    """
    return float(-(rotation[2] @ mount_m) - range_m * (rotation[2] @ axis))


def _block(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One axis' F and Q (per unit jerk density²) of the constant-acceleration model."""
    f = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    q = np.array([[dt ** 5 / 20, dt ** 4 / 8, dt ** 3 / 6],
                  [dt ** 4 / 8, dt ** 3 / 3, dt ** 2 / 2],
                  [dt ** 3 / 6, dt ** 2 / 2, dt]])
    return f, q


class PelvisFilter:
    """The pelvis Kalman filter; ``predict(dt)`` then the updates, in time order."""

    def __init__(self, config: PelvisFilterConfig) -> None:
        self.config = config
        kf = KalmanFilter(dim_x=9, dim_z=3)
        kf.x = np.zeros((9, 1))
        kf.x[POS[2], 0] = config.initial_height_m
        # a standing start: the position is known to a few cm, the robot at rest
        kf.P = np.diag([0.05 ** 2, 0.05 ** 2, 1.0, 0.05 ** 2, 0.05 ** 2, 1.0, 0.05 ** 2, 0.05 ** 2, 1.0])
        self.kf = kf
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._dt_carry_s = 0.0
        self.h_acc = np.zeros((3, 9))
        self.h_acc[[0, 1, 2], list(ACC)] = 1.0
        self.r_acc = np.eye(3) * config.accel_noise_m_per_s2 ** 2
        self.h_z = np.zeros((1, 9))
        self.h_z[0, POS[2]] = 1.0
        self.h_pos = np.zeros((3, 9))
        self.h_pos[[0, 1, 2], list(POS)] = 1.0
        self.h_xy = self.h_pos[:2].copy()
        self.r_odo3 = np.eye(3) * config.odometry_noise_m ** 2
        self.r_odo2 = np.eye(2) * config.odometry_noise_m ** 2
        self.tof_used = 0
        self.tof_rejected = 0
        self.last_nis = math.nan
        self.nis_accel = math.nan

    def _model(self, key: int) -> tuple[np.ndarray, np.ndarray]:
        """F and Q for dt = key × DT_STEP_S, cached (a sample period jitters by a few DT_STEP_S)."""
        m = self._cache.get(key)
        if m is None:
            f1, q1 = _block(key * DT_STEP_S)
            f, q = np.zeros((9, 9)), np.zeros((9, 9))
            q1 = q1 * self.config.jerk_noise_m_per_s3_per_sqrt_hz ** 2
            for axis in range(3):
                idx = np.ix_((POS[axis], VEL[axis], ACC[axis]), (POS[axis], VEL[axis], ACC[axis]))
                f[idx], q[idx] = f1, q1
            if len(self._cache) > 256:
                self._cache.clear()
            m = self._cache[key] = (f, q)
        return m

    def predict(self, dt_s: float) -> None:
        """Predict ``dt_s`` ahead, in whole DT_STEP_S; the remainder is carried to the next predict, so the
        filter's time stays exact while F and Q come from a small cache."""
        if dt_s > 0.0:
            total = dt_s + self._dt_carry_s
            key = round(total / DT_STEP_S)
            self._dt_carry_s = total - key * DT_STEP_S
            if key > 0:
                f, q = self._model(key)
                self.kf.predict(F=f, Q=q)

    def update_accel(self, world_acc_m_per_s2: np.ndarray) -> None:
        """The world-frame acceleration (gravity removed)."""
        self.kf.update(np.asarray(world_acc_m_per_s2, dtype=float).reshape(3, 1), R=self.r_acc, H=self.h_acc)

    def tof_sigma_m(self, range_m: float) -> float:
        c = self.config
        return math.hypot(c.tof_noise_m, c.tof_noise_fraction * range_m)

    def update_height(self, height_m: float, sigma_m: float) -> bool:
        """One tilt-corrected ToF height; False (and not used) if its NIS is beyond the gate."""
        kf = self.kf
        s = float(kf.P[POS[2], POS[2]]) + sigma_m * sigma_m
        innovation = height_m - float(kf.x[POS[2], 0])
        nis = innovation * innovation / s
        self.last_nis = nis
        if nis > self.config.tof_nis_gate:
            self.tof_rejected += 1
            return False
        kf.update(np.array([[height_m]]), R=np.array([[sigma_m * sigma_m]]), H=self.h_z)
        self.tof_used += 1
        return True

    def update_position(self, pos_m: np.ndarray, *, with_height: bool = True) -> None:
        """Leg odometry: the pelvis position (x, y and, on a floor, z) a foot in contact implies."""
        p = np.asarray(pos_m, dtype=float)
        if with_height:
            self.kf.update(p.reshape(3, 1), R=self.r_odo3, H=self.h_pos)
        else:
            self.kf.update(p[:2].reshape(2, 1), R=self.r_odo2, H=self.h_xy)

    @property
    def position(self) -> np.ndarray:
        return self.kf.x[_POS, 0]

    @property
    def velocity(self) -> np.ndarray:
        return self.kf.x[_VEL, 0]

    @property
    def acceleration(self) -> np.ndarray:
        return self.kf.x[_ACC, 0]

    def position_covariance(self) -> np.ndarray:
        return self.kf.P[_POS_POS]

    def velocity_covariance(self) -> np.ndarray:
        return self.kf.P[_VEL_VEL]
