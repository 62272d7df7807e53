# BALLU2 — every physical parameter of the robot, once.
#
# Units are in the key names (SI, except where the source's catalogue unit is kept and converted in ONE place,
# ballu_rt/robot/units.py: gf = gram-force, nmm_per_deg = N·mm/deg). Angles are in degrees (`_deg`); the loader
# exposes radians as properties. Paired parts (hips, femurs, knees, tibias, feet, servos, tendons) give the value
# of ONE of the two.
# Sources: "Table 2.1" etc. refer to seed/ballu-dissertation.md; "notes" to notes/modeling.md; "estimated: why"
# marks a value the dissertation does not give.
# Loaded by ballu_rt.robot.load_robot("ballu2"); per-run changes go through Robot.with_overrides(), never here.

name: ballu2
description: BALLU2 (Raspberry Pi Zero W, Dymond D47 servos, neck joint between balloons and pelvis)

environment:
  gravity_m_per_s2: 9.80665          # standard gravity; also the gram-force definition, so "gf on the scale" is exact
  air_density_kg_per_m3: 1.204       # dry air at 20 °C, sea level (notes: MuJoCo fluid option)
  air_viscosity_pa_s: 1.8e-5         # dynamic viscosity of air at 20 °C (notes)

pelvis:
  mass_kg: 0.0312                    # Table 2.1 m_p: pelvis link with electronics
  length_m: 0.163                    # Table 2.1 l_pelvis; A.2 puts the hips at y = ±l_pelvis/2
  box_size_m: [0.04, 0.163, 0.05]    # estimated: x/y/z extent of tube + Pi Zero W housing (Fig. 2.3), for inertia

balloons:
  count: 6                           # notes: Table 2.1 closes only with six (195 − 6·19.8 = 76.2 gf); §2.2.2: 2–6 used
  mass_each_kg: 0.0198               # Table 2.1 m_balloon: single balloon
  buoyancy_gf: 195.0                 # Table 2.1 F_B: buoyancy of the whole balloon set (weight of displaced air)
  center_height_above_pelvis_m: 0.15  # estimated: effective point where buoyancy, balloon weight and drag act (the
                                     # neck pivot's pendulum length). notes: the prototype walked with ≤ 0.2 m; a sphere
                                     # of the displaced volume (d ≈ 0.68 m) would put it ≥ 0.34 m up, but the cluster
                                     # hangs around the tube, not as one sphere above it. `ballu-rt sim sweep`
                                     # (benchmarks/results/sim_sensitivity): the 2D gait slows monotonically with height
                                     # (0.13 m/s at 0.10 → 0.07 at 0.34); 0.15 with the drag below gives 0.156 m/s
  added_mass_coefficient: 0.5        # sphere potential flow: m_A = 0.5·ρ_air·V (notes: ≈ half the robot's mass)

neck:                                # §2.2.3: BALLU2's balloon tube slides into pelvis slots = a free pitch joint
  enabled: true                      # §2.2.3: BALLU2 has the neck joint
  range_deg: [-60.0, 60.0]           # estimated: the tube slots allow large pitch; never reached while walking
  damping_nms_per_rad: 1.0e-4        # estimated: carbon tube sliding in printed slots, lightly damped

hips:
  mass_kg: 0.0022                    # Table 2.1 m_hp: hip joint (3D-printed part with a bearing, §2.2.5)
  range_deg: [-90.0, 90.0]           # estimated: passive bearing without stop (§2.2.5); ±90° is never reached
  damping_nms_per_rad: 1.0e-4        # estimated: ball bearing, ≈ 0.1 % of the leg pendulum's critical damping

femurs:
  mass_kg: 0.0090                    # Table 2.1 m_fm
  length_m: 0.370                    # Table 2.1 l_femur (hip to knee)
  com_from_knee_m: 0.185             # Table 2.1 l_fm: knee to the femur's centre
  tube_width_m: 0.006                # estimated: square carbon fibre tube (§2.2.4), for inertia and visuals

knees:
  mass_kg: 0.0061                    # Table 2.1 m_k (upper + lower knee parts)
  upper_mass_fraction: 0.5           # estimated: Table B.1 splits m_k into upper (femur) and lower (tibia) parts
                                     # without numbers; Fig. 2.8 shows two similar printed halves
  range_deg: [0.0, 100.0]            # notes: knee range about 0–100° (0 = straight leg, positive = bent)
  damping_nms_per_rad: 1.0e-3        # estimated: ≈ 10 % of the critical damping of tibia + foot on the knee spring
  spring_stiffness_nmm_per_deg: 0.1409  # §2.2.6: "a torsion spring with 0.1409 N mm/deg". Interpretation: this is the
                                        # knee's κ of (2.5), the quantity the design inequalities choose
  spring_preload_at_straight_knee_deg: 45.0  # §2.2.6 "with 135°", read as the catalogue FREE angle between the spring
                                             # legs: at a straight knee the legs are 180° apart, deflection
                                             # 180 − 135 = 45° = θ0 of (2.5) (notes; one public BALLU sim does the same).
                                             # Reading 135° as the deflection makes (2.2) fail: see `ballu-rt model check`

tibias:
  mass_kg: 0.0092                    # Table 2.1 m_tb
  length_m: 0.385                    # Table 2.1 l_tibia (knee to the foot's contact tip; A.2 uses it for the foot)
  com_from_knee_m: 0.1925            # Table 2.1 l_tb: knee to the tibia's centre
  tube_width_m: 0.006                # estimated: as the femur

feet:
  mass_kg: 0.0235                    # Table 2.1 m_ft: foot with battery, PowerBoost 1000 and servo (§2.2.7)
                                     # (§4.6.2.1 quotes 24.2 g for its +16.5 % experiment; Table 2.1 wins)
  com_from_knee_m: 0.370             # Table 2.1 l_ft: knee to the foot's centre
  box_size_m: [0.05, 0.03, 0.06]     # estimated: x/y/z of the foot housing (Fig. 2.11), for inertia and visuals

tendons:                             # the four-bar of Fig. 2.7 / A.1: tibia (r_t), servo arm (r_m), tendon (r_s), femur (r_f)
  femur_attachment_from_knee_m: 0.030  # r_f, estimated: a public BALLU model ties the tendon 0.340 m from the hip on
                                       # the 0.370 m femur; A.1 puts it on the femur axis (θ_k = π − θ_2)
  servo_axis_from_knee_m: 0.350      # r_t, estimated: servo inside the foot housing, a little above the foot's centre
  knee_angle_at_relaxed_servo_deg: 27.35  # estimated: §2.2.6 "the initial knee joint angle and the length of the
                                          # tendon wire can be adjusted with a bolt"; 27.35° is the initial knee angle
                                          # of a public BALLU simulation (notes). Sets the tendon length (derived).
  limit_time_constant_s: 0.004       # notes: the wire limit's softness (MuJoCo solreflimit time constant); 0.004 s
                                     # with a realistic servo armature kept the overshoot below 0.1 mm
  limit_damping_ratio: 1.0           # notes: solreflimit "0.004 1": critically damped, the wire does not bounce

servos:                              # Dymond D47 (§2.2.7); the dissertation gives no servo numbers
  speed_rad_per_s: 10.5              # estimated: D47 class ≈ 0.10 s/60° at 4.8 V; notes: 10.5 rad/s walks, >20 fails
  stall_torque_nm: 0.078             # estimated: D47 class ≈ 0.8 kgf·cm at 4.8 V
  position_gain_nm_per_rad: 0.45     # estimated: a hobby servo saturates at stall torque for errors ≥ ≈ 10°
  damping_ratio: 1.0                 # estimated: hobby servos publish no loop damping; critically damped on the
                                     # armature (k_v = 2·ζ·sqrt(k_p·J)): the horn neither rings nor lags
  armature_kg_m2: 3.0e-4             # estimated: reflected rotor inertia (notes: kept tendon overshoot < 0.1 mm)
  arm_length_m: 0.016                # r_m, estimated: a public BALLU model's motor-arm tie point (16 mm)
  range_deg: [0.0, 180.0]            # θ_m of A.1 (θ_m = π − θ_4); 0 = arm points to the knee = tendon longest
  relaxed_command_deg: 0.0           # binary command "straight": knee at tendons.knee_angle_at_relaxed_servo_deg
  bent_command_deg: 80.0             # binary command "bent": knee ≈ 63° by the four-bar (notes: 60–75° walks)

drag:                                # §2.3.3.2: one force along heading X, F = −C_x(pitch, yaw)·v_x
  linear_coefficient_ns_per_m: 0.25  # estimated: notes: C = 0.2–0.5 give the 5–7.5 % mean drag (of the 55 gf net
                                     # weight) that §3.1.2 reports. At the 0.15–0.16 m/s this file walks at, 0.25 gives
                                     # a mean 6.4 % (0.2: 4.3 %, 0.3: 7.3–8.6 %), the closest to §3.1.2's 5.5 %
  pitch_yaw_table: drag_pitch_yaw.csv  # C_x(pitch, yaw)/C_x(0, 0) over the CFD domain of §2.3.3.2; provenance inside
  lateral_coefficient_ns_per_m: 0.0  # §2.3.3.2: Y and Z forces are 7–1000× smaller than X and are left out
  vertical_coefficient_ns_per_m: 0.0 # (kept as knobs for sensitivity studies)

contact:
  foot_radius_m: 0.005               # estimated: cone-shaped rubber tip = point-like contact (§2.2.7), 5 mm sphere
  friction: 0.9                      # notes: public BALLU sims use 0.9 (rubber on floor)
  torsional_friction_m: 0.002        # estimated: ≈ half the rubber tip's contact patch; notes: reduces the 3D veer

calibration:
  net_normal_weight_gf: 55.0         # §2.2.2 / §2.3.3.1: weight on the scale in double support. A counterweight on
                                     # the pelvis makes up any difference (derived; 0 g for BALLU2, see notes)

simulation:
  timestep_s: 0.001                  # notes: ≥ 2 ms drifts from a 0.25 ms RK4 reference
  integrator: implicitfast           # notes: MuJoCo implicitfast, stable with the stiff tendon limit

spring_design:                       # how (2.1), (2.2), (2.5) are checked (ballu_rt.model.spring_design)
  leg_inclination_range_deg: [-10.0, 10.0]  # estimated: hip–foot line from vertical while walking (0.2 m steps on
                                            # 0.7 m legs ≈ ±8°); knee angles span relaxed tendon … knee limit

sensors:                             # BALLU2 carries no sensors (§2.3.2.1); the simulator runs the on-board stack
                                     # with BALLU2's body, so it gets BALLU3's kit: same values as ballu3.yaml
  # ISM330DHCX IMU (Adafruit breakout, §2.2.8). Pelvis frame: x forward, y left, z up, origin at the pelvis centre.
  imu_position_m: [0.0, 0.0, 0.0]    # §2.2.8: the IMU sits "at the center of the pelvis"
  imu_rpy_deg: [0.0, 0.0, 0.0]       # estimated: breakout axes along the pelvis frame (Fig. 2.13a gives no angle);
                                     # roll, pitch, yaw of the IMU frame in the pelvis frame (R = Rz·Ry·Rx)
  imu_sample_rate_hz: 104.0          # estimated: the setup of Adafruit's CircuitPython adafruit_lsm6ds driver (the
                                     # Pi's usual driver for the breakout); sets the per-sample noise bandwidth (ODR/2)
  imu_accel_full_scale_g: 4          # estimated: that driver's default range; simulated walking peaks at ≈ 3 g
                                     # (foot strikes), so ±2 g would clip
  imu_gyro_full_scale_dps: 250       # estimated: that driver's default range; simulated walking peaks at ≈ 95 dps
  imu_accel_noise_density_ug_per_sqrt_hz: 60.0   # datasheet (DS13012 typ., high-performance mode, low full scales;
                                                 # not re-checked here)
  imu_gyro_noise_density_mdps_per_sqrt_hz: 5.0   # datasheet (DS13012 typ. rate noise density; not re-checked here)
  imu_accel_bias_range_mg: 10.0      # datasheet: zero-g level offset accuracy ±10 mg typ. (DS13012; not re-checked)
  imu_gyro_bias_range_dps: 1.0       # datasheet: zero-rate level ±1 dps typ. (DS13012; not re-checked)
  imu_accel_scale_error_fraction: 0.01  # estimated: ±1 %, the sensitivity tolerance ST quotes for its MEMS IMUs
  imu_gyro_scale_error_fraction: 0.01   # estimated: as the accelerometer
  imu_die_temperature_c: 25.0        # estimated: room temperature indoors (also the chip's zero-LSB point)
  # AM4096 12-bit magnetic encoders on the hips (§2.2.5) and knees (§2.2.6, Fig. 2.10)
  encoder_counts_per_turn: 4096      # datasheet: AM4096 12 bit, 4096 counts = 360° (notes/hardware.md)
  encoder_noise_deg: 0.044           # estimated: ≈ ½ count σ: the last bit flickers near a count boundary
  encoder_zero_offset_range_deg: 0.5  # estimated: residual zero error of each joint after calibrating the magnets'
                                      # arbitrary press-fit angle out against a straight-leg jig
  encoder_magnet_gap_m: 0.001        # estimated: the printed mounts hold the magnet ≈ 1 mm from the chip (Fig. 2.10)
  encoder_magnet_gap_range_m: [0.0005, 0.0018]  # estimated: gaps with the AM4096's "magnet too close/too far" flags
                                                # (word 34, notes) clear; typical of Ø4 mm on-axis magnets — check
                                                # the AM4096 datasheet
  # VL53L0X time-of-flight sensors (Adafruit breakouts) "attached on the bottom of the pelvis link" (§2.3.4)
  tof_left_position_m: [0.0, 0.03, -0.025]   # estimated: under the 0.05 m tall pelvis housing (pelvis.box_size_m),
                                             # 30 mm left of the centre, clear of the hips at ±l_pelvis/2
  tof_right_position_m: [0.0, -0.03, -0.025]  # estimated: mirror image of the left one
  tof_left_axis: [0.0, 0.0, -1.0]    # §2.3.4: measures the body height, i.e. points down along the pelvis −z
  tof_right_axis: [0.0, 0.0, -1.0]   # §2.3.4: as the left one
  tof_max_range_m: 1.0               # §2.2.8: "can measure about up to 1000 mm" (floor facing the sensor)
  tof_noise_m: 0.002                 # estimated: a few mm repeatability at short range (floor of the noise model)
  tof_noise_fraction: 0.03           # datasheet: ranging accuracy ±3 % of the distance indoors (taken as 1σ;
                                     # not re-checked here)
  tof_resolution_m: 0.001            # datasheet: the range result register counts whole millimetres (notes)

hardware:                            # as BALLU3's board (BALLU2 fits no sensors, §2.3.2.1)
  i2c_bus: 1                         # /dev/i2c-1: the Pi's header I²C (GPIO2/3), `dtparam=i2c_arm=on`
  i2c_clock_hz: 400000               # fast mode (`dtparam=i2c_arm_baudrate=400000`); every chip here supports it
  imu_address: 0x6A                  # datasheet: ISM330DHCX SA0 low (Adafruit breakout default is 0x6A)
  tof_left_address: 0x29             # datasheet: the VL53L0X's power-up address
  tof_right_address: 0x30            # estimated: the second VL53L0X is moved at start-up (XSHUT + register 0x8A)
  tof_timing_budget_ms: 33.0         # ST API default timing budget ≈ 33 ms (notes: 20 ms high speed)
  encoder_left_hip_address: 0x10     # estimated: AM4096 addresses are programmed into EEPROM word 0 once, on the
  encoder_right_hip_address: 0x11    # bench (the chips ship at 0x00); these four are a convention of ballu-rt
  encoder_left_knee_address: 0x12     # estimated: as above
  encoder_right_knee_address: 0x13    # estimated: as above
  encoder_rate_hz: 200.0             # estimated: twice the 100 Hz control rate (issue: "the control rate or faster")
  encoder_zero_deg: [0.0, 0.0, 0.0, 0.0]  # per-joint zero of the encoders (left hip, right hip, left knee, right
                                          # knee): measured against a straight-leg jig; 0 until calibrated
  servo_output: sysfs                # sysfs: the Pi's two hardware PWM channels (`dtoverlay=pwm-2chan`); pca9685
  pwm_chip: 0                        # /sys/class/pwm/pwmchip0 (the Pi's PWM block)
  pwm_left_channel: 0                # GPIO12 (pwm-2chan: channel 0 on GPIO12/18)
  pwm_right_channel: 1               # GPIO13 (channel 1 on GPIO13/19)
  pca9685_address: 0x40              # datasheet: PCA9685 default address (A0–A5 low); used with servo_output: pca9685
  pca9685_left_channel: 0            # estimated: wiring convention (outputs 0 and 1)
  pca9685_right_channel: 1           # estimated: wiring convention
  servo_period_us: 20000.0           # hobby servos: 50 Hz frames (notes)
  servo_calibration_deg: [0.0, 180.0]   # servo angles (servos.range_deg's θ_m) of the two calibration points
  servo_left_pulse_us: [500.0, 2500.0]  # estimated: the typical 500–2500 µs hobby-servo span over 180°;
  servo_right_pulse_us: [2500.0, 500.0] # measure per servo. The right servo is mounted mirrored: reversed
  servo_pulse_limits_us: [500.0, 2500.0]  # never outside this (notes: hobby servos ≈ 500–2500 µs)
  servo_max_rate_deg_per_s: 1200.0   # estimated: the driver's slew limit, twice the servo's own speed
                                     # (servos.speed_rad_per_s ≈ 600°/s): it bounds a jumpy command without
                                     # slowing the servo
  servo_safe_state: relaxed          # on a stale command: relaxed (knees straight, springs hold the robot up),
                                     # hold (keep the last pulse) or limp (PWM off)
  servo_watchdog_timeout_ms: 100.0   # issue: a command older than this puts the knees in the safe state

estimator:                           # the on-board state estimator (§2.3.4, Fig. 2.18; ballu_rt.estimation). The
                                     # sensors' noise is not repeated here: the filters read the sensors section
  orientation_time_constant_s: 1.0   # estimated: complementary filter [28]: the accelerometer pulls the tilt in
                                     # with this time constant (gain dt/(τ + dt)); long against a 1–2 s step, so
                                     # walking accelerations average out, short against the gyro bias drift
  accel_gravity_tolerance_m_per_s2: 2.0  # estimated: the tilt is corrected only while | |f| − g | is below this
                                         # (foot strikes reach ≈ 3 g: those samples say nothing about gravity)
  gyro_bias_rest_rate_dps: 3.0       # estimated: "at rest": every gyro axis within this (3 × the ±1 dps turn-on
                                     # bias of the sensors section, so a biased gyro at rest still counts)
  gyro_bias_rest_accel_m_per_s2: 0.3  # estimated: ... and | |f| − g | within this (no walking acceleration)
  gyro_bias_rest_s: 0.3              # estimated: at rest for this long before the bias is learnt
  gyro_bias_time_constant_s: 0.5     # estimated: low-pass of the bias estimate while at rest
  gyro_bias_walking_time_constant_s: 10.0  # estimated (tests/estimation): while walking, the complementary
                                           # filter's integral term learns the bias with k_i = 1/(τ·this): ten
                                           # steps, slow against the tilt loop's τ (no overshoot to speak of)
  jerk_noise_m_per_s3_per_sqrt_hz: 30.0  # estimated (tests/estimation): the Kalman filter's constant-acceleration
                                         # model, white jerk of this density; foot strikes change the pelvis
                                         # acceleration by ≈ 10 m/s² within tens of ms
  accel_measurement_noise_m_per_s2: 0.3  # estimated: world-frame acceleration from the IMU: the chip's noise
                                         # (sensors section) is ≈ 0.004; this covers the ±10 mg bias and the tilt
                                         # error's leak of gravity (1° ≈ 0.17 m/s²)
  tof_nis_gate: 9.0                  # χ²(1) at 99.7 %: a ToF range whose normalised innovation squared exceeds
                                     # this (off the floor's edge, a leg in the beam) is not used
  odometry_noise_m: 0.01             # estimated: leg odometry (support foot fixed on the floor): encoder counts
                                     # (0.09°) and the tilt error on a 0.75 m leg, and the foot rolling on its tip
  contact_height_m: 0.012            # estimated: a foot whose contact point is within this of the floor ...
  contact_speed_m_per_s: 0.25        # estimated: ... and moves vertically slower than this is in contact
  joint_rate_time_constant_s: 0.02   # estimated: low-pass of the encoders' finite differences (one count per
                                     # 5 ms sample is 0.3 rad/s of noise; the legs swing at ≈ 2 rad/s)
  stale_after_periods: 5.0           # estimated: an input is stale after this many of its sample periods
                                     # (sensors.imu_sample_rate_hz, hardware.encoder_rate_hz, the ToF timing
                                     # budget) without a sample
