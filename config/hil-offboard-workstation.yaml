# The off-board architecture (Fig. 2.15) in hardware-in-the-loop, workstation half: the sync daemon mirrors the
# robot's sensors into this namespace, the estimator here makes the state from them, the controller's knee
# commands go back down; the logger records the robot's sensors as they arrive. The robot half and how to run both: config/hil-offboard-robot.yaml.
namespace: hil_ws
channels: channels.yaml
clock: wall
run_dir: out/hil-offboard/workstation
defaults:
  restart: {policy: on-failure, backoff_s: 0.5, backoff_max_s: 5.0, max_restarts: 5, window_s: 60}
  stop_timeout_s: 5.0
external_writers: [teleop]
processes:
  sync:
    module: ballu_rt.nodes.syncd
    args: [--from, "{launch_file}"]   # the sync: section below
    reads: [knee_cmd]
    writes: [imu, tof, joint_enc, servo_cmd, sensor_health, sim_truth, sim_info, link, robot_events]
  logger:
    module: ballu_rt.nodes.logger
    rate_hz: 50
    args: [--out, "{run_dir}/log"]
    reads: [imu, tof, joint_enc, servo_cmd, sensor_health, state, sim_truth, sim_info, knee_cmd, link, events,
            robot_events,
            robot_node_sensor_poller, robot_node_servo_driver, robot_node_sim_bridge]
  estimator:                      # on the workstation, on the robot's mirrored samples (Fig. 2.15)
    module: ballu_rt.nodes.estimator
    rate_hz: 100
    args: [--robot, ballu2]
    reads: [imu, tof, joint_enc, knee_cmd]
    writes: [state]
    after: [sync]
  controller:
    module: ballu_rt.nodes.controller
    rate_hz: 100
    args: [--robot, ballu2]
    reads: [state, teleop]
    writes: [knee_cmd]
    after: [sync]
after_stop:
  - module: ballu_rt.cli
    args: [log, plot, "{run_dir}/log", --out, "{run_dir}/plots"]

# What the sync daemon mirrors (ballu_rt.sync.config; the robot's half and the workstation's list the same).
sync:
  role: workstation
  connect: 127.0.0.1:7447
  key_file: ~/.config/ballu-rt/sync.key   # `ballu-rt sync keygen --out ~/.config/ballu-rt/sync.key`
  up: [imu, tof, joint_enc, servo_cmd, sensor_health, sim_truth, sim_info, {events: robot_events}]
  down: [knee_cmd]
  heartbeats: [sensor_poller, servo_driver, sim_bridge]   # the robot's nodes' heartbeats, here as robot_node_<name>
  heartbeat_s: 0.1
