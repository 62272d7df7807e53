"""The knee-spring design inequalities (dissertation (2.1), (2.2), (2.5)) → the admissible range of κ.

With one standing leg's vertical push on the pelvis F = a·τ_k + b (``pelvis_forces``: a = A_r sin ψ,
b = f_hip,r sin ψ + f_hip,t cos ψ, and A_t = 0):

    (2.1) double support, the pelvis rises:  2F − m_p g + F_b > 0
          ⇔ τ_k > τ_ds = (m_p g − F_b − 2b) / 2a
    (2.2) single support, the pelvis sinks:  F − (m_p + m_leg) g + F_b < 0
          ⇔ τ_k < τ_ss = ((m_p + m_leg) g − F_b − b) / a
    (2.5) τ_k = κ(θ + θ0),  τ_ds < τ_k < τ_ss,  τ_k > 0

m_p includes the calibration counterweight (it sits on the pelvis), F_b is the net buoyancy, m_leg the swing
leg. The check runs over every knee angle the leg stands on while walking — from the relaxed-tendon angle
(the straightest the tendon lets the knee be) to the knee's upper limit — and over the leg inclinations of
``spring_design.leg_inclination_range_deg``. κ is admissible when (2.5) holds at every one of those poses:

    κ_min = max(0, max τ_ds / (θ + θ0)),   κ_max = min τ_ss / (θ + θ0).

Near a straight knee A_r → ∞ (a straight leg is a column), so τ_ss → 0 there: including straight knees would
admit no spring at all, which is why the range starts where the tendon holds the knee.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ballu_rt.model.pelvis_forces import LegMasses, pelvis_force
from ballu_rt.robot.units import N_PER_GF, deg_to_rad, nmm_per_deg_to_nm_per_rad

if TYPE_CHECKING:
    from ballu_rt.robot import Robot


@dataclass(frozen=True)
class SpringDesignResult:
    """The admissible κ interval for one preload θ0, and where the robot's own κ stands."""

    robot: str
    preload_rad: float
    knee_range_rad: tuple[float, float]
    leg_inclination_range_rad: tuple[float, float]
    kappa_min_nm_per_rad: float
    kappa_max_nm_per_rad: float
    kappa_nm_per_rad: float
    binding_ds: tuple[float, float]   # (θ, inclination) where the lower bound comes from ((2.1) or τ > 0)
    binding_ss: tuple[float, float]   # (θ, inclination) where the upper bound (2.2) comes from
    margin_ds_gf: float   # min over poses of 2F − m_p g + F_b with the robot's κ (> 0: (2.1) holds)
    margin_ss_gf: float   # min over poses of (m_p + m_leg) g − F_b − F with the robot's κ (> 0: (2.2) holds)

    @property
    def feasible(self) -> bool:
        return self.kappa_min_nm_per_rad < self.kappa_max_nm_per_rad

    @property
    def admits_robot_spring(self) -> bool:
        return self.kappa_min_nm_per_rad < self.kappa_nm_per_rad < self.kappa_max_nm_per_rad

    def describe(self) -> str:
        to_cat = nmm_per_deg_to_nm_per_rad(1.0)
        lo, hi = self.kappa_min_nm_per_rad, self.kappa_max_nm_per_rad
        verdict = "INSIDE" if self.admits_robot_spring else "OUTSIDE"
        interval = (f"{lo / to_cat:.4f} < κ < {hi / to_cat:.4f} N·mm/deg  ({lo:.3e} … {hi:.3e} N·m/rad)"
                    if self.feasible else
                    f"empty (κ_min {lo / to_cat:.4f} ≥ κ_max {hi / to_cat:.4f} N·mm/deg)")
        deg = np.degrees
        return "\n".join([
            f"{self.robot}: preload θ0 = {deg(self.preload_rad):.1f}°, knee "
            f"{deg(self.knee_range_rad[0]):.2f}°…{deg(self.knee_range_rad[1]):.1f}°, leg inclination "
            f"{deg(self.leg_inclination_range_rad[0]):+.0f}°…{deg(self.leg_inclination_range_rad[1]):+.0f}°",
            f"  admissible κ: {interval}",
            f"  robot's κ = {self.kappa_nm_per_rad / to_cat:.4f} N·mm/deg: {verdict}"
            f"  ((2.1) margin {self.margin_ds_gf:+.2f} gf, (2.2) margin {self.margin_ss_gf:+.2f} gf)",
            f"  bounds set at θ = {deg(self.binding_ds[0]):.1f}° / incl. {deg(self.binding_ds[1]):+.0f}°"
            f" (lower), θ = {deg(self.binding_ss[0]):.1f}° / incl. {deg(self.binding_ss[1]):+.0f}° (upper)",
        ])


def spring_torque_bounds(robot: Robot, knee_angle: np.ndarray, inclination: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(τ_ds, τ_ss, a, b) of (2.1)/(2.2) at the given knee angles and leg inclinations (from vertical, > 0:
    hip ahead of the foot); the leg's vertical push on the pelvis is F = a·τ_k + b."""
    psi = np.pi / 2 - np.asarray(inclination, dtype=float)
    g = robot.gravity_m_per_s2
    masses = LegMasses.from_robot(robot)
    unit = pelvis_force(knee_angle, psi, 1.0, masses, g)
    gravity = pelvis_force(knee_angle, psi, 0.0, masses, g)
    a = unit.vertical_n - gravity.vertical_n   # = A_r sin ψ + A_t cos ψ
    b = gravity.vertical_n
    m_p = robot.pelvis_mass_with_counterweight_kg
    f_b = robot.net_buoyancy_n
    tau_ds = (m_p * g - f_b - 2.0 * b) / (2.0 * a)
    tau_ss = ((m_p + robot.leg_mass_kg) * g - f_b - b) / a
    return tau_ds, tau_ss, a, b


def plot_spring_design(robot: Robot, out: str, preloads_deg: tuple[float, ...] = (45.0, 135.0)) -> str:
    """A PNG: the admissible knee-torque band of (2.5) over the knee range, and κ(θ + θ0) for some θ0."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    theta = np.linspace(np.radians(5.0), robot.knees.range_rad[1], 300)
    incl = np.array(robot.spring_design.leg_inclination_range_rad)
    bounds = [spring_torque_bounds(robot, theta[:, None], incl[None, :])[i] for i in (0, 1)]
    lower, upper = np.max(bounds[0], axis=1), np.min(bounds[1], axis=1)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    deg = np.degrees(theta)
    ax.fill_between(deg, np.maximum(lower, 0.0) * 1e3, upper * 1e3, where=upper > np.maximum(lower, 0),
                    alpha=0.25, label="admissible τ_k: (2.1), (2.2), τ_k > 0")
    ax.plot(deg, upper * 1e3, "g-", lw=1, label="τ_ss: single support sinks below")
    ax.plot(deg, lower * 1e3, "b-", lw=1, label="τ_ds: double support rises above")
    for p in sorted({*preloads_deg, robot.knees.spring_preload_at_straight_knee_deg}):
        tau = robot.knees.spring_stiffness_nm_per_rad * (theta + np.radians(p))
        kappa = robot.knees.spring_stiffness_nmm_per_deg
        ax.plot(deg, tau * 1e3, "--", label=f"κ = {kappa} N·mm/deg, θ0 = {p:g}°")
    ax.axvspan(0, robot.tendons.knee_angle_at_relaxed_servo_deg, color="0.85",
               label="straighter than the relaxed tendon allows")
    ax.set_ylim(-5, 40)
    ax.set_xlabel("knee bend θ [deg]")
    ax.set_ylabel("knee torque [mN·m]")
    low, high = robot.spring_design.leg_inclination_range_deg
    incl_text = f"{low:+g}…{high:+g}°"
    ax.set_title(f"{robot.name}: knee-spring design, leg inclination {incl_text}")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def admissible_kappa(robot: Robot, preload_rad: float | None = None, knee_samples: int = 181,
                     inclination_samples: int = 21) -> SpringDesignResult:
    """Solve (2.5) for κ over the robot's walking poses; ``preload_rad`` defaults to the robot file's θ0."""
    theta0 = robot.knees.spring_preload_rad if preload_rad is None else preload_rad
    knee_lo, knee_hi = robot.tendons.knee_angle_at_relaxed_servo_rad, robot.knees.range_rad[1]
    incl_lo, incl_hi = robot.spring_design.leg_inclination_range_rad
    theta, incl = np.meshgrid(np.linspace(knee_lo, knee_hi, knee_samples),
                              np.linspace(incl_lo, incl_hi, inclination_samples), indexing="ij")
    tau_ds, tau_ss, a, b = spring_torque_bounds(robot, theta, incl)
    g = robot.gravity_m_per_s2
    m_p = robot.pelvis_mass_with_counterweight_kg
    f_b = robot.net_buoyancy_n
    deflection = theta + theta0
    if np.any(deflection <= 0):
        raise ValueError("θ + θ0 must be > 0 over the knee range: the spring would not straighten the knee")
    lower, upper = tau_ds / deflection, tau_ss / deflection
    i_lo = np.unravel_index(np.argmax(lower), lower.shape)
    i_hi = np.unravel_index(np.argmin(upper), upper.shape)
    kappa = robot.knees.spring_stiffness_nm_per_rad
    force = a * kappa * deflection + b
    return SpringDesignResult(
        robot=robot.name, preload_rad=float(theta0), knee_range_rad=(knee_lo, knee_hi),
        leg_inclination_range_rad=(incl_lo, incl_hi),
        kappa_min_nm_per_rad=max(0.0, float(lower[i_lo])), kappa_max_nm_per_rad=float(upper[i_hi]),
        kappa_nm_per_rad=kappa,
        binding_ds=(float(theta[i_lo]), float(incl[i_lo])),
        binding_ss=(float(theta[i_hi]), float(incl[i_hi])),
        margin_ds_gf=float(np.min(2.0 * force - m_p * g + f_b)) / N_PER_GF,
        margin_ss_gf=float(np.min((m_p + robot.leg_mass_kg) * g - f_b - force)) / N_PER_GF)


def admissible_preload_deg(robot: Robot, preloads_deg: np.ndarray | None = None
                           ) -> tuple[float, float] | None:
    """The range of θ0 (deg, scanned on a 0.5° grid from 0 to 180°) for which the robot's κ is admissible."""
    grid = np.arange(0.0, 180.0 + 1e-9, 0.5) if preloads_deg is None else np.asarray(preloads_deg)
    ok = [p for p in grid if admissible_kappa(robot, deg_to_rad(float(p)), 61, 7).admits_robot_spring]
    return (float(min(ok)), float(max(ok))) if ok else None
