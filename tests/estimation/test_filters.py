"""The on-board estimator's filters on synthetic data with known noise: consistency (NEES within its χ²
bounds), exact tilt compensation, gyro bias at rest, a stale ToF, an outlier gated, and the knobs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ballu_rt.estimation.onboard import OnboardEstimator
from ballu_rt.estimation.orientation import ComplementaryFilter, OrientationConfig
from ballu_rt.estimation.pelvis_kf import PelvisFilter, PelvisFilterConfig, tof_height
from ballu_rt.model.rotations import quat_from_rpy, quat_to_matrix, rotation_from_rpy
from ballu_rt.robot import load_robot
from ballu_rt.state.observation import euler_zyx

G = 9.80665
ROBOT = load_robot("ballu3")

# χ² quantiles (scipy.stats.chi2.ppf), written out so the test needs no scipy call:
# mean NEES of N independent runs of a 1-dof quantity: N·mean ~ χ²(N); for N = 200 the two-sided 99 % band
CHI2_200_LOW, CHI2_200_HIGH = 151.5, 255.3


def kf_config(**changes: float) -> PelvisFilterConfig:
    return dataclasses.replace(PelvisFilterConfig.from_robot(ROBOT), **changes)


def simulate_vertical(kf: PelvisFilter, rng: np.random.Generator, *, steps: int, dt: float,
                      jerk_density: float,
                      accel_sigma: float, height_sigma: float, tof_every: int) -> list[float]:
    """Truth from the filter's own model (white jerk), noisy accel and height: the normalised error of the
    height at the end of each ToF period."""
    p, v, a = kf.position[2], 0.0, 0.0
    nees = []
    for i in range(steps):
        jerk = rng.standard_normal() * jerk_density / math.sqrt(dt)
        p, v, a = (p + v * dt + 0.5 * a * dt * dt + jerk * dt ** 3 / 6, v + a * dt + 0.5 * jerk * dt * dt,
                   a + jerk * dt)
        kf.predict(dt)
        kf.update_accel(np.array([0.0, 0.0, a + rng.standard_normal() * accel_sigma]))
        if i % tof_every == 0:
            kf.update_height(p + rng.standard_normal() * height_sigma, height_sigma)
        if i > steps // 2 and i % 50 == 0:
            err = kf.position[2] - p
            nees.append(err * err / kf.position_covariance()[2, 2])
    return nees


def test_the_pelvis_filter_is_consistent_nees_within_chi2_bounds() -> None:
    """Data from the filter's own model with its own noise: the height's NEES averages to 1 within the χ²
    band of the number of independent runs."""
    rng = np.random.default_rng(3)
    cfg = kf_config(accel_noise_m_per_s2=0.05, tof_nis_gate=1e9)
    finals = []
    for _ in range(200):
        kf = PelvisFilter(cfg)
        nees = simulate_vertical(kf, rng, steps=300, dt=0.01,
                                 jerk_density=cfg.jerk_noise_m_per_s3_per_sqrt_hz,
                                 accel_sigma=0.05, height_sigma=0.02, tof_every=3)
        finals.append(nees[-1])
    total = float(np.sum(finals))
    assert CHI2_200_LOW < total < CHI2_200_HIGH, total / len(finals)


def test_an_overconfident_filter_fails_the_nees_test() -> None:
    """The check can fail: a filter told the ToF is 10× better than it is is inconsistent."""
    rng = np.random.default_rng(4)
    cfg = kf_config(accel_noise_m_per_s2=0.05, tof_nis_gate=1e9)
    finals = []
    for _ in range(200):
        kf = PelvisFilter(cfg)
        p = kf.position[2]
        for i in range(300):
            kf.predict(0.01)
            kf.update_accel(np.array([0.0, 0.0, rng.standard_normal() * 0.05]))
            if i % 3 == 0:
                kf.update_height(p + rng.standard_normal() * 0.02, 0.002)   # claims 2 mm, is 20 mm
        finals.append((kf.position[2] - p) ** 2 / kf.position_covariance()[2, 2])
    assert float(np.sum(finals)) > CHI2_200_HIGH


@pytest.mark.parametrize("rpy_deg", [(0, 0, 0), (0, -15, 0), (8, -20, 30), (-12, 10, -90)])
@pytest.mark.parametrize("sensor", [0, 1])
def test_tilt_compensation_is_exact_for_a_known_tilt(rpy_deg: tuple[float, ...], sensor: int) -> None:
    """A beam from a tilted pelvis at a known height: the range along it, back to the height, exactly."""
    s = ROBOT.sensors
    mount = np.array([s.tof_left_position_m, s.tof_right_position_m][sensor])
    axis = np.array([s.tof_left_axis, s.tof_right_axis][sensor], dtype=float)
    axis /= np.linalg.norm(axis)
    rot = rotation_from_rpy(*(math.radians(a) for a in rpy_deg))
    height = 0.6731
    origin_z = height + rot[2] @ mount
    beam_z = rot[2] @ axis
    range_m = -origin_z / beam_z
    assert tof_height(range_m, rot, mount, axis) == pytest.approx(height, abs=1e-12)
    # and through the estimator's own rotation of the same quaternion
    assert np.allclose(quat_to_matrix(*quat_from_rpy(*(math.radians(a) for a in rpy_deg))), rot, atol=1e-12)


def orientation(**estimator_keys: float) -> ComplementaryFilter:
    """A complementary filter from the robot file, with ``estimator.KEY`` overrides."""
    robot = ROBOT.with_overrides({f"estimator.{k}": v for k, v in estimator_keys.items()})
    return ComplementaryFilter(OrientationConfig.from_robot(robot))


def test_gyro_bias_converges_at_rest_and_the_pitch_does_not_drift() -> None:
    rng = np.random.default_rng(5)
    bias = np.array([0.012, -0.017, 0.009])  # within the ±1 dps turn-on range
    sigma = ROBOT.sensors.imu_gyro_noise_rad_per_s
    f = orientation()
    dt = 1 / 104
    for _ in range(int(10 / dt)):
        f.update(tuple(bias + rng.standard_normal(3) * sigma), (0.0, 0.0, G), dt)
    assert np.allclose(f.bias, bias, atol=0.001)
    assert f.bias_learnt_s > 9.0
    # yaw, which only the gyro sees, stops drifting once the bias is known
    yaw0 = euler_zyx(*f.q)[2]
    for _ in range(int(10 / dt)):
        f.update(tuple(bias + rng.standard_normal(3) * sigma), (0.0, 0.0, G), dt)
    assert abs(euler_zyx(*f.q)[2] - yaw0) < 0.01       # without the bias: 0.09 rad in 10 s


def test_no_bias_is_learnt_while_moving() -> None:
    """The rest detector's threshold is a working knob: a turning robot does not count as at rest."""
    f = orientation()
    for _ in range(1000):
        f.update((0.0, 0.0, 0.3), (0.0, 0.0, G), 0.01)
    assert f.bias_learnt_s == 0.0 and f.bias == [0.0, 0.0, 0.0]
    g = orientation(gyro_bias_rest_rate_dps=30.0)
    for _ in range(1000):
        g.update((0.0, 0.0, 0.3), (0.0, 0.0, G), 0.01)
    assert g.bias_learnt_s > 0.0


@pytest.mark.parametrize("tau", [0.5, 2.0])
def test_the_accelerometer_pulls_a_tilt_error_in_with_the_time_constant(tau: float) -> None:
    f = orientation(orientation_time_constant_s=tau)
    f.initialise((0.0, 0.0, G))
    pitch = math.radians(-15)
    accel = tuple((rotation_from_rpy(0, pitch, 0).T @ np.array([0.0, 0.0, G])).tolist())  # gravity, pitched
    dt = 0.001
    for _ in range(round(tau / dt)):
        f.update((0.0, 0.0, 0.0), accel, dt)
    left = euler_zyx(*f.q)[1] - pitch
    assert left / -pitch == pytest.approx(math.exp(-1), abs=0.03)   # one time constant: e⁻¹ of the error left
    for _ in range(round(5 * tau / dt)):
        f.update((0.0, 0.0, 0.0), accel, dt)
    assert euler_zyx(*f.q)[1] == pytest.approx(pitch, abs=1e-3)


def test_a_foot_strike_does_not_tilt_the_estimate() -> None:
    f = orientation()
    f.initialise((0.0, 0.0, G))
    for _ in range(20):
        f.update((0.0, 0.0, 0.0), (15.0, 0.0, 3 * G), 0.01)   # 3 g, mostly sideways: beyond the tolerance
    assert abs(euler_zyx(*f.q)[1]) < 1e-9 and not f.accel_used


def standing_estimator() -> tuple[OnboardEstimator, float]:
    """An estimator that has stood still 2 s on ideal sensors (level pelvis, straight legs)."""
    est = OnboardEstimator.from_robot(ROBOT)
    height = ROBOT.standing_height_m
    mount_z = ROBOT.sensors.tof_left_position_m[2]
    t = 0
    for i in range(200):
        t = i * 10_000_000
        est.imu(t, (0.0, 0.0, G), (0.0, 0.0, 0.0))
        est.encoders(t, (0.0, 0.0, 0.0, 0.0), (True,) * 4)
        if i % 3 == 0:
            for sensor in (0, 1):
                est.tof(t, sensor, 11, height + mount_z)
        est.correct_legs(t)
    return est, height


def test_a_stale_tof_sample_is_dropped_and_a_silent_tof_is_reported() -> None:
    est, height = standing_estimator()
    t = est.t_ns
    assert not any(est.health(t).values())
    period = est.inputs["tof_left"].period_ns
    used = est.pelvis.tof_used
    # a reading from long ago arrives now: it must not move the present estimate
    assert not est.tof(t - 10 * period, 0, 11, 0.2)
    assert est.pelvis.tof_used == used and est.inputs["tof_left"].dropped == 1
    # a reading inside the stale window is used
    assert est.tof(t - period, 0, 11, height + ROBOT.sensors.tof_left_position_m[2])
    # no ToF for longer than stale_after_periods: reported stale, the pelvis still valid on leg odometry
    later = t + round(ROBOT.estimator.stale_after_periods * period) + 20_000_000
    for i in range(1, 20):
        est.imu(t + i * 10_000_000, (0.0, 0.0, G), (0.0, 0.0, 0.0))
        est.encoders(t + i * 10_000_000, (0.0, 0.0, 0.0, 0.0), (True,) * 4)
    from ballu_rt.eval.on_estimate import state_dtype

    rec = np.zeros((), state_dtype())
    est.write(rec, later)
    assert est.health(later)["tof_left"] and est.health(later)["tof_right"]
    assert bool(rec["pelvis_valid"]) and rec["pelvis_pos_m"][2] == pytest.approx(height, abs=0.005)
    # without the encoders too, nothing measures the height: the pelvis group is invalid
    est.write(rec, later + 10 * est.inputs["joint_enc"].period_ns * int(ROBOT.estimator.stale_after_periods))
    assert not bool(rec["pelvis_valid"]) and not bool(rec["feet_valid"])
    assert not bool(rec["orientation_valid"])


def test_an_outlier_is_gated_and_the_gate_is_a_knob() -> None:
    est, height = standing_estimator()
    z = est.pelvis.position[2]
    mount_z = ROBOT.sensors.tof_left_position_m[2]
    off_edge = height + mount_z + 0.15   # the beam past the floor's edge hits something 15 cm lower
    assert not est.tof(est.t_ns, 0, 11, off_edge)
    assert est.pelvis.position[2] == z and est.pelvis.tof_rejected == 1
    assert est.pelvis.last_nis > ROBOT.estimator.tof_nis_gate
    assert not est.tof(est.t_ns, 1, 4, 8.19)          # an invalid status: dropped before the gate
    assert est.pelvis.tof_rejected == 1 and est.inputs["tof_right"].dropped == 1
    wide = OnboardEstimator.from_robot(ROBOT.with_overrides({"estimator.tof_nis_gate": 1e6}))
    wide.pelvis.kf.x[:] = est.pelvis.kf.x
    wide.pelvis.kf.P[:] = est.pelvis.kf.P
    wide.attitude.initialise((0.0, 0.0, G))
    wide.t_ns = est.t_ns
    assert wide.tof(est.t_ns, 0, 11, off_edge)       # a gate this wide lets it in
    assert wide.pelvis.position[2] > z + 0.001 and wide.pelvis.tof_rejected == 0


def test_jittered_sample_periods_keep_the_filter_time_exact() -> None:
    """The predict step's F and Q are cached per 0.1 ms; the remainder is carried over, so a coasting pelvis
    ends where the sum of the true periods puts it, not where the rounded ones would."""
    kf = PelvisFilter(PelvisFilterConfig.from_robot(ROBOT))
    kf.kf.x[1, 0] = 1.0   # 1 m/s forward, no acceleration
    rng = np.random.default_rng(2)
    dts = 1 / 104 + rng.uniform(-4e-4, 4e-4, 2000) + 3.3e-5   # off the 0.1 ms grid on purpose
    for dt in dts:
        kf.predict(float(dt))
    assert kf.position[0] == pytest.approx(float(np.sum(dts)), abs=1e-4)
    assert len(kf._cache) <= 12
