# The off-board architecture (Fig. 2.15) in hardware-in-the-loop, robot half: the simulated robot with its
# on-board drivers (the sensor poller on emulated chips, the servo driver and its watchdog) and the sync daemon,
# which sends the sensors (and, for comparison, the simulator's truth) to the workstation and receives the knee commands. The other half is
# config/hil-offboard-workstation.yaml (the controller and the logger); both run here, over loopback:
#
#   ballu-rt sync keygen --out ~/.config/ballu-rt/sync.key         # once: the link's key
#   ballu-rt up config/hil-offboard-robot.yaml --duration 30 &     # namespace hil_robot
#   ballu-rt up config/hil-offboard-workstation.yaml --duration 30 # namespace hil_ws
#
# A lost link means no fresh knee_cmd here: the servo driver's watchdog puts the knees in the safe state.
namespace: hil_robot
channels: channels.yaml
clock: wall
run_dir: out/hil-offboard/robot
defaults:
  restart: {policy: on-failure, backoff_s: 0.5, backoff_max_s: 5.0, max_restarts: 5, window_s: 60}
  stop_timeout_s: 5.0
processes:
  sync:
    module: ballu_rt.nodes.syncd
    args: [--from, "{launch_file}"]   # the sync: section below
    reads: [imu, tof, joint_enc, servo_cmd, sensor_health, sim_truth, sim_info, events]
    writes: [knee_cmd, link]
  sensor_poller:
    module: ballu_rt.nodes.sensor_poller
    args: [--robot, ballu2, --i2c, emulated]
    reads: [hil_sensors]
    writes: [imu, tof, joint_enc, sensor_health]
    rt_priority: 60
  servo_driver:
    module: ballu_rt.nodes.servo_driver
    args: [--robot, ballu2, --pwm, fake]
    reads: [knee_cmd]
    writes: [servo_cmd]
    rt_priority: 70
  sim_bridge:
    module: ballu_rt.nodes.sim_bridge
    after: [sensor_poller, servo_driver, sync]
    args: [--robot, ballu2, --mode, "2d", --seed, "0", --realtime, --servo-input, servo_cmd]
    reads: [servo_cmd]
    writes: [clock, hil_sensors, sim_truth, sim_forces, sim_qpos, sim_info]
    required: true

# What the sync daemon mirrors (ballu_rt.sync.config; the robot's half and the workstation's list the same).
sync:
  role: robot
  listen: 127.0.0.1:7447
  key_file: ~/.config/ballu-rt/sync.key   # `ballu-rt sync keygen --out ~/.config/ballu-rt/sync.key`
  up: [imu, tof, joint_enc, servo_cmd, sensor_health, sim_truth, sim_info, {events: robot_events}]
  down: [knee_cmd]
  heartbeats: [sensor_poller, servo_driver, sim_bridge]   # the robot's nodes' heartbeats, as robot_node_<name> there
  heartbeat_s: 0.1
