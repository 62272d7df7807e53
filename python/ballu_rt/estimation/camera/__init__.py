"""The off-board camera LED tracker of BALLU2's hardware test (dissertation §4.5.2).

An RGB-D camera watches three LEDs of distinct colours (pelvis, left foot, right foot). Per frame:
``detect`` finds each LED in the colour image (HSV thresholds, morphology, contours, sub-pixel centroids)
and its depth (the median of the valid depth in the blob); ``deproject`` turns pixel + depth into camera and
then world coordinates (intrinsics, calibration); ``tracker`` filters each LED with a constant-acceleration
Kalman filter at 100 Hz from 60 Hz frames and fills the ``robot_state`` record. ``rig`` reads the camera
rig's configuration (config/cameras/*.yaml), ``frames`` is the frame-source interface (MuJoCo's renderer in
``ballu_rt.sim.camera``; a RealSense would be another source).

Off-board only: ``detect`` imports OpenCV, ``tracker`` filterpy (the ``offboard`` extra); the rest is numpy.
"""
