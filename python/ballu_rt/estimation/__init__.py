"""State estimators: the on-board filters (IMU, ToF, encoders) and the off-board camera tracker
(``camera``)."""
