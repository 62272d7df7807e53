"""ballu-rt: runtime, simulator and data-driven controller for BALLU.

Subpackages are imported on demand so that the robot, which has no torch or MuJoCo, can import what it needs.
"""

__version__ = "0.1.0"
