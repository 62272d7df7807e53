"""The force one standing leg puts on the pelvis (dissertation Appendix B, equations (2.3), (2.4)).

A leg with its foot on the ground at O, hip H, knee K, quasi-static, a free hip (T_hip = 0) and a knee torque
τ_k (the spring; positive straightens the knee). Its push on the pelvis splits into a part linear in τ_k and a
gravity part of the leg's own point masses:

    F_p,r = A_r(γ) τ_k + f_hip,r(γ, ψ, m)        (along r̂: from the foot to the hip)
    F_p,t = A_t(γ) τ_k + f_hip,t(γ, ψ, m)        (along t̂: r̂ turned +90°, i.e. backwards for an upright leg)
    F_p,z = F_p,r sin ψ + F_p,t cos ψ             (vertical)

with γ = q_k the knee bend and ψ the angle of OH above the forward ground (π/2 = hip straight above the foot;
< π/2 = hip ahead of the foot). The central result (B.4): A_t ≡ 0 — the spring pushes the pelvis only along
the foot–hip line. Moment balance of the whole leg about O shows why: the knee torque is internal, so the
tangential hip force must balance gravity alone.

Signs: the dissertation measures F_hip on the leg and its radial axis from the hip to the foot; here forces
are ON THE PELVIS and r̂ points from the foot to the hip, so positive F_p,r pushes the pelvis up and away.
The gains and gravity terms are computed from the moment balances (B.4) and (B.7) (solved exactly for the hip
force); ``radial_gain_closed_form`` / ``tangential_gain_closed_form`` are the printed (B.16), (B.20).
Geometry: the knee bends human-like, so K lies ahead of the line OH (``leg_kinematics`` conventions).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ballu_rt.robot import Robot

ArrayLike = float | np.ndarray


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z-component of a × b for 2D (x forward, z up) vectors: the counter-clockwise moment."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


@dataclass(frozen=True)
class LegMasses:
    """Point masses (kg) and their distances (m) along the leg, Table B.1's symbols in words.

    ``hip_kg`` is m_h: what sits on the hip joint and moves with the leg (Table 2.1's m_hp when the pelvis is
    counted separately, as in (2.1)/(2.2); Table B.1 also lumps the pelvis in, which gives Rao's model).
    """

    hip_kg: float
    femur_kg: float
    knee_upper_kg: float
    knee_lower_kg: float
    tibia_kg: float
    foot_kg: float
    femur_length_m: float
    tibia_length_m: float
    femur_com_from_knee_m: float
    tibia_com_from_knee_m: float
    foot_com_from_knee_m: float

    @classmethod
    def from_robot(cls, robot: Robot) -> LegMasses:
        return cls(hip_kg=robot.hips.mass_kg, femur_kg=robot.femurs.mass_kg,
                   knee_upper_kg=robot.knees.upper_mass_kg, knee_lower_kg=robot.knees.lower_mass_kg,
                   tibia_kg=robot.tibias.mass_kg, foot_kg=robot.feet.mass_kg,
                   femur_length_m=robot.femurs.length_m, tibia_length_m=robot.tibias.length_m,
                   femur_com_from_knee_m=robot.femurs.com_from_knee_m,
                   tibia_com_from_knee_m=robot.tibias.com_from_knee_m,
                   foot_com_from_knee_m=robot.feet.com_from_knee_m)

    @property
    def total_kg(self) -> float:
        """M of Appendix B."""
        return (self.hip_kg + self.femur_kg + self.knee_upper_kg + self.knee_lower_kg + self.tibia_kg
                + self.foot_kg)


@dataclass(frozen=True)
class LegGeometry:
    """The triangle O–K–H of Fig. B.1 for a knee bend γ and a leg angle ψ (all arrays broadcast together)."""

    alpha: np.ndarray   # angle at O between the tibia OK and OH
    beta: np.ndarray    # angle at H between the femur HK and HO
    gamma: np.ndarray   # the knee bend q_k = α + β
    psi: np.ndarray
    hip_foot_distance_m: np.ndarray
    radial: np.ndarray      # r̂, foot → hip, shape (..., 2) as (x, z)
    tangential: np.ndarray  # t̂ = r̂ turned +90°
    foot: np.ndarray        # O (the origin)
    knee: np.ndarray        # K
    hip: np.ndarray         # H


def leg_geometry(knee_angle: ArrayLike, psi: ArrayLike, femur_length_m: float, tibia_length_m: float
                 ) -> LegGeometry:
    """Angles of (B.1): γ = α + β and l_l / sin β = l_u / sin α, computed with atan2 (no branch ambiguity)."""
    gamma, psi = np.broadcast_arrays(np.asarray(knee_angle, dtype=float), np.asarray(psi, dtype=float))
    lu, ll = femur_length_m, tibia_length_m
    alpha = np.arctan2(lu * np.sin(gamma), ll + lu * np.cos(gamma))
    beta = np.arctan2(ll * np.sin(gamma), lu + ll * np.cos(gamma))
    d = np.sqrt(lu**2 + ll**2 + 2.0 * lu * ll * np.cos(gamma))
    radial = np.stack([np.cos(psi), np.sin(psi)], axis=-1)
    tangential = np.stack([-np.sin(psi), np.cos(psi)], axis=-1)
    foot = np.zeros_like(radial)
    # Knee ahead of OH: OK is OH turned clockwise by α (towards +x for an upright leg).
    knee = ll * (np.cos(alpha)[..., None] * radial - np.sin(alpha)[..., None] * tangential)
    hip = d[..., None] * radial
    return LegGeometry(alpha=alpha, beta=beta, gamma=gamma, psi=psi, hip_foot_distance_m=d, radial=radial,
                       tangential=tangential, foot=foot, knee=knee, hip=hip)


def radial_gain_closed_form(knee_angle: ArrayLike, femur_length_m: float, tibia_length_m: float
                            ) -> np.ndarray:
    """(B.16): A_r = (cos α / l_u + cos(γ − α) / l_l) csc γ  [1/m] = 1 / (distance from K to the line OH)."""
    g = leg_geometry(knee_angle, np.pi / 2, femur_length_m, tibia_length_m)
    return (np.cos(g.alpha) / femur_length_m + np.cos(g.gamma - g.alpha) / tibia_length_m) / np.sin(g.gamma)


def tangential_gain_closed_form(knee_angle: ArrayLike, femur_length_m: float, tibia_length_m: float
                                ) -> np.ndarray:
    """(B.20): A_t = (sin α / l_u − sin β / l_l) csc γ, zero by the law of sines (B.1)."""
    g = leg_geometry(knee_angle, np.pi / 2, femur_length_m, tibia_length_m)
    return (np.sin(g.alpha) / femur_length_m - np.sin(g.beta) / tibia_length_m) / np.sin(g.gamma)


@dataclass(frozen=True)
class PelvisForce:
    """One leg's force on the pelvis, in N, with its decomposition; arrays broadcast over (γ, ψ)."""

    radial_n: np.ndarray        # F_p,r
    tangential_n: np.ndarray    # F_p,t
    vertical_n: np.ndarray      # F_p,z = F_p,r sin ψ + F_p,t cos ψ
    horizontal_n: np.ndarray    # F_p,x (forward)
    radial_gain_per_m: np.ndarray      # A_r
    tangential_gain_per_m: np.ndarray  # A_t (≡ 0)
    f_hip_r_n: np.ndarray       # gravity part along r̂
    f_hip_t_n: np.ndarray       # gravity part along t̂
    ground_force_n: np.ndarray  # the ground's force on the foot, (..., 2) as (x, z)
    geometry: LegGeometry


def _point_masses(g: LegGeometry, m: LegMasses) -> tuple[list, list]:
    """(mass, position) of the femur side and the tibia side, positions (..., 2)."""
    to_hip = (g.hip - g.knee) / m.femur_length_m
    to_foot = (g.foot - g.knee) / m.tibia_length_m
    femur = [(m.hip_kg, g.hip), (m.femur_kg, g.knee + m.femur_com_from_knee_m * to_hip),
             (m.knee_upper_kg, g.knee)]
    tibia = [(m.knee_lower_kg, g.knee), (m.tibia_kg, g.knee + m.tibia_com_from_knee_m * to_foot),
             (m.foot_kg, g.knee + m.foot_com_from_knee_m * to_foot)]
    return femur, tibia


def _hip_force_on_leg(g: LegGeometry, m: LegMasses, gravity: float, knee_torque: np.ndarray) -> np.ndarray:
    """Solve the two moment balances for the pelvis's force F on the leg at H, (..., 2).

    Whole leg about O (B.2–B.7 combined; the knee torque is internal):
        H × F + Σ_all p × m g = 0
    Femur about K (B.7), the spring turning the femur to straighten:
        (H − K) × F + Σ_femur (p − K) × m g − τ_k = 0
    (straightening decreases q_k = angle(femur) − angle(tibia), so the spring turns the femur clockwise).
    """
    weight = np.array([0.0, -gravity])
    femur, tibia = _point_masses(g, m)
    moment_o = sum(_cross(p, mass * weight) for mass, p in femur + tibia)
    moment_k = sum(_cross(p - g.knee, mass * weight) for mass, p in femur) - knee_torque
    a, b = g.hip, g.hip - g.knee
    # [a_x  -a_z] [F_z]   [-moment_o]      since a × F = a_x F_z − a_z F_x
    # [b_x  -b_z] [F_x] = [-moment_k]
    det = -a[..., 0] * b[..., 1] + a[..., 1] * b[..., 0]
    f_z = (-moment_o * -b[..., 1] + moment_k * -a[..., 1]) / det
    f_x = (a[..., 0] * -moment_k - b[..., 0] * -moment_o) / det
    return np.stack([f_x, f_z], axis=-1)


def pelvis_force(knee_angle: ArrayLike, psi: ArrayLike, knee_torque_nm: ArrayLike, masses: LegMasses,
                 gravity_m_per_s2: float) -> PelvisForce:
    """F_p of (2.3)/(2.4) for a standing leg: bend γ = ``knee_angle``, leg angle ψ, knee torque τ_k."""
    g = leg_geometry(knee_angle, psi, masses.femur_length_m, masses.tibia_length_m)
    tau = np.broadcast_to(np.asarray(knee_torque_nm, dtype=float), g.gamma.shape)
    on_pelvis = -_hip_force_on_leg(g, masses, gravity_m_per_s2, tau)
    gravity_only = -_hip_force_on_leg(g, masses, gravity_m_per_s2, np.zeros_like(tau))
    per_unit_torque = -_hip_force_on_leg(g, masses, gravity_m_per_s2, np.ones_like(tau)) - gravity_only
    project = lambda v, axis: np.sum(v * axis, axis=-1)  # noqa: E731
    weight = np.array([0.0, -gravity_m_per_s2]) * masses.total_kg
    return PelvisForce(
        radial_n=project(on_pelvis, g.radial), tangential_n=project(on_pelvis, g.tangential),
        vertical_n=on_pelvis[..., 1], horizontal_n=on_pelvis[..., 0],
        radial_gain_per_m=project(per_unit_torque, g.radial),
        tangential_gain_per_m=project(per_unit_torque, g.tangential),
        f_hip_r_n=project(gravity_only, g.radial), f_hip_t_n=project(gravity_only, g.tangential),
        ground_force_n=on_pelvis - weight,  # the leg: F_ground + F_from_pelvis + weight = 0
        geometry=g)


def pelvis_force_for_robot(robot: Robot, knee_angle: ArrayLike, psi: ArrayLike,
                           knee_torque_nm: ArrayLike | None = None) -> PelvisForce:
    """``pelvis_force`` with the robot's masses and, by default, its knee spring's torque κ(θ + θ0)."""
    tau = robot.knees.spring_torque_nm(np.asarray(knee_angle, dtype=float)) if knee_torque_nm is None \
        else knee_torque_nm
    return pelvis_force(knee_angle, psi, tau, LegMasses.from_robot(robot), robot.gravity_m_per_s2)
