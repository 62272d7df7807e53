"""One RGB-D frame and the interface of whatever produces them (MuJoCo's renderer in simulation,
``ballu_rt.sim.camera.MujocoCamera``; a RealSense pipeline on the hardware). numpy only."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ballu_rt.estimation.camera.rig import Intrinsics


@dataclass(frozen=True)
class Frame:
    """A colour frame with the depth aligned to it, captured at ``t_ns`` (the clock's time base).

    ``rgb``: H×W×3 uint8. ``depth_m``: H×W float32, metres along the optical axis (z), 0 where the camera
    measured no depth (as a RealSense's Z16 frame times its depth scale).
    """
    t_ns: int
    rgb: np.ndarray
    depth_m: np.ndarray


class FrameSource(Protocol):
    """Something that captures frames with known intrinsics: the tracker needs nothing else of a camera.

    In simulation: ``ballu_rt.nodes.camera_tracker``'s source renders the simulator's newest joint positions
    with ``ballu_rt.sim.camera.MujocoCamera``. A RealSense (``pyrealsense2``) would return its newest
    colour frame with the depth aligned to it (``rs.align``), times the depth scale, stamped with its capture
    time on the clock's time base.
    """

    intrinsics: Intrinsics

    def capture(self, t_ns: int) -> Frame | None:
        """The newest frame captured at or before ``t_ns``, if there is one not returned before."""
        ...
