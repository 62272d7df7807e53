# Hardware in the loop, in software: the robot's on-board stack — the real sensor poller (C++ drivers), the real
# servo driver (calibration, limits, watchdog), a state source and the controller — against MuJoCo's BALLU,
# with register-level emulated chips in between. In real time, on wall time, as on the robot.
#
#   ballu-rt up config/hil.yaml --duration 30               # 30 s of wall time, the pattern generator
#   ballu-rt up config/hil-data-driven.yaml --duration 30   # the same stack with the trained controller
#
#   sim_bridge ── hil_sensors ──▶ sensor_poller (emulated ISM330DHCX, 2× VL53L0X, 4× AM4096 on an emulated
#       ▲                          I²C bus at hardware.i2c_clock_hz) ── imu, tof, joint_enc ──▶ estimator, logger
#       │                                                                                        │ state
#       └──── servo_cmd ◀── servo_driver (fake sysfs PWM tree) ◀── knee_cmd ◀── controller ◀──────┘
#
# The state source is the on-board estimator (ballu_rt.nodes.estimator, issue 14) on the poller's samples; the
# simulator's truth stays on `sim_truth` (logged, for comparison). Robot: ballu2, the robot the shipped
# data-driven controller was trained on; its hardware section is BALLU3's board.
namespace: hil
channels: channels.yaml
clock: wall
run_dir: out/hil
defaults:
  restart: {policy: on-failure, backoff_s: 0.5, backoff_max_s: 5.0, max_restarts: 5, window_s: 60}
  stop_timeout_s: 5.0
external_writers: [teleop]
processes:
  logger:
    module: ballu_rt.nodes.logger
    rate_hz: 50
    args: [--out, "{run_dir}/log"]
    reads: [sim_truth, state, sim_forces, knee_cmd, servo_cmd, imu, joint_enc, tof, sensor_health, hil_sensors,
            sim_qpos, sim_info, clock, events]
  sensor_poller:
    module: ballu_rt.nodes.sensor_poller
    args: [--robot, ballu2, --i2c, emulated]
    reads: [hil_sensors]
    writes: [imu, tof, joint_enc, sensor_health]
    rt_priority: 60               # SCHED_FIFO when permitted, else a warning
    after: [logger]
  servo_driver:
    module: ballu_rt.nodes.servo_driver
    args: [--robot, ballu2, --pwm, fake]
    reads: [knee_cmd]
    writes: [servo_cmd]
    rt_priority: 70
    after: [logger]
  estimator:
    module: ballu_rt.nodes.estimator
    rate_hz: 100                  # one state per control period (the controller's rate)
    args: [--robot, ballu2]
    reads: [imu, tof, joint_enc, knee_cmd]
    writes: [state]
    rt_priority: 55
    after: [sensor_poller]
  controller:
    module: ballu_rt.nodes.controller
    rate_hz: 100
    args: [--robot, ballu2]       # the pattern generator; --controller data-driven for the trained one
    reads: [state, teleop]
    writes: [knee_cmd]
    rt_priority: 50
    after: [servo_driver]
  sim_bridge:
    module: ballu_rt.nodes.sim_bridge
    after: [logger, sensor_poller, estimator, servo_driver, controller]
    args: [--robot, ballu2, --mode, "2d", --seed, "0", --realtime, --servo-input, servo_cmd]
    reads: [servo_cmd]
    writes: [clock, hil_sensors, sim_truth, sim_forces, sim_qpos, sim_info]   # truth on sim_truth only
    required: true              # when the simulation ends (its duration), the run ends
after_stop:
  - module: ballu_rt.cli
    args: [log, plot, "{run_dir}/log", --out, "{run_dir}/plots"]
