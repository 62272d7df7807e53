# On the robot (Raspberry Pi Zero 2 W): the off-board architecture of Fig. 2.15, robot half. The robot reads its
# sensors and drives its servos; the state source, the controller and the logger run on the workstation
# (config/offboard-workstation.yaml), reached through the sync daemon over WiFi.
#
#   ballu-rt up --host ballu3.local offboard-robot.yaml     # from the workstation, through the robot's agent
#   ballu-rt up /etc/ballu-rt/offboard-robot.yaml           # or on the robot itself
#   ballu-rt attach ballu3.local --config offboard-workstation.yaml   # then the workstation half
#
# The link is authenticated and encrypted with the pre-shared key /etc/ballu-rt/sync.key (mode 0600, owned by
# the service's user: `sudo deploy/install.sh --keygen` makes it; copy it to the workstation's
# ~/.config/ballu-rt/sync.key). A lost link means no fresh knee_cmd: the servo driver's watchdog puts the knees
# in the safe state within hardware.servo_watchdog_s, and the robot walks on when the link comes back.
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
    reads: [imu, tof, joint_enc, servo_cmd, sensor_health, events]
    writes: [knee_cmd, teleop, link]
    rt_priority: 40
  sensor_poller:
    module: ballu_rt.nodes.sensor_poller
    args: [--robot, ballu3]
    writes: [imu, tof, joint_enc, sensor_health]
    rt_priority: 60
    watchdog_s: 1.0
  servo_driver:
    module: ballu_rt.nodes.servo_driver
    args: [--robot, ballu3]         # hardware.servo_output: sysfs (or pca9685)
    reads: [knee_cmd]
    writes: [servo_cmd]
    rt_priority: 70
    watchdog_s: 1.0

# What the sync daemon mirrors (ballu_rt.sync.config); config/offboard-workstation.yaml lists the same.
sync:
  role: robot
  listen: 0.0.0.0:7447
  key_file: /etc/ballu-rt/sync.key
  up: [imu, tof, joint_enc, servo_cmd, sensor_health, {events: robot_events}]
  down: [knee_cmd, teleop]
  heartbeats: [sensor_poller, servo_driver]   # the robot's nodes' heartbeats, as robot_node_<name> there
  heartbeat_s: 0.1                  # the link is lost after 0.5 s of silence
