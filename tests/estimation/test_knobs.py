"""Every key of the robot file's ``estimator`` section changes what the estimator does (a knob that does
nothing is a bug): one walk's sensor samples (simulated, with noise and bias) replayed through an estimator
with the key changed, against the same replay with the file's value."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ballu_rt.estimation.onboard import OnboardEstimator
from ballu_rt.robot import load_robot
from ballu_rt.robot.robot import Estimator

ROBOT = load_robot("ballu2")
G = ROBOT.gravity_m_per_s2


@pytest.fixture(scope="module")
def walk_samples() -> list[tuple]:
    """6 s of the pattern generator's walk: (t_ns, imu, encoders, tof or None) per control period."""
    from ballu_rt.control.policy import make_controller
    from ballu_rt.sim.sensors import SensorSuite
    from ballu_rt.sim.simulator import BalluSim

    sim = BalluSim(ROBOT, "2d")
    obs = sim.reset(seed=1)
    suite = SensorSuite.from_robot(ROBOT, sim.model, seed=1)
    ctrl = make_controller("pattern")
    out = []
    for i in range(600):
        t = round(sim.time_s * 1e9)
        imu, enc = suite.imu(sim.data), suite.encoders(sim.data)
        out.append((t, imu.accel_m_per_s2.copy(), imu.gyro_rad_per_s.copy(), enc.angle_rad.copy(),
                    enc.valid.copy(), suite.tof(sim.data) if i % 3 == 0 else None))
        obs = sim.step(ctrl(sim.time_s, obs))
    return out


def replay(samples: list[tuple], overrides: dict[str, float]) -> dict[str, np.ndarray]:
    from ballu_rt.eval.on_estimate import state_dtype

    est = OnboardEstimator.from_robot(ROBOT.with_overrides(overrides))
    rec = np.zeros((), state_dtype())
    rows: dict[str, list] = {"pitch": [], "vel_x": [], "pos_x": [], "contact": [], "rates": [], "bias": []}
    for t, acc, gyro, angle, valid, tof in samples:
        est.imu(t, acc, gyro)
        est.encoders(t, angle, valid)
        if tof is not None:
            for s in (0, 1):
                est.tof(t, s, int(tof.status[s]), float(tof.range_m[s]))
        est.write(rec, t)
        rows["pitch"].append(est.rotation[0, 2])
        rows["vel_x"].append(rec["pelvis_vel_m_per_s"][0])
        rows["pos_x"].append(rec["pelvis_pos_m"][0])
        rows["contact"].append(rec["foot_contact"].copy())
        rows["rates"].append(rec["hip_rate_rad_per_s"].copy())
        rows["bias"].append(list(est.attitude.bias))
    return {k: np.array(v) for k, v in rows.items()}


#: key → (a changed value, the output it must change)
WALKING = {
    "orientation_time_constant_s": (5.0, "pitch"),
    "accel_gravity_tolerance_m_per_s2": (0.05, "pitch"),
    "gyro_bias_walking_time_constant_s": (1.0, "bias"),
    "jerk_noise_m_per_s3_per_sqrt_hz": (300.0, "vel_x"),
    "accel_measurement_noise_m_per_s2": (3.0, "vel_x"),
    "odometry_noise_m": (0.1, "pos_x"),
    "contact_height_m": (0.003, "contact"),
    "contact_speed_m_per_s": (0.05, "contact"),
    "joint_rate_time_constant_s": (0.2, "rates"),
    "tof_nis_gate": (0.01, "pos_x"),
}
#: knobs that act at rest, on a standing robot, or on staleness: tested in test_filters.py / below
ELSEWHERE = {"gyro_bias_rest_rate_dps", "gyro_bias_rest_accel_m_per_s2", "gyro_bias_rest_s",
             "gyro_bias_time_constant_s", "stale_after_periods"}


def test_every_estimator_key_is_tested_here() -> None:
    keys = {f.name for f in dataclasses.fields(Estimator)}
    assert keys == set(WALKING) | ELSEWHERE


@pytest.fixture(scope="module")
def baseline(walk_samples) -> dict[str, np.ndarray]:
    return replay(walk_samples, {})


@pytest.mark.parametrize("key", sorted(WALKING))
def test_a_walking_knob_changes_the_estimate(walk_samples, baseline, key: str) -> None:
    value, output = WALKING[key]
    changed = replay(walk_samples, {f"estimator.{key}": value})
    assert not np.allclose(changed[output], baseline[output], atol=1e-6, equal_nan=True), key


def standing_bias(**keys: float) -> list[float]:
    """The gyro bias learnt in 2 s of standing with a biased, noisy gyro."""
    from ballu_rt.estimation.orientation import ComplementaryFilter, OrientationConfig

    f = ComplementaryFilter(OrientationConfig.from_robot(
        ROBOT.with_overrides({f"estimator.{k}": v for k, v in keys.items()})))
    rng = np.random.default_rng(0)
    for _ in range(208):
        f.update(tuple(np.array([0.01, -0.015, 0.005]) + rng.standard_normal(3) * 1e-3),
                 tuple(np.array([0.0, 0.0, G]) + rng.standard_normal(3) * 0.02), 1 / 104)
    return f.bias


@pytest.mark.parametrize("key, value", [("gyro_bias_rest_accel_m_per_s2", 0.001), ("gyro_bias_rest_s", 10.0),
                                        ("gyro_bias_time_constant_s", 5.0),
                                        ("gyro_bias_rest_rate_dps", 0.01)])
def test_a_rest_knob_changes_the_bias_learnt(key: str, value: float) -> None:
    assert not np.allclose(standing_bias(**{key: value}), standing_bias(), atol=1e-6)


def test_stale_after_periods_sets_when_an_input_is_stale() -> None:
    est = OnboardEstimator.from_robot(ROBOT)
    loose = OnboardEstimator.from_robot(ROBOT.with_overrides({"estimator.stale_after_periods": 50.0}))
    for e in (est, loose):
        e.imu(0, (0.0, 0.0, G), (0.0, 0.0, 0.0))
    gap = 20 * est.inputs["imu"].period_ns
    assert est.health(gap)["imu"] and not loose.health(gap)["imu"]
