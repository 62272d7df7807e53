"""What the simulator needs from a robot file, flattened and in SI units.

``SimParameters.from_robot`` is the one place that knows the robot file's field names; everything in
``ballu_rt.sim`` reads parameters from a ``SimParameters``. Nothing here is a physical constant: every
value is
copied or derived (e.g. the four-bar's wire length from its bend angle) from the ``Robot`` object.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any


@dataclass(frozen=True)
class SimParameters:
    name: str
    gravity_m_per_s2: float
    # masses (Table 2.1)
    pelvis_mass_kg: float
    counterweight_kg: float
    hip_mass_kg: float
    femur_mass_kg: float
    knee_mass_kg: float
    tibia_mass_kg: float
    foot_mass_kg: float
    balloon_shell_mass_kg: float
    # lengths (Table 2.1)
    pelvis_length_m: float
    femur_length_m: float
    tibia_length_m: float
    knee_to_femur_com_m: float
    knee_to_tibia_com_m: float
    knee_to_foot_com_m: float
    # balloons and air
    buoyancy_N: float
    air_density_kg_per_m3: float
    added_mass_coefficient: float
    balloon_center_height_m: float
    neck_joint: bool
    neck_min_rad: float
    neck_max_rad: float
    neck_damping_N_m_s_per_rad: float
    drag_coefficient_N_s_per_m: float
    drag_table: Any  # ballu_rt.robot.DragTable: C_x(pitch, yaw) / C_x(0, 0)
    # joints
    hip_min_rad: float
    hip_max_rad: float
    hip_damping_N_m_s_per_rad: float
    knee_spring_N_m_per_rad: float
    knee_preload_rad: float
    knee_min_rad: float
    knee_max_rad: float
    knee_damping_N_m_s_per_rad: float
    knee_upper_mass_fraction: float
    # four-bar (Appendix A.1)
    tibia_to_servo_axis_m: float
    femur_socket_m: float
    servo_arm_m: float
    tendon_length_m: float
    knee_relaxed_rad: float  # knee angle where the wire is taut with the servo relaxed
    # servo
    motor_min_rad: float
    motor_max_rad: float
    motor_relaxed_rad: float
    motor_bent_rad: float
    servo_speed_rad_per_s: float
    servo_torque_N_m: float
    servo_gain_N_m_per_rad: float
    servo_velocity_gain_N_m_s_per_rad: float
    servo_armature_kg_m2: float
    # feet
    foot_radius_m: float
    foot_friction: float
    foot_torsional_friction_m: float
    # calibration check (section 2.2.2)
    normal_weight_N: float
    # numerics (robot file's simulation section)
    timestep_s: float
    integrator: str

    @property
    def leg_mass_kg(self) -> float:
        return (
            self.hip_mass_kg + self.femur_mass_kg + self.knee_mass_kg + self.tibia_mass_kg + self.foot_mass_kg
        )

    @property
    def robot_mass_kg(self) -> float:
        """Everything but the balloons."""
        return self.pelvis_mass_kg + self.counterweight_kg + 2 * self.leg_mass_kg

    @property
    def standing_height_m(self) -> float:
        return self.femur_length_m + self.tibia_length_m + self.foot_radius_m

    def expected_ground_force_N(self) -> float:
        """Weight on the scale in double support: total weight minus the balloons' net buoyancy."""
        g = self.gravity_m_per_s2
        return self.robot_mass_kg * g - (self.buoyancy_N - self.balloon_shell_mass_kg * g)

    def with_values(self, **changes) -> SimParameters:
        names = {f.name for f in fields(self)}
        unknown = set(changes) - names
        if unknown:
            raise KeyError(f"unknown simulation parameter(s): {sorted(unknown)}")
        return replace(self, **changes)

    @classmethod
    def from_robot(cls, robot) -> SimParameters:
        from ballu_rt.sim.robot_adapter import sim_parameters_from_robot

        return sim_parameters_from_robot(robot)
