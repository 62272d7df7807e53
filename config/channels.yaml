# The bus's channel table: every channel of a robot namespace, its kind and its record fields.
#
#   kind: latest   one record (a seqlock): readers always get the newest. Commands, state, clock.
#   kind: stream   a ring of `capacity` records: every reader reads every record in order, or is told exactly
#                  how many it lost. Sensor samples and events.
#   fields         name: dtype or "dtype[shape]"; dtypes: bool, int8..int64, uint8..uint64, float32, float64.
#                  The order is the record's byte order (the C struct); units are in the names.
#   record         instead of fields: a record type of `records`, whose fields are written once for every
#                  channel that carries it.
# Timestamps in records are CLOCK_MONOTONIC ns (t_ns) unless named sim_*; every record also carries the
# writer's publish time and a sequence number outside its fields. Changing this file changes the schema hash:
# a running bus must be recreated to pick it up (`ballu-rt bus remove -n NS`; `ballu-rt up` replaces a bus
# nobody uses).
# This is the only place a record's fields are written: Python reads them from here (ballu_rt.bus), and C++
# gets them from the segment (`ballu-rt bus inspect -n NS --c-struct`).
records:
  # A node's proof of life, loop timing and lockstep acknowledgement (ballu_rt.node.heartbeat). The supervisor
  # adds one latest channel of this record per supervised node: node_<name>.
  heartbeat:
    pid: int64
    state: int64                       # 0 setup, 1 running, 2 stopping
    loops: int64                       # steps done so far
    sim_time_ns: int64                 # last clock tick fully handled (-1 before the first / on wall time)
    target_rate_hz: float64            # 0 for an event loop
    rate_hz: float64                   # measured steps per wall second, over the last window
    jitter_p50_us: float64             # |actual - ideal start time| of a step, in the node's clock
    jitter_p99_us: float64
    step_p99_us: float64               # wall time spent inside step()
    overruns: int64                    # steps that ended after the next one was due

  # A log-worthy event: a node's start, stop, fault, mode change (the `events` and `robot_events` channels).
  event:
    t_ns: int64
    source_pid: int32
    severity: uint8                    # 0 debug, 1 info, 2 warning, 3 error
    code: uint16
    text: "uint8[96]"                  # UTF-8, NUL-padded

  # The state contract (ballu_rt.state): what every state source publishes — the simulator's truth, the
  # on-board estimator, the camera tracker — and every controller reads. ballu_rt.state maps it to the
  # dissertation's Table 4.1 variables. World frame: x forward at the start, z up, origin on the floor; per
  # leg [left, right]. A source sets a group's *_valid flag only for what it measured or estimated; a reader
  # treats an invalid group as unknown. A value a source does not have is NaN (a covariance of zeros: exact).
  robot_state:
    t_ns: int64                        # the instant the state is for (the clock's time base)
    source: uint8                      # 1 simulator truth, 2 on-board estimator, 3 camera tracker (ballu_rt.state)
    pelvis_valid: bool                 # the pelvis centre: position, velocity, acceleration
    pelvis_pos_m: "float64[3]"
    pelvis_vel_m_per_s: "float64[3]"
    pelvis_acc_m_per_s2: "float64[3]"
    pelvis_pos_cov_m2: "float64[3,3]"
    pelvis_vel_cov_m2_per_s2: "float64[3,3]"
    orientation_valid: bool            # the pelvis orientation and its angular velocity
    pelvis_quat_wxyz: "float64[4]"     # pelvis frame -> world frame
    pelvis_omega_rad_per_s: "float64[3]"  # world frame
    orientation_cov_rad2: "float64[3,3]"  # of the roll, pitch, yaw error
    balloon_valid: bool                # the balloon centre and BALLU2's neck joint
    balloon_pos_m: "float64[3]"
    balloon_vel_m_per_s: "float64[3]"
    neck_rad: float64                  # balloon pitch relative to the pelvis (0 without a neck joint)
    neck_rate_rad_per_s: float64
    joint_valid: "bool[6]"             # left hip, right hip, left knee, right knee, left motor, right motor
    hip_rad: "float64[2]"              # positive = foot forward (Appendix A.2)
    knee_rad: "float64[2]"             # 0 = straight, positive = flexed
    motor_rad: "float64[2]"            # servo horn angle of the four-bar (Appendix A.1)
    hip_rate_rad_per_s: "float64[2]"
    knee_rate_rad_per_s: "float64[2]"
    motor_rate_rad_per_s: "float64[2]"
    feet_valid: bool
    foot_pos_m: "float64[2,3]"         # foot tips (the contact points)
    contact_valid: bool                # foot contacts and the contact phase
    foot_contact: "bool[2]"
    phase: uint8                       # 0 double support, 1 single support, 2 in the air
    phase_time_s: float64              # time spent in the current phase (Table 4.1 t_phase)
    knee_bent_cmd: "bool[2]"           # the knee command in force (a source knows it from knee_cmd)
    knee_bent_s: "float64[2]"          # how long each knee has been commanded bent (Table 4.1 t_act; 0 relaxed)

channels:
  # Simulated time. The simulator bridge writes it once per control period; nodes on clock=sim step on it.
  clock:
    kind: latest
    fields: {sim_time_ns: int64, step: int64, real_time_factor: float64}

  # Knee servo commands (the only actuators): target angles, from the controller to the servo driver.
  knee_cmd:
    kind: latest
    fields:
      t_ns: int64                      # when the controller decided it
      knee_target_rad: "float64[2]"    # left, right; 0 = straight, positive = bent
      enable: bool                     # false: servos limp (the watchdog also disables on stale commands)

  # What the servo driver actually sends to the PWM hardware (after limits and rate limiting).
  servo_cmd:
    kind: latest
    fields:
      t_ns: int64
      pulse_us: "float64[2]"           # left, right pulse width
      knee_cmd_seq: uint64             # the knee_cmd record this answers (0: none yet)
      enabled: bool
      watchdog_tripped: bool

  # ISM330DHCX samples (pelvis IMU).
  imu:
    kind: stream
    capacity: 1024
    fields:
      t_ns: int64                      # sample time
      accel_m_per_s2: "float32[3]"     # x, y, z in the IMU frame
      gyro_rad_per_s: "float32[3]"
      temp_c: float32
      status: uint8                    # STATUS_REG bits: XLDA 0, GDA 1, TDA 2

  # VL53L0X range samples: two sensors on the bottom of the pelvis looking down (§2.3.4: the body height).
  tof:
    kind: stream
    capacity: 256
    fields:
      t_ns: int64
      sensor: uint8                    # 0 = left, 1 = right (mounts in the robot file's sensors section)
      range_status: uint8              # device status, 11 = valid
      range_m: float32                 # along the sensor's axis (tilted with the pelvis)

  # AM4096 knee and hip encoders.
  joint_enc:
    kind: stream
    capacity: 1024
    fields:
      t_ns: int64
      angle_rad: "float64[4]"          # left hip, right hip, left knee, right knee
      valid: "bool[4]"                 # SRCH bit clear and magnet in range

  # The sensor poller's view of its chips, a few times a second (ballu_rt.nodes.sensor_poller); index order:
  # imu, tof_left, tof_right, enc_left_hip, enc_right_hip, enc_left_knee, enc_right_knee.
  sensor_health:
    kind: latest
    fields:
      t_ns: int64
      state: "uint8[7]"                # 0 ok, 1 degraded (retries, a missed sample), 2 failed (re-probed)
      samples: "uint64[7]"             # published since the start
      errors: "uint64[7]"              # transfers failed after their retries
      last_good_ns: "int64[7]"         # time of the last good sample (0: never)
      period_p50_ns: "int64[7]"        # between published samples (the last 4096)
      period_p99_ns: "int64[7]"

  # The sync daemon's link to the other host (ballu-syncd, one record per heartbeat): whether it is up, round
  # trip, the other host's clock against ours, traffic, and how old the newest record from the other side is.
  link:
    kind: latest
    fields:
      t_ns: int64
      connected: bool
      reconnects: uint64                # sessions established after the first
      rtt_ns: int64                     # last PING → PONG (0: none yet)
      clock_offset_ns: int64            # the other host's CLOCK_MONOTONIC minus ours (NTP estimate)
      bytes_sent: uint64
      bytes_received: uint64
      records_sent: uint64
      records_received: uint64
      newest_remote_age_ns: int64       # now − the newest received record's publish time (in our clock); -1: none
      last_error: "uint8[96]"           # UTF-8, NUL-padded: why the last session ended

  # Hardware in the loop: what the simulated robot's sensors sense, as physical quantities (ballu_rt.sim.sensors),
  # from the simulator bridge to the sensor poller's emulated chips (config/hil.yaml).
  hil_sensors:
    kind: latest
    fields:
      sim_time_ns: int64
      specific_force_m_per_s2: "float64[3]"  # IMU frame (+g up at rest)
      angular_rate_rad_per_s: "float64[3]"   # IMU frame
      temp_c: float64
      tof_range_m: "float64[2]"        # left, right, along each beam
      tof_status: "uint8[2]"           # VL53L0X device status, 11 = valid
      joint_angle_rad: "float64[4]"    # left hip, right hip, left knee, right knee (what each encoder senses)
      magnet_too_far: "bool[4]"
      magnet_too_close: "bool[4]"

  # The robot's state, from whichever state source the launch file runs (the simulator bridge as a perfect
  # estimator, the on-board estimator, the camera tracker) to the controllers.
  state:
    kind: latest
    record: robot_state

  # The simulator's ground truth (what `state` estimates), for evaluation, plots and training data.
  sim_truth:
    kind: latest
    record: robot_state

  # What only a simulator knows, one record per control period: the floor's normal force on each foot and
  # the balloon drag along its heading.
  sim_forces:
    kind: latest
    fields:
      sim_time_ns: int64
      foot_normal_force_n: "float64[2]"  # left, right
      drag_force_n: float64            # signed, along the balloon's heading X (negative = backward)

  # Log-worthy events of any node (start, stop, fault, mode change), as short codes and text.
  events:
    kind: stream
    capacity: 256
    record: event

  # The robot's events on a workstation: the sync daemon writes what the robot's `events` carries here
  # (`up: [{events: robot_events}]`), since this host's own `events` has its own writer, the supervisor.
  robot_events:
    kind: stream
    capacity: 256
    record: event

  # The operator's binary knee commands (teleop node: keyboard, or a script), as in the expert data.
  teleop:
    kind: latest
    fields:
      t_ns: int64
      knee_bent: "bool[2]"             # left, right: true = bend the knee (binary command 1)
      active: bool                     # false: the operator let go; the controller uses its own commands

  # The simulator's MuJoCo joint positions, one record per control period: replaying them renders a video of
  # the run from its log (`ballu-rt log plot --video`). qpos[:nq] is used; nq is model dependent (2D 10, 3D 14).
  sim_qpos:
    kind: stream
    capacity: 1024
    fields:
      sim_time_ns: int64
      nq: int32
      qpos: "float64[32]"

  # What the simulator bridge simulates, written once at its start: enough to rebuild the same MuJoCo model.
  sim_info:
    kind: latest
    fields:
      robot: "uint8[128]"              # robot name or file path, UTF-8, NUL-padded
      overrides: "uint8[256]"          # robot-file overrides KEY=VALUE separated by ';'
      mode: "uint8[8]"                 # "2d" or "3d"
      seed: int64                      # -1: the nominal start state
      control_period_s: float64
      nq: int32
