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
    """Something that captures frames with known intrinsics: the tracker needs nothing else of a camera."""

    intrinsics: Intrinsics

    def capture(self, t_ns: int) -> Frame:
        """The frame for the instant ``t_ns`` (a simulator renders that instant; a live camera returns its
        newest frame, stamped with its own capture time)."""
        ...
