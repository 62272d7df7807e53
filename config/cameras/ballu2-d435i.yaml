# The camera rig of BALLU2's hardware test (dissertation §4.5.2): an Intel RealSense D435i beside the walkway
# watching three LEDs of distinct colours (pelvis, left foot, right foot); OpenCV finds them in the colour
# frame, the depth frame (aligned to the colour frame) places them in 3D, and a constant-acceleration Kalman
# filter per LED (capture 60 Hz, filter 100 Hz) gives positions and velocities to the controller.
#
# Read by ballu_rt.estimation.camera.rig (every key is checked; unknown keys are errors). In simulation
# ballu_rt.sim.camera adds the LEDs and the camera to the MuJoCo model and renders the frames
# (config/sim-camera.yaml). World frame: the simulator's (x forward along the walkway at reset, z up).
# Units are in the key names; pixel coordinates are OpenCV's (the centre of the top-left pixel is (0, 0)).

camera:
  width_px: 848                      # D435i colour stream at 60 fps: 848×480 (datasheet, colour stream modes)
  height_px: 480
  fx_px: 612.0                       # D435i colour: 69° horizontal FOV (datasheet) → 424 / tan(34.5°) at 848 px
  fy_px: 612.0                       # square pixels
  cx_px: 423.5                       # principal point at the image centre (a calibrated unit is within a few px)
  cy_px: 239.5
  frame_rate_hz: 60.0                # §4.5.2: capture at 60 Hz
  position_m: [2.0, -3.6, 1.1]       # estimated: on a tripod 3.6 m beside the walkway, above the pelvis, so the
                                     # far foot's LED shows above the near one; it sees x = −0.5 … 4.5 m at the
                                     # robot's plane: the first 30 s of a walk from x = 0 (40 s walk out of view)
  look_at_m: [2.0, 0.0, 0.3]         # the middle of that stretch, between the feet and the pelvis
  depth_min_m: 0.28                  # D435i minimum depth at 848×480 (datasheet: ~0.28 m)
  depth_max_m: 10.0                  # D435i ideal range (datasheet: 0.3–3 m ideal, up to ~10 m)

depth_noise:                         # stereo depth error σ_z = z² · subpixel / (focal · baseline) (datasheet §4)
  baseline_m: 0.050                  # D435i stereo baseline (datasheet)
  depth_focal_px: 430.0              # D435i depth imager at 848×480: 87° horizontal FOV → 424 / tan(43.5°) ≈ 447;
                                     # 430 with the usual calibrated values
  subpixel_rms_px: 0.08              # datasheet: subpixel RMS 0.08 (typical, well-textured scene)
  invalid_fraction: 0.02             # estimated: share of pixels without depth (holes), set to 0
  depth_unit_m: 0.001                # Z16 depth unit (the default depth scale)

calibration:                         # the world ← camera transform the tracker uses: the rig's pose plus an error
  position_error_m: [0.0, 0.0, 0.0]  # (simulation: 0, the calibration is exact; set to study its effect)
  rotation_error_rad: [0.0, 0.0, 0.0]  # a rotation vector, applied in the camera frame

leds:                                # each a diffuser sphere on a site of the model, offset in that body's frame
  pelvis:                            # drawn only (MuJoCo sites: no mass, no contact); their weight is part of the
    site: pelvis_center              # robot file's masses, as the LEDs were part of the robot that was weighed
    offset_m: [0.0, -0.11, 0.0]      # at the end of the pelvis tube facing the camera, beyond the hip (the tube
                                     # would hide a centred LED); along the pitch axis, so pitch does not move it
    radius_m: 0.02                   # estimated: an LED in a 40 mm table-tennis ball
    rgb: [0.0, 1.0, 0.0]             # green
  left_foot:
    site: left_foot_tip
    offset_m: [0.0, 0.0, 0.016]      # just above the tip, so the floor does not hide its lower half
    radius_m: 0.015                  # estimated: a 30 mm diffuser ball
    rgb: [1.0, 0.0, 1.0]             # magenta
  right_foot:
    site: right_foot_tip
    offset_m: [0.0, 0.0, 0.016]
    radius_m: 0.015
    rgb: [0.0, 1.0, 1.0]             # cyan

detection:                           # HSV thresholds from each LED's colour (OpenCV: hue 0–180, S and V 0–255)
  hue_tolerance_deg: 20.0            # ± around the LED's hue (the scene: grey floor, orange legs, blue pelvis tube)
  min_saturation: 100
  min_value: 120
  morph_kernel_px: 3                 # opening (speckle) then closing (holes); 1 turns morphology off
  min_area_px: 3                     # smaller blobs are noise
  min_visible_fraction: 0.4          # a blob smaller than this share of the LED's disk at its depth is not used
  centroid_std_px: 0.3               # the centroid's error, for the measurement covariance

filter:                              # constant-acceleration Kalman filter per LED (filterpy), world frame
  rate_hz: 100.0                     # §4.5.2: filtering at 100 Hz
  jerk_psd_m2_per_s5: 20.0           # white-jerk spectral density (the CA model's process noise): tuned on a
                                     # 12 s simulated walk, 2–300 tried: the pelvis velocity error is flat at
                                     # 24–25 mm/s RMS over 10–40 (29 at 2, 35 at 300), the foot x error falls to 7 mm
                                     # at 100; 20 balances both
  initial_vel_std_m_per_s: 1.5          # a swinging foot moves at up to ~1.5 m/s
  initial_acc_std_m_per_s2: 20.0
  max_coast_s: 0.2                   # an LED unseen this long (12 frames) is invalid until it is seen again
  gate_nis: 16.27                    # χ²(3) at 99.9 %: a measurement this far off the prediction is rejected
  max_rejections: 6                  # ... unless this many in a row: then the filter restarts on the measurement
