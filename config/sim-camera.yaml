# BALLU2 walking on the camera tracker's state (dissertation §4.5.2): the simulator, the off-board camera LED
# tracker writing `state` (it renders the rig's RGB-D camera from the bridge's sim_qpos, detects the three
# LEDs with OpenCV, filters them with a constant-acceleration Kalman filter: config/cameras/ballu2-d435i.yaml)
# and the data-driven controller reading that state. The bridge writes its truth on `sim_truth` only.
#
#   ballu-rt up config/sim-camera.yaml --duration 40
#
# Lockstep: the bridge publishes tick t, the tracker computes the state of t (rendering a frame when one is
# due, 60 Hz), the controller (--tick-after camera_tracker) reads it and commands, the logger logs the tick.
# Rendering makes this about 3× slower than sim-data-driven.yaml. For the pattern generator instead (it needs
# no state), drop the controller's --controller ... arguments.
namespace: sim
channels: channels.yaml
clock: sim
run_dir: out/sim-camera
defaults:
  restart: {policy: on-failure, backoff_s: 0.5, backoff_max_s: 5.0, max_restarts: 5, window_s: 60}
  stop_timeout_s: 5.0
external_writers: [teleop]      # written by a hand-started teleop node, if any
processes:
  logger:
    module: ballu_rt.nodes.logger
    args: [--tick-after, controller, --out, "{run_dir}/log"]
    reads: [clock, state, sim_truth, sim_forces, knee_cmd, imu, joint_enc, tof, sim_qpos, sim_info, events]
  camera_tracker:
    module: ballu_rt.nodes.camera_tracker
    args: [--rig, ballu2-d435i, --seed, "0"]
    reads: [sim_qpos, sim_info, knee_cmd]
    writes: [state]
    env: {MUJOCO_GL: egl}
  controller:
    module: ballu_rt.nodes.controller
    rate_hz: 100
    args: [--robot, ballu2, --controller, data-driven, --model, "{config_dir}/controllers/ballu2-2d.npz",
           --speed, "0.18", --speed-trim-gain, "0.5", --tick-after, camera_tracker]
    reads: [state, teleop]
    writes: [knee_cmd]
  sim_bridge:
    module: ballu_rt.nodes.sim_bridge
    after: [logger, camera_tracker, controller]
    clock: wall                 # it makes the clock
    args: [--robot, ballu2, --mode, "2d", --seed, "0"]
    lockstep_with: [camera_tracker, controller, logger]   # each tick waits for their acknowledgement
    reads: [knee_cmd]
    writes: [clock, imu, joint_enc, tof, sim_truth, sim_forces, sim_qpos, sim_info]
    required: true              # when the simulation ends (its duration), the run ends
after_stop:
  - module: ballu_rt.cli
    args: [log, plot, "{run_dir}/log", --out, "{run_dir}/plots", --video]
