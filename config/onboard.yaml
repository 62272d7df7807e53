# On the robot (Raspberry Pi Zero 2 W), run by deploy/ballu-rt.service: the on-board architecture of Fig. 2.16.
#
#   ballu-rt up /etc/ballu-rt/onboard.yaml       # what the systemd unit runs
#
# The sensor poller reads the IMU, the two ToF sensors and the four encoders on /dev/i2c-<hardware.i2c_bus>
# (C++ drivers; rates from the robot file), the servo driver drives the two knee servos on the Pi's hardware
# PWM (/sys/class/pwm, `dtoverlay=pwm-2chan`) with its watchdog, and the controller runs at 100 Hz; all three
# with real-time priority where permitted (the unit sets LimitRTPRIO=90). The on-board estimator
# (ballu_rt.nodes.estimator, §2.3.4) writes `state` from imu, tof and joint_enc at the control rate.
#
# The sync daemon sends the robot's channels to a workstation that attaches (`ballu-rt attach ballu3.local`:
# logging runs there, as in the dissertation's on-board architecture) and receives its teleop commands.
namespace: robot
channels: channels.yaml
clock: wall
run_dir: out/robot
defaults:
  restart: {policy: always, backoff_s: 0.2, backoff_max_s: 5.0, max_restarts: 10, window_s: 60}
  stop_timeout_s: 3.0
processes:
  sync:
    module: ballu_rt.nodes.syncd
    args: [--from, "{launch_file}"]   # the sync: section below
    reads: [imu, tof, joint_enc, servo_cmd, sensor_health, state, knee_cmd, events]
    writes: [teleop, link]
    rt_priority: 40
  sensor_poller:
    module: ballu_rt.nodes.sensor_poller
    args: [--robot, ballu3]
    writes: [imu, tof, joint_enc, sensor_health]
    rt_priority: 60
    watchdog_s: 1.0
  servo_driver:
    module: ballu_rt.nodes.servo_driver
    args: [--robot, ballu3]       # hardware.servo_output: sysfs (or pca9685)
    reads: [knee_cmd]
    writes: [servo_cmd]
    rt_priority: 70
    watchdog_s: 1.0
  estimator:
    module: ballu_rt.nodes.estimator
    rate_hz: 100                  # one state per control period
    args: [--robot, ballu3]
    reads: [imu, tof, joint_enc, knee_cmd]
    writes: [state]
    rt_priority: 55
    watchdog_s: 1.0
  controller:
    module: ballu_rt.nodes.controller
    rate_hz: 100
    args: [--robot, ballu3]
    reads: [state, teleop]
    writes: [knee_cmd]
    rt_priority: 50               # SCHED_FIFO when permitted (the unit sets LimitRTPRIO=90), else a warning
    watchdog_s: 1.0               # a controller that stops beating is killed and restarted

# What the sync daemon mirrors (ballu_rt.sync.config): `ballu-rt attach` on the workstation asks the robot's
# agent for this section and runs the other half (the same channels, the logger).
sync:
  role: robot
  listen: 0.0.0.0:7447
  key_file: /etc/ballu-rt/sync.key  # `sudo deploy/install.sh --keygen`; the workstation holds a copy
  up: [imu, tof, joint_enc, servo_cmd, sensor_health, state, knee_cmd, {events: robot_events}]
  down: [teleop]
  heartbeats: [sensor_poller, servo_driver, estimator, controller]   # the robot's nodes' heartbeats, as robot_node_<name> there
  heartbeat_s: 0.2
