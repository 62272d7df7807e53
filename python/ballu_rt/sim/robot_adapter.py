"""``Robot`` (``ballu_rt.robot``) → ``SimParameters``: the one place that knows the robot file's key names."""

from __future__ import annotations

import math

from ballu_rt.model.four_bar import FourBar
from ballu_rt.robot import Robot
from ballu_rt.sim.params import SimParameters

#: Hobby servos do not publish their loop damping; the position loop is taken as critically damped on the
#: servo's own armature (kv = 2·ζ·sqrt(kp·J), ζ below), so the horn neither rings nor lags more than needed.
SERVO_DAMPING_RATIO = 1.0


def sim_parameters_from_robot(robot: Robot) -> SimParameters:
    """Flatten ``robot`` (already carrying its overrides) into what the simulator reads."""
    tendons, servos, knees = robot.tendons, robot.servos, robot.knees
    r_t = tendons.servo_axis_from_knee_m
    r_f = tendons.femur_attachment_from_knee_m
    r_m = servos.arm_length_m
    relaxed, bent = servos.relaxed_command_rad, servos.bent_command_rad
    motor_lo, motor_hi = servos.range_rad
    knee_lo, knee_hi = knees.range_rad
    neck_lo, neck_hi = robot.neck.range_rad
    kv = 2.0 * SERVO_DAMPING_RATIO * math.sqrt(servos.position_gain_nm_per_rad * servos.armature_kg_m2)
    return SimParameters(
        name=robot.name,
        gravity_m_per_s2=robot.gravity_m_per_s2,
        pelvis_mass_kg=robot.pelvis.mass_kg,
        counterweight_kg=robot.calibration.counterweight_kg,
        hip_mass_kg=robot.hips.mass_kg,
        femur_mass_kg=robot.femurs.mass_kg,
        knee_mass_kg=knees.mass_kg,
        tibia_mass_kg=robot.tibias.mass_kg,
        foot_mass_kg=robot.feet.mass_kg,
        balloon_shell_mass_kg=robot.balloons.mass_kg,
        pelvis_length_m=robot.pelvis.length_m,
        femur_length_m=robot.femurs.length_m,
        tibia_length_m=robot.tibias.length_m,
        knee_to_femur_com_m=robot.femurs.com_from_knee_m,
        knee_to_tibia_com_m=robot.tibias.com_from_knee_m,
        knee_to_foot_com_m=robot.feet.com_from_knee_m,
        buoyancy_N=robot.balloons.buoyancy_n,
        air_density_kg_per_m3=robot.environment.air_density_kg_per_m3,
        added_mass_coefficient=robot.balloons.added_mass_coefficient,
        balloon_center_height_m=robot.balloons.center_height_above_pelvis_m,
        neck_joint=robot.neck.enabled,
        neck_min_rad=neck_lo,
        neck_max_rad=neck_hi,
        neck_damping_N_m_s_per_rad=robot.neck.damping_nms_per_rad,
        drag_coefficient_N_s_per_m=robot.drag.linear_coefficient_ns_per_m,
        drag_table=robot.drag.table,
        hip_min_rad=robot.hips.range_rad[0],
        hip_max_rad=robot.hips.range_rad[1],
        hip_damping_N_m_s_per_rad=robot.hips.damping_nms_per_rad,
        knee_spring_N_m_per_rad=knees.spring_stiffness_nm_per_rad,
        knee_preload_rad=knees.spring_preload_rad,
        knee_min_rad=knee_lo,
        knee_max_rad=knee_hi,
        knee_damping_N_m_s_per_rad=knees.damping_nms_per_rad,
        knee_upper_mass_fraction=knees.upper_mass_fraction,
        tibia_to_servo_axis_m=r_t,
        femur_socket_m=r_f,
        servo_arm_m=r_m,
        tendon_length_m=FourBar.from_robot(robot).tendon_length_m,
        knee_relaxed_rad=tendons.knee_angle_at_relaxed_servo_rad,
        motor_min_rad=motor_lo,
        motor_max_rad=motor_hi,
        motor_relaxed_rad=relaxed,
        motor_bent_rad=bent,
        servo_speed_rad_per_s=servos.speed_rad_per_s,
        servo_torque_N_m=servos.stall_torque_nm,
        servo_gain_N_m_per_rad=servos.position_gain_nm_per_rad,
        servo_velocity_gain_N_m_s_per_rad=kv,
        servo_armature_kg_m2=servos.armature_kg_m2,
        foot_radius_m=robot.contact.foot_radius_m,
        foot_friction=robot.contact.friction,
        foot_torsional_friction_m=robot.contact.torsional_friction_m,
        normal_weight_N=robot.normal_weight_n,
        timestep_s=robot.simulation.timestep_s,
        integrator=robot.simulation.integrator,
    )
