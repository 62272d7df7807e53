"""Leg kinematics (A.2): positions, Jacobians equal finite differences, conventions the simulator shares."""

from __future__ import annotations

import numpy as np
import pytest

from ballu_rt.model.leg_kinematics import LegKinematics
from ballu_rt.robot import load_robot

RNG = np.random.default_rng(7)
Q_HIP = RNG.uniform(-1.2, 1.2, 40)
Q_KNEE = RNG.uniform(0.0, np.radians(100.0), 40)


@pytest.fixture
def legs() -> LegKinematics:
    return LegKinematics.from_robot(load_robot("ballu2"))


def test_straight_leg_hangs_below_the_hip(legs: LegKinematics) -> None:
    foot = legs.foot(0.0, 0.0, "left")
    assert np.allclose(foot, [0.0, 0.0815, -(0.370 + 0.385)])
    assert np.allclose(legs.foot(0.0, 0.0, "right"), [0.0, -0.0815, -0.755])
    assert np.allclose(legs.knee(0.0), [0.0, 0.0815, -0.370])


def test_signs_hip_swings_forward_knee_folds_foot_back(legs: LegKinematics) -> None:
    assert legs.knee(0.3)[0] > 0                      # hip angle > 0: knee forward
    assert legs.foot(0.0, 0.5)[0] < 0                 # knee bend > 0: foot backwards
    assert legs.foot(0.0, 0.5)[2] > legs.foot(0.0, 0.0)[2]  # and up: bending shortens the leg


def test_segment_lengths_are_preserved(legs: LegKinematics) -> None:
    knee, foot = legs.knee(Q_HIP), legs.foot(Q_HIP, Q_KNEE)
    assert np.allclose(np.linalg.norm(knee - legs.hip("left", Q_HIP.shape), axis=-1), 0.370)
    assert np.allclose(np.linalg.norm(foot - knee, axis=-1), 0.385)
    assert np.allclose(legs.point_on_tibia(Q_HIP, Q_KNEE, 0.385), foot)
    assert np.allclose(legs.point_on_femur(Q_HIP, 0.370), legs.hip("left", Q_HIP.shape))


@pytest.mark.parametrize("side", ["left", "right"])
def test_jacobians_equal_finite_differences(legs: LegKinematics, side: str) -> None:
    h = 1e-6
    jf = legs.foot_jacobian(Q_HIP, Q_KNEE)
    jk = legs.knee_jacobian(Q_HIP)
    d_foot_h = (legs.foot(Q_HIP + h, Q_KNEE, side) - legs.foot(Q_HIP - h, Q_KNEE, side)) / (2 * h)
    d_foot_k = (legs.foot(Q_HIP, Q_KNEE + h, side) - legs.foot(Q_HIP, Q_KNEE - h, side)) / (2 * h)
    d_knee_h = (legs.knee(Q_HIP + h, side) - legs.knee(Q_HIP - h, side)) / (2 * h)
    assert np.allclose(jf[..., 0], d_foot_h, atol=1e-8)
    assert np.allclose(jf[..., 1], d_foot_k, atol=1e-8)
    assert np.allclose(jk[..., 0], d_knee_h, atol=1e-8)
    assert np.all(jk[..., 1] == 0)
    assert jf.shape == (40, 3, 2)


def test_foot_velocity_is_the_time_derivative(legs: LegKinematics) -> None:
    t, h = np.linspace(0, 2, 11), 1e-6
    qh = lambda tt: 0.4 * np.sin(2 * tt)  # noqa: E731
    qk = lambda tt: 0.8 + 0.5 * np.cos(3 * tt)  # noqa: E731
    numeric = (legs.foot(qh(t + h), qk(t + h)) - legs.foot(qh(t - h), qk(t - h))) / (2 * h)
    v = legs.foot_velocity(qh(t), qk(t), 0.8 * np.cos(2 * t), -1.5 * np.sin(3 * t))
    assert np.allclose(v, numeric, atol=1e-7)


def test_foot_below_hip_pose(legs: LegKinematics) -> None:
    q_k = np.radians(np.linspace(0, 100, 11))
    foot = legs.foot(legs.hip_angle_for_foot_below_hip(q_k), q_k)
    assert np.allclose(foot[..., 0], 0.0, atol=1e-12)
