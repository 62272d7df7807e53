"""BALLU3's on-board sensors, simulated as physical quantities with their errors (§2.2.8, §2.3.4).

    suite = SensorSuite.from_robot(sim.robot, sim.model, seed=7)
    imu = suite.imu(sim.data)       # ImuReading: specific force (m/s²), rate (rad/s), die temperature (°C)
    enc = suite.encoders(sim.data)  # EncoderReading: left hip, right hip, left knee, right knee (rad)
    tof = suite.tof(sim.data)       # TofReading: range along each beam (m) and VL53L0X device status

Every number comes from the robot file's ``sensors`` section (``ballu_rt.robot.robot.Sensors``). The readings
are physical quantities only — no bus records, no chip registers; a register-level chip emulator can be fed
from them (``TOF_*`` and the ``Sensors`` tables hold the chip facts it needs).

* **IMU** (ISM330DHCX on the pelvis, mount ``imu_position_m`` / ``imu_rpy_deg`` in the pelvis frame):
  MuJoCo's accelerometer convention (specific force, +g upward at rest) and body rate, both in the IMU frame.
  Per sample: scale-factor error (per axis, drawn once per run within ±``*_scale_error_fraction``), turn-on
  bias (per axis, drawn once within ±``*_bias_range_*``), white noise of σ = density·√(ODR/2), then
  quantisation to the LSB of the configured full scale and saturation at the int16 output limit (±32767 LSB:
  ≈ the nominal range for the accelerometer, 1.147 × it for the gyroscope, as the chip's tables give).
* **Encoders** (AM4096): the relative rotation of each hinge's two links, plus a per-joint zero offset (drawn
  once within ±``encoder_zero_offset_range_deg``) and white noise, truncated to whole counts (4096 per turn)
  and wrapped to [-π, π). ``valid`` is false where the magnet gap (``magnet_gaps_m``, from
  ``encoder_magnet_gap_m``; writable for fault injection) is outside ``encoder_magnet_gap_range_m``, with the
  chip's "magnet too far" / "too close" flags.
* **ToF** (VL53L0X × 2, "on the bottom of the pelvis link"): a ray from each mount along its axis (both in
  the pelvis frame) against the floor geom only (``mujoco.mj_ray``; the robot's own geoms are passed through:
  the model's balloon sphere encloses the pelvis, and a leg in the beam must not hide the floor). A tilted
  pelvis gives a longer range than the height. The
  device status follows the chip (ST VL53L0X API, ``vl53l0x_device.h``): 11 RANGECOMPLETE = valid; 6
  RANGEPHASECHECK = the floor lies beyond ``tof_max_range_m`` (the API's "phase fail", which ST's and
  Adafruit's examples report as out of range); 5 SNRCHECK = signal fail: within the range limit but too
  little light returns at grazing incidence (a matte floor returns ∝ cos(incidence)/range², so the limit
  for a floor at incidence θ is ``tof_max_range_m``·√cos θ); 4 MSRCNOTARGET = no target (the beam misses
  the floor, e.g. pointing at or above the horizon). An invalid reading's range is the chip's out-of-range
  value, 8190 mm; valid ranges get noise of σ = √(``tof_noise_m``² + (``tof_noise_fraction``·range)²) and are
  rounded to ``tof_resolution_m``.

Randomness: one ``numpy.random.Generator`` per sensor, all spawned from the suite's ``seed``
(``numpy.random.SeedSequence``), so a seed reproduces a run, and how often one sensor is read does not change
another's noise. ``ideal=True`` switches every error model off — no noise, bias, scale error, offsets,
quantisation or saturation — and gives the exact values (the ToF and encoder validity rules still apply:
they are the measurement's domain, not its error). Zero noise keys (``--set sensors.tof_noise_m=0``) remove
single error sources and keep the rest.

Timing: each call reads the kinematics held in ``data`` (``xpos``, ``xquat``, ``cvel``, ``qacc``): after
``mj_step`` those describe the state at the start of the step (as ``sensordata`` does), after ``mj_forward``
the current one. The three sensors always agree with each other; one ``imu`` call is one sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from ballu_rt.errors import BalluError
from ballu_rt.model.rotations import rotation_from_rpy
from ballu_rt.sim import names

if TYPE_CHECKING:
    from ballu_rt.robot import Robot
    from ballu_rt.robot.robot import Sensors

#: Elements looked up in the model (``ballu_rt.sim.names``): the encoders' joints in the joint_enc order.
PELVIS_BODY = names.PELVIS
FLOOR_GEOM = names.FLOOR
ENCODER_JOINTS = tuple(names.joint(side, part) for part in (names.HIP, names.KNEE) for side in names.SIDES)
TOF_SENSORS = names.SIDES

#: ISM330DHCX output registers are int16: the output saturates at these counts.
IMU_OUTPUT_MIN_LSB, IMU_OUTPUT_MAX_LSB = -32768, 32767

#: VL53L0X device status (RESULT_RANGE_STATUS bits [6:3]), names from ST's VL53L0X API (vl53l0x_device.h).
TOF_VALID = 11  # VL53L0X_DEVICEERROR_RANGECOMPLETE
TOF_OUT_OF_RANGE = 6  # VL53L0X_DEVICEERROR_RANGEPHASECHECK: the API's "phase fail", reported as out of range
TOF_SIGNAL_FAIL = 5  # VL53L0X_DEVICEERROR_SNRCHECK: too little returned light
TOF_NO_TARGET = 4  # VL53L0X_DEVICEERROR_MSRCNOTARGET
#: What the range register reads when there is no valid range (notes/hardware.md: ~8190 mm, unverified).
TOF_OUT_OF_RANGE_MM = 8190
TOF_OUT_OF_RANGE_M = TOF_OUT_OF_RANGE_MM * 1e-3
#: What the Pololu vl53l0x-arduino driver's readRange*Millimeters() returns on an I²C timeout (for the chip
#: emulator and the driver; a physical reading never has it).
TOF_TIMEOUT_MM = 65535


@dataclass(frozen=True)
class ImuReading:
    """One ISM330DHCX sample, in the IMU frame."""

    accel_m_per_s2: np.ndarray
    """(3,) specific force (MuJoCo's accelerometer convention: +g upward at rest)."""
    gyro_rad_per_s: np.ndarray
    """(3,) angular rate."""
    temp_c: float
    """Die temperature."""


@dataclass(frozen=True)
class EncoderReading:
    """The four AM4096 joint encoders in ``ENCODER_JOINTS`` order: left hip, right hip, left knee, right knee.

    Angles follow the model's joint conventions (hip positive = foot forward, knee positive = flexed).
    An invalid reading's angle is what the chip would output, not to be trusted.
    """

    angle_rad: np.ndarray
    """(4,) joint angles."""
    valid: np.ndarray
    """(4,) bool: the magnet is within the chip's working gap."""
    magnet_too_far: np.ndarray
    """(4,) bool."""
    magnet_too_close: np.ndarray
    """(4,) bool."""


@dataclass(frozen=True)
class TofReading:
    """The two VL53L0X sensors, in ``TOF_SENSORS`` order (left, right)."""

    range_m: np.ndarray
    """(2,) range along each beam; ``TOF_OUT_OF_RANGE_M`` where the status is not ``TOF_VALID``."""
    status: np.ndarray
    """(2,) uint8 device status: TOF_VALID, TOF_OUT_OF_RANGE, TOF_SIGNAL_FAIL or TOF_NO_TARGET."""

    @property
    def valid(self) -> np.ndarray:
        return self.status == TOF_VALID


def _quantise(values: np.ndarray, lsb: Any, low: int, high: int) -> np.ndarray:
    """Round to whole LSBs and saturate at the output register's limits."""
    return np.clip(np.rint(values / lsb), low, high) * lsb


class SensorSuite:
    """The simulated sensor kit of one run: construct once per model, call once per sample.

    Args:
        sensors: the robot file's ``sensors`` section.
        model: the MuJoCo model (body "pelvis", geom "floor", hinge joints ``ENCODER_JOINTS``).
        seed: seeds every random draw (turn-on biases, scale errors, offsets, noise); None: fresh entropy.
        ideal: exact values, every error model off (see the module docstring).
    """

    def __init__(self, sensors: Sensors, model: mujoco.MjModel, *, seed: int | None = None,
                 ideal: bool = False) -> None:
        self.config = sensors
        self.model = model
        self.ideal = ideal
        self._pelvis = _id(model, mujoco.mjtObj.mjOBJ_BODY, PELVIS_BODY, "body")
        self._floor = _id(model, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM, "geom")
        self._init_imu(sensors)
        self._init_encoders(sensors, model)
        self._init_tof(sensors)
        imu_seq, encoder_seq, tof_seq = np.random.SeedSequence(seed).spawn(3)
        self._imu_rng = np.random.default_rng(imu_seq)
        self._encoder_rng = np.random.default_rng(encoder_seq)
        self._tof_rng = np.random.default_rng(tof_seq)
        s, rng = sensors, self._imu_rng
        # Per-run errors, drawn once (zeroed when ideal, but drawn anyway: ``ideal`` keeps the noise streams).
        # Accelerometer and gyroscope are processed as one 6-vector; the public arrays are views into it, so
        # changing one in place (fault injection) changes the readings.
        self._imu_bias = np.concatenate([rng.uniform(-1.0, 1.0, 3) * s.imu_accel_bias_range_m_per_s2,
                                         rng.uniform(-1.0, 1.0, 3) * s.imu_gyro_bias_range_rad_per_s])
        self._imu_scale_error = np.concatenate([rng.uniform(-1.0, 1.0, 3) * s.imu_accel_scale_error_fraction,
                                                rng.uniform(-1.0, 1.0, 3) * s.imu_gyro_scale_error_fraction])
        self.encoder_zero_offsets_rad = (self._encoder_rng.uniform(-1.0, 1.0, len(ENCODER_JOINTS))
                                         * s.encoder_zero_offset_range_rad)
        if ideal:
            for array in (self._imu_bias, self._imu_scale_error, self.encoder_zero_offsets_rad):
                array[:] = 0.0
        self.accel_bias_m_per_s2 = self._imu_bias[:3]
        self.gyro_bias_rad_per_s = self._imu_bias[3:]
        self.accel_scale_error = self._imu_scale_error[:3]
        self.gyro_scale_error = self._imu_scale_error[3:]
        self.magnet_gaps_m = np.full(len(ENCODER_JOINTS), s.encoder_magnet_gap_m)
        """Magnet-to-chip gap per joint; change an entry to make that encoder report a bad magnet."""

    @classmethod
    def from_robot(cls, robot: Robot, model: mujoco.MjModel, *, seed: int | None = None,
                   ideal: bool = False) -> SensorSuite:
        return cls(robot.sensors, model, seed=seed, ideal=ideal)

    # ------------------------------------------------------------------ IMU
    def _init_imu(self, s: Sensors) -> None:
        self._imu_pos = tuple(float(v) for v in s.imu_position_m)
        self._imu_offset = any(v != 0.0 for v in self._imu_pos)
        rot_t = rotation_from_rpy(*s.imu_rpy_rad).T  # pelvis frame -> IMU frame
        self._imu_rot_t6 = np.zeros((6, 6))  # both halves of [accel; gyro] at once
        self._imu_rot_t6[:3, :3] = self._imu_rot_t6[3:, 3:] = rot_t
        self._imu_noise = np.repeat([s.imu_accel_noise_m_per_s2, s.imu_gyro_noise_rad_per_s], 3)
        self._imu_lsb = np.repeat([s.imu_accel_lsb_m_per_s2, s.imu_gyro_lsb_rad_per_s], 3)
        temp_lsb = min(max(round((s.imu_die_temperature_c - s.TEMP_AT_ZERO_LSB_C) * s.TEMP_LSB_PER_C),
                           IMU_OUTPUT_MIN_LSB), IMU_OUTPUT_MAX_LSB)
        self._imu_temp_c = float(s.TEMP_AT_ZERO_LSB_C + temp_lsb / s.TEMP_LSB_PER_C)
        self._acc6 = np.zeros(6)
        self._vel6 = np.zeros(6)
        self._imu6 = np.zeros(6)

    def imu(self, data: mujoco.MjData) -> ImuReading:
        """One IMU sample for the kinematics in ``data`` (runs ``mj_rnePostConstraint`` on it)."""
        m = self.model
        # Specific force and rate at the pelvis origin, pelvis frame. XBODY: the body frame at its origin;
        # BODY would be the frame of its principal axes of inertia.
        mujoco.mj_rnePostConstraint(m, data)
        mujoco.mj_objectAcceleration(m, data, mujoco.mjtObj.mjOBJ_XBODY, self._pelvis, self._acc6, 1)
        mujoco.mj_objectVelocity(m, data, mujoco.mjtObj.mjOBJ_XBODY, self._pelvis, self._vel6, 1)
        v = self._imu6
        v[:3] = self._acc6[3:]
        v[3:] = self._vel6[:3]
        if self._imu_offset:  # rigid body: a_p = a_o + α × p + ω × (ω × p)
            px, py, pz = self._imu_pos
            ax, ay, az = self._acc6[:3].tolist()
            wx, wy, wz = self._vel6[:3].tolist()
            cx, cy, cz = wy * pz - wz * py, wz * px - wx * pz, wx * py - wy * px  # ω × p
            v[0] += ay * pz - az * py + wy * cz - wz * cy
            v[1] += az * px - ax * pz + wz * cx - wx * cz
            v[2] += ax * py - ay * px + wx * cy - wy * cx
        v = self._imu_rot_t6 @ v
        if self.ideal:
            return ImuReading(accel_m_per_s2=v[:3], gyro_rad_per_s=v[3:],
                              temp_c=float(self.config.imu_die_temperature_c))
        noise = self._imu_rng.standard_normal(6) * self._imu_noise
        v = v * (1.0 + self._imu_scale_error) + self._imu_bias + noise
        v = _quantise(v, self._imu_lsb, IMU_OUTPUT_MIN_LSB, IMU_OUTPUT_MAX_LSB)
        return ImuReading(accel_m_per_s2=v[:3], gyro_rad_per_s=v[3:], temp_c=self._imu_temp_c)

    # ------------------------------------------------------------------ encoders
    def _init_encoders(self, s: Sensors, m: mujoco.MjModel) -> None:
        joints = []
        for name in ENCODER_JOINTS:
            j = _id(m, mujoco.mjtObj.mjOBJ_JOINT, name, "joint")
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise BalluError(f"the encoder joint {name!r} must be a hinge")
            body = int(m.jnt_bodyid[j])
            if m.body_jntnum[body] != 1:
                raise BalluError(f"the body of encoder joint {name!r} must have that joint only")
            axis = m.jnt_axis[j] / np.linalg.norm(m.jnt_axis[j])
            joints.append((body, int(m.body_parentid[body]), tuple(m.body_quat[body].tolist()),
                           tuple(axis.tolist()), float(m.qpos0[m.jnt_qposadr[j]])))
        self._enc_joints = tuple(joints)

    def encoders(self, data: mujoco.MjData) -> EncoderReading:
        """The joint angles, measured as the rotation of each joint's child link relative to its parent."""
        s = self.config
        xquat = data.xquat
        angles = []
        for child, parent, (bw, bx, by, bz), (ux, uy, uz), ref in self._enc_joints:
            # xquat(child) = xquat(parent) · body_quat(child) · rot(axis, q - qpos0): solve for q.
            pw, px, py, pz = xquat[parent].tolist()
            fw, fx, fy, fz = (pw * bw - px * bx - py * by - pz * bz, pw * bx + px * bw + py * bz - pz * by,
                              pw * by - px * bz + py * bw + pz * bx, pw * bz + px * by - py * bx + pz * bw)
            cw, cx, cy, cz = xquat[child].tolist()
            rw = fw * cw + fx * cx + fy * cy + fz * cz  # conj(f) · c
            rx = fw * cx - fx * cw - fy * cz + fz * cy
            ry = fw * cy + fx * cz - fy * cw - fz * cx
            rz = fw * cz - fx * cy + fy * cx - fz * cw
            angles.append(2.0 * math.atan2(rx * ux + ry * uy + rz * uz, rw) + ref)
        if not self.ideal:
            noise = self._encoder_rng.standard_normal(len(angles)) * s.encoder_noise_rad
            angles = (np.array(angles) + self.encoder_zero_offsets_rad + noise).tolist()
        two_pi = 2.0 * math.pi
        angles = [(a + math.pi) % two_pi - math.pi for a in angles]  # an absolute encoder: one turn
        if not self.ideal:  # the chip outputs whole counts, floor(angle / count), of one turn
            n, count = s.encoder_counts_per_turn, s.encoder_count_rad
            angles = [((math.floor(a / count) + n // 2) % n - n // 2) * count for a in angles]
        angle = np.array(angles)
        low, high = s.encoder_magnet_gap_range_m
        gaps = self.magnet_gaps_m
        too_far, too_close = gaps > high, gaps < low
        return EncoderReading(angle_rad=angle, valid=~(too_far | too_close), magnet_too_far=too_far,
                              magnet_too_close=too_close)

    # ------------------------------------------------------------------ time of flight
    def _init_tof(self, s: Sensors) -> None:
        self._tof_pos = np.array([s.tof_left_position_m, s.tof_right_position_m], dtype=float)
        axes = np.array([s.tof_left_axis, s.tof_right_axis], dtype=float)
        self._tof_axis = axes / np.linalg.norm(axes, axis=1, keepdims=True)
        self._ray_geom = np.zeros(1, dtype=np.int32)
        self._ray_normal = np.zeros(3)
        self._tof_skip = [-1] * len(TOF_SENSORS)  # a robot body to leave out of each sensor's first cast

    def tof(self, data: mujoco.MjData) -> TofReading:
        """Both ranges along the beams, and each reading's device status."""
        s = self.config
        rot = data.xmat[self._pelvis].reshape(3, 3)
        origins = data.xpos[self._pelvis] + self._tof_pos @ rot.T
        beams = self._tof_axis @ rot.T
        limit = s.tof_max_range_m
        ranges, status = [TOF_OUT_OF_RANGE_M] * len(TOF_SENSORS), [TOF_NO_TARGET] * len(TOF_SENSORS)
        for i in range(len(TOF_SENSORS)):
            distance, cos_incidence = self._floor_distance(data, origins[i], beams[i], i)
            if distance < 0.0:
                continue
            if distance > limit:
                status[i] = TOF_OUT_OF_RANGE
            elif distance > limit * math.sqrt(cos_incidence):
                status[i] = TOF_SIGNAL_FAIL
            else:
                status[i] = TOF_VALID
                ranges[i] = distance
        if not self.ideal:
            noise = self._tof_rng.standard_normal(len(TOF_SENSORS)).tolist()  # drawn for every reading
            for i, z in enumerate(noise):
                if status[i] == TOF_VALID:
                    sigma = math.hypot(s.tof_noise_m, s.tof_noise_fraction * ranges[i])
                    steps = round((ranges[i] + z * sigma) / s.tof_resolution_m)
                    ranges[i] = max(steps * s.tof_resolution_m, 0.0)
        return TofReading(range_m=np.array(ranges), status=np.array(status, dtype=np.uint8))

    def _floor_distance(self, data: mujoco.MjData, origin: np.ndarray, direction: np.ndarray,
                        sensor: int) -> tuple[float, float]:
        """Distance along the unit ``direction`` from ``origin`` to the floor geom (-1 if the ray misses it),
        and the cosine of the incidence angle there. The robot's own geoms are passed through: the body that
        blocked this sensor's last ray (in the BALLU model the balloon sphere, which encloses the pelvis) is
        excluded from the first cast, anything else is stepped through."""
        m, geom, normal = self.model, self._ray_geom, self._ray_normal
        hit = mujoco.mj_ray(m, data, origin, direction, None, 1, self._tof_skip[sensor], geom, normal)
        if geom[0] == self._floor:  # the usual case
            return hit, abs(float(direction @ normal))
        if hit >= 0.0:
            self._tof_skip[sensor] = int(m.geom_bodyid[geom[0]])
        start, travelled = np.array(origin, dtype=float), 0.0
        for _ in range(2 * m.ngeom):  # each robot geom costs at most an entry and an exit
            if hit < 0.0:
                return -1.0, 0.0
            step = hit + 1e-9  # just past this robot surface
            start += step * direction
            travelled += step
            hit = mujoco.mj_ray(m, data, start, direction, None, 1, -1, geom, normal)
            if geom[0] == self._floor:
                return travelled + hit, abs(float(direction @ normal))
        return -1.0, 0.0


def _id(model: mujoco.MjModel, kind: Any, name: str, what: str) -> int:
    index = mujoco.mj_name2id(model, kind, name)
    if index < 0:
        raise BalluError(f"the model has no {what} named {name!r}, which the simulated sensors need")
    return int(index)
