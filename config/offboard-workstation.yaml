# On the workstation: the off-board architecture of Fig. 2.15, workstation half. The robot's sensors arrive
# through the sync daemon; the state source, the controller and the logger run here, and the knee commands go
# back down: the estimator (ballu_rt.nodes.estimator, the on-board one run here on the mirrored samples)
# writes `state`. The robot half is config/offboard-robot.yaml.
#
#   ballu-rt attach ballu3.local --config offboard-workstation.yaml   # HOST replaces sync.connect below
#   ballu-rt up config/offboard-workstation.yaml                       # or as it is (robot.local)
#
# The key: ~/.config/ballu-rt/sync.key, a copy of the robot's /etc/ballu-rt/sync.key (mode 0600).
namespace: ws
channels: channels.yaml
clock: wall
run_dir: out/offboard
defaults:
  restart: {policy: on-failure, backoff_s: 0.5, backoff_max_s: 5.0, max_restarts: 5, window_s: 60}
  stop_timeout_s: 5.0
external_writers: [teleop]         # the operator's commands (ballu_rt.nodes.teleop, a script)
processes:
  sync:
    module: ballu_rt.nodes.syncd
    args: [--from, "{launch_file}"]   # the sync: section below
    reads: [knee_cmd, teleop]
    writes: [imu, tof, joint_enc, servo_cmd, sensor_health, link, robot_events]
  logger:
    module: ballu_rt.nodes.logger
    rate_hz: 50
    args: [--out, "{run_dir}/log", --rotate-s, "600"]
    reads: [imu, tof, joint_enc, servo_cmd, sensor_health, knee_cmd, state, teleop, link, events, robot_events,
            robot_node_sensor_poller, robot_node_servo_driver]
    after: [sync]
  estimator:
    module: ballu_rt.nodes.estimator
    rate_hz: 100
    args: [--robot, ballu3]
    reads: [imu, tof, joint_enc, knee_cmd]
    writes: [state]
    after: [sync]
  controller:
    module: ballu_rt.nodes.controller
    rate_hz: 100
    args: [--robot, ballu3]
    reads: [state, teleop]
    writes: [knee_cmd]
    after: [sync]
after_stop:
  - module: ballu_rt.cli
    args: [log, plot, "{run_dir}/log", --out, "{run_dir}/plots"]

# What the sync daemon mirrors (ballu_rt.sync.config); config/offboard-robot.yaml lists the same.
sync:
  role: workstation
  connect: robot.local:7447
  key_file: ~/.config/ballu-rt/sync.key
  up: [imu, tof, joint_enc, servo_cmd, sensor_health, {events: robot_events}]
  down: [knee_cmd, teleop]
  heartbeats: [sensor_poller, servo_driver]   # the robot's nodes' heartbeats, here as robot_node_<name>
  heartbeat_s: 0.1
