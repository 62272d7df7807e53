"""BALLU3's on-board state estimator (§2.3.4, Fig. 2.18): IMU, ToF and joint encoders → a ``robot_state``.

    est = OnboardEstimator.from_robot(load_robot("ballu3"))
    est.imu(t_ns, accel_m_per_s2, gyro_rad_per_s)      # every IMU sample, in time order
    est.tof(t_ns, sensor, range_status, range_m)       # every ToF sample
    est.encoders(t_ns, angle_rad, valid)               # every joint_enc sample
    est.knee_command(t_ns, left_bent, right_bent)      # the knee command in force (knee_cmd)
    est.write(rec, now_ns)                             # a robot_state record (SOURCE_ESTIMATOR)

The parts: orientation by the complementary filter (``orientation``), pelvis position, velocity and
acceleration by the Kalman filter (``pelvis_kf``) on the accelerometer (gravity removed with that
orientation), the tilt-corrected ToF ranges and the leg odometry of the support foot (``legs``); feet,
contacts and joints from the encoders. Each group of the record is valid only when its inputs are fresh: an
input is stale after ``estimator.stale_after_periods`` of its sample periods without a sample (the IMU's
``sensors.imu_sample_rate_hz``, the encoders' ``hardware.encoder_rate_hz``, the ToF timing budget
``hardware.tof_timing_budget_ms``); ``health`` says which. A ToF sample that arrives staler than that, behind
the filter's time, is dropped (it would correct the present with the past).

What the sensors cannot give is invalid, not made up: the motor (servo horn) angles — no encoder — and, on a
robot with a neck joint (BALLU2), the balloon: BALLU2's neck has no encoder either. On a rigid mount (BALLU3)
the balloon centre is ``balloons.center_height_above_pelvis_m`` above the pelvis, along the pelvis z.

numpy and filterpy only: it runs on the Pi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ballu_rt.estimation.legs import LegConfig, Legs
from ballu_rt.estimation.orientation import ComplementaryFilter, OrientationConfig
from ballu_rt.estimation.pelvis_kf import PelvisFilter, PelvisFilterConfig, tof_height
from ballu_rt.model.rotations import rotation_from_rpy
from ballu_rt.state.record import PHASE_AIR, PHASE_DS, PHASE_SS, SOURCE_ESTIMATOR

#: The ToF status that is a range (VL53L0X RANGECOMPLETE; ``ballu_rt.sim.sensors.TOF_VALID``).
TOF_VALID = 11
INPUTS = ("imu", "tof_left", "tof_right", "joint_enc")


@dataclass
class InputHealth:
    """One input's bookkeeping: newest sample time, counts."""

    period_ns: int
    last_t_ns: int = -1
    samples: int = 0
    dropped: int = 0      # samples not used: invalid status, too late (stale) or gated out

    def stale(self, now_ns: int, periods: float) -> bool:
        return self.last_t_ns < 0 or now_ns - self.last_t_ns > periods * self.period_ns


@dataclass(frozen=True)
class EstimatorConfig:
    orientation: OrientationConfig
    pelvis: PelvisFilterConfig
    legs: LegConfig
    imu_rotation: np.ndarray              # IMU frame → pelvis frame
    tof_mounts_m: np.ndarray              # (2, 3) pelvis frame
    tof_axes: np.ndarray                  # (2, 3) unit, pelvis frame
    tof_max_range_m: float
    gravity_m_per_s2: float
    stale_after_periods: float
    periods_ns: dict[str, int] = field(default_factory=dict)
    balloon_offset_m: np.ndarray | None = None   # pelvis frame; None: a neck joint without an encoder

    @classmethod
    def from_robot(cls, robot: Any) -> EstimatorConfig:
        s, h = robot.sensors, robot.hardware
        axes = np.array([s.tof_left_axis, s.tof_right_axis], dtype=float)
        imu_ns = round(1e9 / s.imu_sample_rate_hz)
        tof_ns = round(h.tof_timing_budget_ms * 1e6)
        return cls(orientation=OrientationConfig.from_robot(robot),
                   pelvis=PelvisFilterConfig.from_robot(robot),
                   legs=LegConfig.from_robot(robot), imu_rotation=rotation_from_rpy(*s.imu_rpy_rad),
                   tof_mounts_m=np.array([s.tof_left_position_m, s.tof_right_position_m], dtype=float),
                   tof_axes=axes / np.linalg.norm(axes, axis=1, keepdims=True),
                   tof_max_range_m=s.tof_max_range_m, gravity_m_per_s2=robot.gravity_m_per_s2,
                   stale_after_periods=robot.estimator.stale_after_periods,
                   periods_ns={"imu": imu_ns, "tof_left": tof_ns, "tof_right": tof_ns,
                               "joint_enc": round(1e9 / h.encoder_rate_hz)},
                   balloon_offset_m=None if robot.neck.enabled else
                   np.array([0.0, 0.0, robot.balloons.center_height_above_pelvis_m]))


class OnboardEstimator:
    """The estimator of one run; see the module docstring."""

    def __init__(self, config: EstimatorConfig) -> None:
        self.config = config
        self.attitude = ComplementaryFilter(config.orientation)
        self.pelvis = PelvisFilter(config.pelvis)
        self.legs = Legs(config.legs)
        self.inputs = {name: InputHealth(config.periods_ns[name]) for name in INPUTS}
        self.t_ns = -1                      # the filter's time: the newest IMU sample
        self.rotation = np.eye(3)
        self.knee_bent = [False, False]
        self.knee_bent_since_ns = [-1, -1]
        self.phase = PHASE_DS
        self.phase_since_ns = -1
        self._legs_dirty = False
        self._world_acc = np.zeros(3)
        self._gravity = np.array([0.0, 0.0, config.gravity_m_per_s2])
        self._imu_rotated = not np.array_equal(config.imu_rotation, np.eye(3))

    @classmethod
    def from_robot(cls, robot: Any) -> OnboardEstimator:
        return cls(EstimatorConfig.from_robot(robot))

    # -- inputs ---------------------------------------------------------------------------------------------
    def imu(self, t_ns: int, accel_m_per_s2: Any, gyro_rad_per_s: Any) -> None:
        """One IMU sample (IMU frame): orientation, then the Kalman filter's predict and accelerometer
        update."""
        health = self.inputs["imu"]
        if t_ns <= self.t_ns:
            health.dropped += 1
            return
        f = np.asarray(accel_m_per_s2, dtype=float)
        w = np.asarray(gyro_rad_per_s, dtype=float)
        if self._imu_rotated:
            f, w = self.config.imu_rotation @ f, self.config.imu_rotation @ w
        f_t = (float(f[0]), float(f[1]), float(f[2]))
        dt = (t_ns - self.t_ns) * 1e-9 if self.t_ns >= 0 else 0.0
        if dt > self.config.stale_after_periods * health.period_ns * 1e-9:
            dt = 0.0   # after a gap: do not integrate across it
        self.attitude.update((float(w[0]), float(w[1]), float(w[2])), f_t, dt)
        self.rotation = self.attitude.rotation()
        self.pelvis.predict(dt)
        np.subtract(self.rotation @ f, self._gravity, out=self._world_acc)
        self.pelvis.update_accel(self._world_acc)
        self.t_ns = t_ns
        health.last_t_ns = t_ns
        health.samples += 1

    def tof(self, t_ns: int, sensor: int, range_status: int, range_m: float) -> bool:
        """One ToF range; True if it was used (valid status, fresh, within the NIS gate)."""
        name = ("tof_left", "tof_right")[sensor]
        health = self.inputs[name]
        health.samples += 1
        late = self.t_ns >= 0 and self.t_ns - t_ns > self.config.stale_after_periods * health.period_ns
        if (int(range_status) != TOF_VALID or not math.isfinite(range_m) or late
                or not self.attitude.initialised
                or not 0.0 < range_m <= self.config.tof_max_range_m):
            health.dropped += 1
            return False
        height = tof_height(float(range_m), self.rotation, self.config.tof_mounts_m[sensor],
                            self.config.tof_axes[sensor])
        used = self.pelvis.update_height(height, self.pelvis.tof_sigma_m(float(range_m)))
        if used:
            health.last_t_ns = max(health.last_t_ns, t_ns)
        else:
            health.dropped += 1
        return used

    def encoders(self, t_ns: int, angle_rad: Any, valid: Any) -> None:
        """One joint_enc sample (left hip, right hip, left knee, right knee)."""
        self.legs.update_encoders(t_ns, angle_rad, valid)
        health = self.inputs["joint_enc"]
        health.last_t_ns = max(health.last_t_ns, t_ns)
        health.samples += 1
        self._legs_dirty = True

    def knee_command(self, t_ns: int, left_bent: bool, right_bent: bool) -> None:
        """The knee command in force (the state record carries it and how long each knee has been bent)."""
        for leg, bent in enumerate((bool(left_bent), bool(right_bent))):
            if bent and not self.knee_bent[leg]:
                self.knee_bent_since_ns[leg] = t_ns
            self.knee_bent[leg] = bent

    # -- the estimate ---------------------------------------------------------------------------------------
    def correct_legs(self, now_ns: int) -> None:
        """Contacts and leg odometry for the newest encoder sample (once per estimate, not per sample)."""
        if not self._legs_dirty or not self.attitude.initialised:
            return
        self._legs_dirty = False
        legs = self.legs
        if self.inputs["joint_enc"].stale(now_ns, self.config.stale_after_periods):
            legs.contact = [False, False]
            return
        legs.compute_feet()
        p = self.pelvis
        contact = legs.update_contacts(self.t_ns, p.position, p.velocity, self.rotation)
        odo = legs.odometry()
        if odo is not None:
            p.update_position(odo)
        phase = PHASE_DS if all(contact) else PHASE_SS if any(contact) else PHASE_AIR
        if phase != self.phase or self.phase_since_ns < 0:
            self.phase, self.phase_since_ns = phase, self.t_ns

    def health(self, now_ns: int) -> dict[str, bool]:
        """Which inputs are stale at ``now_ns`` (the clock of the samples' t_ns)."""
        return {name: h.stale(now_ns, self.config.stale_after_periods) for name, h in self.inputs.items()}

    def write(self, rec: np.ndarray, now_ns: int) -> np.ndarray:
        """Fill every field of the ``robot_state`` record ``rec`` (a 0-d array) with the estimate at
        ``now_ns``'s freshness (``now_ns`` in the samples' clock)."""
        self.correct_legs(now_ns)
        stale = self.health(now_ns)
        nan = math.nan
        att, p, legs = self.attitude, self.pelvis, self.legs
        imu_ok = not stale["imu"] and att.initialised
        enc_ok = not stale["joint_enc"]
        # the horizontal position and velocity need the leg odometry (the accelerometer alone drifts within a
        # step); the height has it too, the ToF is a second source
        pelvis_ok = imu_ok and enc_ok
        rec["t_ns"] = self.t_ns
        rec["source"] = SOURCE_ESTIMATOR
        rec["orientation_valid"] = imu_ok
        rec["pelvis_quat_wxyz"] = att.q
        rec["pelvis_omega_rad_per_s"] = att.omega_world
        rec["orientation_cov_rad2"] = att.covariance()
        rec["pelvis_valid"] = pelvis_ok
        rec["pelvis_pos_m"] = p.position
        rec["pelvis_vel_m_per_s"] = p.velocity
        rec["pelvis_acc_m_per_s2"] = p.acceleration
        rec["pelvis_pos_cov_m2"] = p.position_covariance()
        rec["pelvis_vel_cov_m2_per_s2"] = p.velocity_covariance()
        offset = self.config.balloon_offset_m
        if offset is not None and imu_ok:
            r_off = self.rotation @ offset
            rec["balloon_valid"] = rec["pelvis_valid"]
            rec["balloon_pos_m"] = p.position + r_off
            rec["balloon_vel_m_per_s"] = p.velocity + np.cross(att.omega_world, r_off)
            rec["neck_rad"] = rec["neck_rate_rad_per_s"] = 0.0
        else:
            rec["balloon_valid"] = False
            rec["balloon_pos_m"] = rec["balloon_vel_m_per_s"] = nan
            rec["neck_rad"] = rec["neck_rate_rad_per_s"] = nan
        valid = legs.valid & enc_ok
        rec["joint_valid"] = (*valid.tolist(), False, False)
        rec["hip_rad"] = legs.angle[:2]
        rec["knee_rad"] = legs.angle[2:]
        rec["hip_rate_rad_per_s"] = legs.rate[:2]
        rec["knee_rate_rad_per_s"] = legs.rate[2:]
        rec["motor_rad"] = rec["motor_rate_rad_per_s"] = nan
        feet_ok = bool(enc_ok and imu_ok and legs.leg_valid(0) and legs.leg_valid(1))
        rec["feet_valid"] = feet_ok and bool(rec["pelvis_valid"])
        rec["foot_pos_m"] = legs.feet_world(p.position, self.rotation)
        rec["contact_valid"] = feet_ok
        rec["foot_contact"] = legs.contact
        rec["phase"] = self.phase
        rec["phase_time_s"] = max(0.0, (self.t_ns - self.phase_since_ns) * 1e-9) if self.phase_since_ns >= 0 \
            else 0.0
        rec["knee_bent_cmd"] = self.knee_bent
        rec["knee_bent_s"] = [max(0.0, (self.t_ns - since) * 1e-9) if bent and since >= 0 else 0.0
                              for bent, since in zip(self.knee_bent, self.knee_bent_since_ns, strict=True)]
        return rec
