"""State estimators: sources of the ``state`` record (``ballu_rt.state``) other than the simulator's truth.

- on board (numpy and filterpy only: they run on the Pi): ``onboard.OnboardEstimator`` (§2.3.4, Fig. 2.18)
  from ``orientation`` (the complementary filter), ``pelvis_kf`` (the Kalman filter on the accelerometer, the
  tilt-corrected ToF ranges and the leg odometry) and ``legs`` (feet, contacts and odometry from the
  encoders, Appendix A.2); run by ``ballu_rt.nodes.estimator``;
- off board: the camera LED tracker (``camera``: OpenCV and filterpy, the rig file ``config/cameras/``).

This file imports nothing, so that importing one estimator never loads another's dependencies.
"""
