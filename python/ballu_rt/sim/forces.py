"""The aerodynamic and aerostatic forces on BALLU's balloons that MuJoCo does not model for us.

Buoyancy (section 2.3.3.1)
    A constant upward force at the centre of buoyancy. It is applied with MuJoCo's ``gravcomp`` on the balloon
    body: gravcomp × (body mass) × g acts upward at the body's centre of mass, so a value above 1 is a net
    lift
    and, because the balloon body sits above the pelvis, it also gives the balloons' righting torque.

Added mass
    Accelerating a balloon accelerates the air around it: for a sphere the entrained air behaves like an extra
    mass ``C_A · ρ_air · V`` (C_A = 1/2). MuJoCo does not apply this term, and for BALLU it is about two
    thirds
    of the robot's mass, so it is added to the balloon body's *inertial* mass, and gravcomp is raised by
    the same
    weight so that the added mass has inertia but no weight. A sphere's added moment of inertia is zero, so
    only
    the mass changes.

Drag (section 2.3.3.2)
    ``F = -C_d,x(pitch, yaw) · v_x · x̂``: a linear damper acting along the balloon's heading axis X at the
    balloon's centre, with a coefficient looked up in a table over pitch and yaw
    (``ballu_rt.robot.drag_table``). It is realised
    as a MuJoCo ``damper`` actuator on a site at the balloon centre (force = -ctrl · velocity along the
    site's X
    axis), so MuJoCo computes the force from the current velocity at every physics step, inside its implicit
    integrator, and the simulator only refreshes the coefficient (the damper's ctrl) from the table at every
    control period. Pitch and yaw change on the time scale of a step (~1 s), so this zero-order hold over one
    control period (10 ms) is far below the table's own uncertainty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BalloonMass:
    """Mass properties of the balloon body as simulated (shell + added mass) and the gravcomp that lifts
    it."""

    shell_mass_kg: float  # the balloons' own material (Table 2.1: m_balloon × count)
    added_mass_kg: float  # entrained air, C_A · ρ_air · V
    volume_m3: float  # displaced air volume that produces the buoyancy
    radius_m: float  # radius of the volume-equivalent sphere (for drawing and the shell inertia)
    gravcomp: float  # MuJoCo gravcomp factor of the balloon body

    @property
    def body_mass_kg(self) -> float:
        return self.shell_mass_kg + self.added_mass_kg

    @property
    def shell_inertia_kg_m2(self) -> float:
        """Moment of inertia of a thin spherical shell of the shell mass about its centre (2/3 m r²)."""
        return 2.0 / 3.0 * self.shell_mass_kg * self.radius_m**2


def balloon_mass(
    *,
    buoyancy_N: float,
    shell_mass_kg: float,
    air_density_kg_per_m3: float,
    added_mass_coefficient: float,
    gravity_m_per_s2: float,
) -> BalloonMass:
    """Size the balloon body so that it lifts ``buoyancy_N`` (Table 2.1's F_B, the weight of the displaced
    air).

    The displaced volume follows from the buoyancy, V = F_B / (ρ_air g); the added mass from the volume.
    The body's weight is (shell + added) · g; gravcomp makes the upward force F_B + added · g, so the net
    force
    on the body is F_B − shell · g (Table 2.1's net buoyancy F_b) and the added mass is weightless.
    """
    if buoyancy_N <= 0:
        raise ValueError(f"buoyancy must be positive, got {buoyancy_N} N")
    volume = buoyancy_N / (air_density_kg_per_m3 * gravity_m_per_s2)
    added = added_mass_coefficient * air_density_kg_per_m3 * volume
    body = shell_mass_kg + added
    gravcomp = (buoyancy_N + added * gravity_m_per_s2) / (body * gravity_m_per_s2)
    radius = (3.0 * volume / (4.0 * math.pi)) ** (1.0 / 3.0)
    return BalloonMass(shell_mass_kg, added, volume, radius, gravcomp)


def flow_angles(heading_axis_world: np.ndarray, velocity_world: np.ndarray) -> tuple[float, float]:
    """(pitch, yaw) of the balloon relative to the flow, in radians, as the drag table's axes.

    pitch: elevation of the heading axis X below the horizontal plane (positive = nose down, the sense of a
        positive rotation about +Y), i.e. the body's pitch against the horizontal flow of walking.
    yaw: sideslip, the angle between the horizontal heading and the horizontal velocity, folded into
        (−90°, 90°] so that flow from behind counts like flow from the front (the table is for a unit flow
        along
        ±X). Zero when the balloon barely moves horizontally.
    """
    hx, hy, hz = (float(v) for v in heading_axis_world)
    horizontal = math.hypot(hx, hy)
    pitch = math.atan2(-hz, horizontal)
    vx, vy = float(velocity_world[0]), float(velocity_world[1])
    if horizontal < 1e-9 or math.hypot(vx, vy) < 1e-6:
        return pitch, 0.0
    ux, uy = hx / horizontal, hy / horizontal
    along = vx * ux + vy * uy
    across = -vx * uy + vy * ux
    yaw = math.atan2(across, along)
    if yaw > math.pi / 2:
        yaw -= math.pi
    elif yaw <= -math.pi / 2:
        yaw += math.pi
    return pitch, yaw
