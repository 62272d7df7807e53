# On the workstation: the off-board architecture of Fig. 2.15 — the controller and the logger run here, the
# robot (or a simulator) provides the sensors and applies the commands.
#
#   ballu-rt up config/offboard.yaml
#
# The robot's channels reach this bus through the sync daemon (a separate issue); until it lands they are
# declared external. The logger records everything (logging is off-board in the dissertation's design too).
namespace: offboard
channels: channels.yaml
clock: wall
run_dir: out/offboard
defaults:
  restart: {policy: on-failure, backoff_s: 0.5, backoff_max_s: 5.0, max_restarts: 5, window_s: 60}
external_writers: [imu, tof, joint_enc, servo_cmd, state, teleop]
processes:
  logger:
    module: ballu_rt.nodes.logger
    rate_hz: 50
    args: [--out, "{run_dir}/log", --rotate-s, "600"]
    reads: [knee_cmd, state, imu, tof, joint_enc, servo_cmd, teleop]
  controller:
    module: ballu_rt.nodes.controller
    rate_hz: 100
    args: [--robot, ballu2]
    reads: [state, teleop]
    writes: [knee_cmd]
    after: [logger]
after_stop:
  - module: ballu_rt.cli
    args: [log, plot, "{run_dir}/log", --out, "{run_dir}/plots"]
