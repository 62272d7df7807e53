"""Appendix B: the spring pushes the pelvis only along the foot–hip line (A_t = 0), and the computed hip force
keeps every part of the leg in equilibrium."""

from __future__ import annotations

import numpy as np
import pytest

from ballu_rt.model.leg_kinematics import LegKinematics
from ballu_rt.model.pelvis_forces import (
    LegMasses,
    pelvis_force,
    pelvis_force_for_robot,
    radial_gain_closed_form,
    tangential_gain_closed_form,
)
from ballu_rt.robot import load_robot

KNEE = np.radians(np.linspace(1.0, 179.0, 179))


@pytest.fixture(params=["ballu2", "ballu3"])
def masses(request: pytest.FixtureRequest) -> LegMasses:
    return LegMasses.from_robot(load_robot(request.param))


def test_tangential_gain_is_zero_for_every_knee_angle(masses: LegMasses) -> None:
    lu, ll = masses.femur_length_m, masses.tibia_length_m
    assert np.max(np.abs(tangential_gain_closed_form(KNEE, lu, ll))) < 1e-12
    for psi in np.radians([60.0, 90.0, 115.0]):
        force = pelvis_force(KNEE, psi, 0.01, masses, 9.81)
        assert np.max(np.abs(force.tangential_gain_per_m)) < 1e-9
        assert np.allclose(force.radial_gain_per_m, radial_gain_closed_form(KNEE, lu, ll), rtol=1e-9)


def test_radial_gain_is_positive_and_one_over_the_knee_offset(masses: LegMasses) -> None:
    gain = radial_gain_closed_form(KNEE, masses.femur_length_m, masses.tibia_length_m)
    assert np.all(gain > 0)
    g = pelvis_force(KNEE, np.pi / 2, 0.0, masses, 9.81).geometry
    offset = np.abs(g.knee[..., 0] * g.radial[..., 1] - g.knee[..., 1] * g.radial[..., 0])
    assert np.allclose(gain, 1.0 / offset)


def test_leg_triangle_obeys_the_law_of_sines(masses: LegMasses) -> None:
    g = pelvis_force(KNEE, np.pi / 2, 0.0, masses, 9.81).geometry
    assert np.allclose(g.alpha + g.beta, g.gamma)
    assert np.allclose(masses.tibia_length_m / np.sin(g.beta), masses.femur_length_m / np.sin(g.alpha))
    assert np.allclose(np.linalg.norm(g.hip - g.knee, axis=-1), masses.femur_length_m)
    assert np.allclose(np.linalg.norm(g.knee - g.foot, axis=-1), masses.tibia_length_m)


def _moment(points_and_forces: list[tuple[np.ndarray, np.ndarray]], about: np.ndarray) -> np.ndarray:
    return sum((p - about)[..., 0] * f[..., 1] - (p - about)[..., 1] * f[..., 0]
               for p, f in points_and_forces)


@pytest.mark.parametrize("psi_deg", [70.0, 90.0, 105.0])
def test_every_segment_is_in_equilibrium(masses: LegMasses, psi_deg: float) -> None:
    """Check (B.2)–(B.7) with the solved forces: the tibia's moment balance was not used to solve them."""
    gravity, tau = 9.81, 0.012 + 0.004 * KNEE
    f = pelvis_force(KNEE, np.radians(psi_deg), tau, masses, gravity)
    g = f.geometry
    weight = lambda m: np.broadcast_to(np.array([0.0, -m * gravity]), g.knee.shape)  # noqa: E731
    to_hip, to_foot = (g.hip - g.knee) / masses.femur_length_m, (g.foot - g.knee) / masses.tibia_length_m
    femur_parts = [(g.hip, weight(masses.hip_kg)),
                   (g.knee + masses.femur_com_from_knee_m * to_hip, weight(masses.femur_kg)),
                   (g.knee, weight(masses.knee_upper_kg))]
    tibia_parts = [(g.knee, weight(masses.knee_lower_kg)),
                   (g.knee + masses.tibia_com_from_knee_m * to_foot, weight(masses.tibia_kg)),
                   (g.knee + masses.foot_com_from_knee_m * to_foot, weight(masses.foot_kg))]
    on_leg_at_hip = -np.stack([f.horizontal_n, f.vertical_n], axis=-1)
    # Tibia about K: ground force at O, its weights, the spring turning it counter-clockwise (straightening).
    tibia_moment = _moment([(g.foot, f.ground_force_n), *tibia_parts], g.knee) + tau
    femur_moment = _moment([(g.hip, on_leg_at_hip), *femur_parts], g.knee) - tau
    total_force = on_leg_at_hip + f.ground_force_n + sum(w for _, w in femur_parts + tibia_parts)
    assert np.max(np.abs(tibia_moment)) < 1e-12
    assert np.max(np.abs(femur_moment)) < 1e-12
    assert np.max(np.abs(total_force)) < 1e-12


def test_decomposition_is_exact_and_vertical_is_the_projection(masses: LegMasses) -> None:
    psi = np.radians(80.0)
    f = pelvis_force(KNEE, psi, 0.02, masses, 9.81)
    assert np.allclose(f.radial_n, f.radial_gain_per_m * 0.02 + f.f_hip_r_n)
    assert np.allclose(f.tangential_n, f.f_hip_t_n)
    assert np.allclose(f.vertical_n, f.radial_n * np.sin(psi) + f.tangential_n * np.cos(psi))


def test_massless_leg_transmits_only_the_spring_along_the_line() -> None:
    massless = LegMasses(0, 0, 0, 0, 0, 0, 0.37, 0.385, 0.185, 0.1925, 0.37)
    f = pelvis_force(KNEE, np.radians(75.0), 0.01, massless, 9.81)
    assert np.allclose(f.f_hip_r_n, 0) and np.allclose(f.f_hip_t_n, 0)
    assert np.allclose(f.ground_force_n, np.stack([f.horizontal_n, f.vertical_n], axis=-1))


def test_spring_pushes_the_pelvis_up_and_pose_matches_leg_kinematics() -> None:
    robot = load_robot("ballu2")
    f = pelvis_force_for_robot(robot, KNEE, np.pi / 2)
    assert np.all(f.radial_gain_per_m * robot.knees.spring_torque_nm(KNEE) > 0)
    # The Appendix B triangle is the A.2 leg with its foot below the hip, the knee ahead of the line.
    legs = LegKinematics.from_robot(robot)
    q_h = legs.hip_angle_for_foot_below_hip(KNEE)
    knee_from_foot = legs.knee(q_h) - legs.foot(q_h, KNEE)
    assert np.allclose(knee_from_foot[..., [0, 2]], f.geometry.knee, atol=1e-12)
