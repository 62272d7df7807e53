"""The camera tracker: a constant-acceleration Kalman filter per LED (filterpy), run at the filter rate from
the camera's frames, and the ``robot_state`` record it makes.

Per LED the state is position, velocity and acceleration along each world axis (9 numbers, ordered
x, ẋ, ẍ, y, ẏ, ÿ, z, ż, z̈), driven by white jerk of spectral density q (``filter.jerk_psd_m2_per_s5``).
``predict(t)`` advances every filter to ``t`` (the filter rate, between frames); ``add_frame`` detects the
LEDs, deprojects them with the depth and the calibration, predicts to the frame's time and updates each
filter with its LED's position (covariance from the centroid and depth errors, ``deproject``). An LED the
frame does not show is predicted only: its covariance grows with the process noise; after
``filter.max_coast_s`` without a measurement it is invalid until seen again, and then starts afresh. Seen
again sooner, its velocity and acceleration uncertainty is raised back to at least the start's (the motion
while hidden is unknown beyond the model) and the measurement is taken as it is. Otherwise a measurement
whose normalised innovation squared exceeds ``filter.gate_nis`` is rejected (a reflection, another object of
that colour), unless ``filter.max_rejections`` come in a row: then the filter restarts on the measurements.
A blob smaller than ``detection.min_visible_fraction`` of the LED's disk at its depth (mostly hidden behind a
leg) is not used; a partly hidden one's centroid error grows with the hidden part.

What the record holds: the pelvis (position, velocity, acceleration, covariances) and the foot tips, each
being its LED minus its mounting offset (the offset taken in the world frame: exact for the pelvis LED on the
pitch axis, within |offset|·sin(tilt) for the feet). Orientation, balloon, joints and contacts are invalid:
three points do not give them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

from ballu_rt.estimation.camera.deproject import (
    camera_to_world,
    covariance_to_world,
    led_centre_camera,
    measurement_covariance_camera,
    visible_fraction,
)
from ballu_rt.estimation.camera.detect import Blob, LedDetector
from ballu_rt.estimation.camera.frames import Frame
from ballu_rt.estimation.camera.rig import FilterConfig, Rig
from ballu_rt.state.record import SOURCE_CAMERA

POS = [0, 3, 6]   # the positions in the 9-state (order_by_dim)
VEL = [1, 4, 7]
ACC = [2, 5, 8]


def transition(dt_s: float) -> np.ndarray:
    """The constant-acceleration state transition over ``dt_s`` (9×9, per axis [[1, dt, dt²/2], [0, 1, dt],
    [0, 0, 1]])."""
    one = np.array([[1.0, dt_s, 0.5 * dt_s * dt_s], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])
    return np.kron(np.eye(3), one)


def process_noise(dt_s: float, jerk_psd: float) -> np.ndarray:
    """The discrete process noise of white jerk with spectral density ``jerk_psd`` over ``dt_s`` (9×9)."""
    return Q_continuous_white_noise(dim=3, dt=dt_s, spectral_density=jerk_psd, block_size=3)


@dataclass
class LedTrack:
    """One LED's filter and bookkeeping (times in the clock's nanoseconds)."""
    cfg: FilterConfig
    kf: KalmanFilter = field(init=False)
    t_ns: int | None = None          # the filter's time; None before the first measurement
    seen_ns: int | None = None       # the last accepted measurement
    rejections: int = 0
    missed: int = 0                  # frames in a row that did not show the LED
    last_nis: float = math.nan

    def __post_init__(self) -> None:
        self.kf = KalmanFilter(dim_x=9, dim_z=3)
        self.kf.H = np.zeros((3, 9))
        self.kf.H[[0, 1, 2], POS] = 1.0

    @property
    def started(self) -> bool:
        return self.t_ns is not None

    def start(self, z: np.ndarray, r: np.ndarray, t_ns: int) -> None:
        kf, c = self.kf, self.cfg
        kf.x = np.zeros((9, 1))
        kf.x[POS, 0] = z
        kf.P = np.zeros((9, 9))
        kf.P[np.ix_(POS, POS)] = r
        kf.P[VEL, VEL] = c.initial_vel_std_m_per_s ** 2
        kf.P[ACC, ACC] = c.initial_acc_std_m_per_s2 ** 2
        self.t_ns = self.seen_ns = t_ns
        self.rejections = self.missed = 0

    def predict(self, t_ns: int) -> None:
        """Advance to ``t_ns`` (no-op before the start or for a time not after the filter's)."""
        if self.t_ns is None or t_ns <= self.t_ns:
            return
        dt = (t_ns - self.t_ns) * 1e-9
        self.kf.predict(F=transition(dt), Q=process_noise(dt, self.cfg.jerk_psd_m2_per_s5))
        self.t_ns = t_ns

    def miss(self, t_ns: int) -> None:
        """A frame at ``t_ns`` that did not show the LED: predict only."""
        self.predict(t_ns)
        self.missed += 1

    def update(self, z: np.ndarray, r: np.ndarray, t_ns: int) -> bool:
        """Predict to ``t_ns`` and fuse the position ``z`` (covariance ``r``); False if the gate rejected
        it."""
        if self.t_ns is None or not self.valid(t_ns):
            self.start(z, r, t_ns)  # first seen, or seen again after giving up: what it did meanwhile is lost
            return True
        self.predict(t_ns)
        kf = self.kf
        reacquired = self.missed > 0
        if reacquired:
            # Seen again after frames without it: the extrapolated velocity and acceleration are no basis to
            # judge it by (a foot that landed while hidden stopped; the model kept it going), so their
            # uncertainty goes back to at least the start's, and the gate is not applied.
            c = self.cfg
            for idx, std in ((VEL, c.initial_vel_std_m_per_s), (ACC, c.initial_acc_std_m_per_s2)):
                for i in idx:
                    kf.P[i, i] = max(kf.P[i, i], std * std)
        y = z.reshape(3, 1) - kf.H @ kf.x
        s = kf.H @ kf.P @ kf.H.T + r
        self.last_nis = float((y.T @ np.linalg.solve(s, y)).item())
        if self.last_nis > self.cfg.gate_nis and not reacquired:
            self.rejections += 1
            if self.rejections < self.cfg.max_rejections:
                return False
            self.start(z, r, t_ns)  # the filter lost the LED: start again on what the camera sees
            return True
        kf.update(z.reshape(3, 1), R=r)
        self.seen_ns = t_ns
        self.rejections = self.missed = 0
        return True

    def valid(self, t_ns: int) -> bool:
        return self.seen_ns is not None and (t_ns - self.seen_ns) * 1e-9 <= self.cfg.max_coast_s

    @property
    def position(self) -> np.ndarray:
        return self.kf.x[POS, 0].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.kf.x[VEL, 0].copy()

    @property
    def acceleration(self) -> np.ndarray:
        return self.kf.x[ACC, 0].copy()

    def cov(self, idx: list[int]) -> np.ndarray:
        return self.kf.P[np.ix_(idx, idx)].copy()


@dataclass(frozen=True)
class Measurement:
    """One LED in one frame, in the world frame."""
    blob: Blob
    position_m: np.ndarray
    cov_m2: np.ndarray
    accepted: bool


class CameraTracker:
    """The three LEDs' filters, fed by frames, read out as a ``robot_state`` record."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.detector = LedDetector(rig.leds, rig.detection)
        self.tracks = {led.name: LedTrack(rig.filter) for led in rig.leds}
        self.offsets = {led.name: led.offset_m for led in rig.leds}

    def measure(self, blobs: dict[str, Blob]) -> dict[str, tuple[Blob, np.ndarray, np.ndarray]]:
        """World positions and covariances of the blobs that have a depth."""
        k, cal, noise = self.rig.camera.intrinsics, self.rig.calibration, self.rig.depth_noise
        out = {}
        for name, blob in blobs.items():
            if not math.isfinite(blob.depth_m):
                continue  # seen, but no depth anywhere in the blob: no 3D position
            radius = self.rig.led(name).radius_m
            p_cam = led_centre_camera(blob, radius, k)
            visible = visible_fraction(blob, radius, p_cam, k)
            if visible < self.rig.detection.min_visible_fraction:
                continue  # mostly hidden: its centroid says little about the centre
            # a partly hidden disc's centroid is off towards its visible part by up to about its radius
            radius_px = math.sqrt(k.fx_px * k.fy_px) * radius / float(p_cam[2])
            hidden_std = max(0.0, 1.0 - visible) * radius_px
            centroid_std = math.hypot(self.rig.detection.centroid_std_px, hidden_std)
            cov_cam = measurement_covariance_camera(p_cam, blob, k, noise, centroid_std)
            out[name] = (blob, camera_to_world(p_cam, cal), covariance_to_world(cov_cam, cal))
        return out

    def update(self, measured: dict[str, tuple[Blob, np.ndarray, np.ndarray]], t_ns: int
               ) -> dict[str, Measurement]:
        """Fuse one frame's measurements (taken at ``t_ns``); every filter is predicted to ``t_ns``."""
        out = {}
        for name, track in self.tracks.items():
            if name in measured:
                blob, z, r = measured[name]
                out[name] = Measurement(blob, z, r, track.update(z, r, t_ns))
            else:
                track.miss(t_ns)
        return out

    def add_frame(self, frame: Frame) -> dict[str, Measurement]:
        """Detect, deproject and fuse one frame."""
        return self.update(self.measure(self.detector.detect(frame)), frame.t_ns)

    def predict(self, t_ns: int) -> None:
        for track in self.tracks.values():
            track.predict(t_ns)

    def valid(self, t_ns: int) -> dict[str, bool]:
        return {name: track.valid(t_ns) for name, track in self.tracks.items()}

    def fill_record(self, rec: np.ndarray, t_ns: int) -> np.ndarray:
        """Write the ``robot_state`` record ``rec`` for ``t_ns`` (the filters predicted there first)."""
        self.predict(t_ns)
        rec[...] = np.zeros((), rec.dtype)
        rec["t_ns"] = t_ns
        rec["source"] = SOURCE_CAMERA
        rec["pelvis_quat_wxyz"] = (1.0, 0.0, 0.0, 0.0)
        pelvis = self.tracks["pelvis"]
        if pelvis.valid(t_ns):
            rec["pelvis_valid"] = True
            rec["pelvis_pos_m"] = pelvis.position - self.offsets["pelvis"]
            rec["pelvis_vel_m_per_s"] = pelvis.velocity
            rec["pelvis_acc_m_per_s2"] = pelvis.acceleration
            rec["pelvis_pos_cov_m2"] = pelvis.cov(POS)
            rec["pelvis_vel_cov_m2_per_s2"] = pelvis.cov(VEL)
        feet = (self.tracks["left_foot"], self.tracks["right_foot"])
        if all(f.valid(t_ns) for f in feet):
            rec["feet_valid"] = True
            rec["foot_pos_m"] = [f.position - self.offsets[name]
                                 for f, name in zip(feet, ("left_foot", "right_foot"), strict=True)]
        return rec
