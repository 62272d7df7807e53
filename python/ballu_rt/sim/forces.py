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
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ballu_rt.robot import Robot


@dataclass(frozen=True)
class BalloonBody:
    """The balloon body as simulated: shell + added mass, and the gravcomp that lifts it."""

    mass_kg: float  # shell (Table 2.1: m_balloon × count) + added mass of the entrained air
    gravcomp: float  # MuJoCo gravcomp factor of the body
    radius_m: float  # radius of the volume-equivalent sphere (for drawing and the shell inertia)
    shell_inertia_kg_m2: float  # thin spherical shell of the shell mass about its centre (2/3 m r²)


def balloon_body(robot: Robot) -> BalloonBody:
    """Size the balloon body so that it lifts Table 2.1's F_B (the weight of the displaced air).

    Volume and added mass are the robot's (``Robot.balloon_volume_m3``, ``Robot.balloon_added_mass_kg``).
    The body's weight is (shell + added)·g; gravcomp makes the upward force F_B + added·g, so the net force on
    the body is F_B − shell·g (Table 2.1's net buoyancy F_b) and the added mass is weightless.
    """
    buoyancy_n = robot.balloons.buoyancy_n
    if buoyancy_n <= 0:
        raise ValueError(f"buoyancy must be positive, got {buoyancy_n} N")
    g = robot.gravity_m_per_s2
    shell, added = robot.balloons.mass_kg, robot.balloon_added_mass_kg
    radius = robot.balloon_equivalent_diameter_m / 2.0
    return BalloonBody(
        mass_kg=shell + added,
        gravcomp=(buoyancy_n + added * g) / ((shell + added) * g),
        radius_m=radius,
        shell_inertia_kg_m2=2.0 / 3.0 * shell * radius**2,
    )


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
    return flow_angles_of(hx, hy, hz, float(velocity_world[0]), float(velocity_world[1]))


def flow_angles_of(hx: float, hy: float, hz: float, vx: float, vy: float) -> tuple[float, float]:
    """``flow_angles`` on plain floats: heading axis (hx, hy, hz), horizontal velocity (vx, vy)."""
    horizontal = math.hypot(hx, hy)
    pitch = math.atan2(-hz, horizontal)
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
