# On the robot (Raspberry Pi Zero 2 W), run by deploy/ballu-rt.service: the on-board architecture of Fig. 2.16.
#
#   ballu-rt up /etc/ballu-rt/onboard.yaml       # what the systemd unit runs
#
# Today it runs the controller on wall time at 100 Hz (real time priority where permitted). The sensor
# poller, the servo driver (C++, bus channels imu/tof/joint_enc and servo_cmd), the estimator (state) and the
# sync daemon that mirrors the bus to the workstation are separate issues: until they land, the channels they
# will write are declared external (a hand-started driver or a test tool may write them).
namespace: robot
channels: channels.yaml
clock: wall
run_dir: out/robot
defaults:
  restart: {policy: always, backoff_s: 0.2, backoff_max_s: 5.0, max_restarts: 10, window_s: 60}
  stop_timeout_s: 3.0
external_writers: [imu, tof, joint_enc, servo_cmd, state, teleop]
processes:
  controller:
    module: ballu_rt.nodes.controller
    rate_hz: 100
    args: [--robot, ballu3]
    reads: [state, teleop]
    writes: [knee_cmd]
    rt_priority: 50               # SCHED_FIFO when permitted (the unit sets LimitRTPRIO=90), else a warning
    watchdog_s: 1.0               # a controller that stops beating is killed and restarted
