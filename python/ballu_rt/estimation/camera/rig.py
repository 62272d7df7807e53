"""The camera rig's configuration (config/cameras/*.yaml): the camera (intrinsics, pose, range), its depth
noise, the calibration the tracker uses, the LEDs, the detection thresholds and the filter's settings.

    rig = load_rig("ballu2-d435i")          # a name in config/cameras/, or a path

Every key is checked (unknown or missing keys are ConfigErrors naming file, line and key). numpy only.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ballu_rt.config.located_yaml import LocatedDict, load_yaml
from ballu_rt.config.paths import resolve_config_path
from ballu_rt.errors import ConfigError

DEFAULT_RIG = "ballu2-d435i"
LED_NAMES = ("pelvis", "left_foot", "right_foot")
"""The three LEDs of §4.5.2, in the order the tracker keeps them."""


@dataclass(frozen=True)
class Intrinsics:
    """The pinhole model of the colour stream (depth aligned to it), OpenCV pixel convention."""
    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float


@dataclass(frozen=True)
class CameraConfig:
    intrinsics: Intrinsics
    frame_rate_hz: float
    position_m: np.ndarray          # camera centre, world frame
    look_at_m: np.ndarray
    depth_min_m: float
    depth_max_m: float

    @property
    def world_from_camera(self) -> np.ndarray:
        """The rotation (3×3) from the OpenCV camera frame (x right, y down, z forward) to the world frame."""
        return look_at_rotation(self.position_m, self.look_at_m)


@dataclass(frozen=True)
class DepthNoise:
    baseline_m: float
    depth_focal_px: float
    subpixel_rms_px: float
    invalid_fraction: float
    depth_unit_m: float

    def std_m(self, depth_m: np.ndarray | float) -> np.ndarray | float:
        """The stereo depth error σ_z = z² · subpixel / (focal · baseline), metres."""
        return np.square(depth_m) * self.subpixel_rms_px / (self.depth_focal_px * self.baseline_m)


@dataclass(frozen=True)
class Calibration:
    """The extrinsics the tracker believes: world ← camera (rotation, camera centre)."""
    rotation: np.ndarray
    position_m: np.ndarray


@dataclass(frozen=True)
class Led:
    name: str
    site: str
    offset_m: np.ndarray
    radius_m: float
    rgb: tuple[float, float, float]

    @property
    def hue_deg(self) -> float:
        """The colour's hue, 0–360°."""
        import colorsys

        return colorsys.rgb_to_hsv(*self.rgb)[0] * 360.0


@dataclass(frozen=True)
class DetectionConfig:
    hue_tolerance_deg: float
    min_saturation: int
    min_value: int
    morph_kernel_px: int
    min_area_px: int
    min_visible_fraction: float
    centroid_std_px: float


@dataclass(frozen=True)
class FilterConfig:
    rate_hz: float
    jerk_psd_m2_per_s5: float
    initial_vel_std_m_per_s: float
    initial_acc_std_m_per_s2: float
    max_coast_s: float
    gate_nis: float
    max_rejections: int


@dataclass(frozen=True)
class Rig:
    name: str
    camera: CameraConfig
    depth_noise: DepthNoise
    calibration: Calibration
    leds: tuple[Led, ...]
    detection: DetectionConfig
    filter: FilterConfig

    def led(self, name: str) -> Led:
        return next(led for led in self.leds if led.name == name)


def look_at_rotation(position_m: np.ndarray, look_at_m: np.ndarray) -> np.ndarray:
    """world ← camera rotation of a camera at ``position_m`` looking at ``look_at_m``, image x horizontal
    (no roll): columns are the camera's x (right), y (down) and z (forward) axes in the world frame."""
    forward = np.asarray(look_at_m, float) - np.asarray(position_m, float)
    norm = np.linalg.norm(forward)
    if norm == 0.0:
        raise ValueError("the camera looks at its own position")
    forward /= norm
    right = np.cross(forward, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:
        raise ValueError("the camera looks straight up or down: its roll is undefined")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.column_stack([right, down, forward])


def rotation_from_vector(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: the rotation matrix of a rotation vector (axis × angle, radians)."""
    v = np.asarray(rotvec, float)
    angle = float(np.linalg.norm(v))
    if angle == 0.0:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * kx @ kx


# ---- loading -----------------------------------------------------------------------------------------------
def _vector(d: LocatedDict, key: str, n: int = 3) -> np.ndarray:
    value = d.get_typed(key, list)
    if len(value) != n or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
        raise d.error(key, f"expected a list of {n} numbers, got {value!r}")
    out = np.array(value, float)
    if not np.all(np.isfinite(out)):
        raise d.error(key, "expected finite numbers")
    return out


def _positive(d: LocatedDict, key: str, kind: type = float) -> Any:
    value = d.get_typed(key, kind)
    if not value > 0:
        raise d.error(key, f"must be > 0, got {value}")
    return value


def _section(d: LocatedDict, key: str, keys: set[str]) -> LocatedDict:
    s = d.get_typed(key, dict)
    s.check_keys(keys, keys)
    return s


def load_rig(name_or_path: str | os.PathLike[str] = DEFAULT_RIG) -> Rig:
    """The rig of ``name_or_path`` (a name in config/cameras/ or a path), checked."""
    path = resolve_config_path(name_or_path, ".yaml", "camera rig", folder="cameras")
    return parse_rig(load_yaml(path), Path(path).stem)


def parse_rig(doc: Any, name: str = "rig") -> Rig:
    if not isinstance(doc, LocatedDict):
        raise ConfigError("a camera rig file must be a mapping", path=getattr(doc, "path", None))
    sections = {"camera", "depth_noise", "calibration", "leds", "detection", "filter"}
    doc.check_keys(sections, sections)
    c = _section(doc, "camera", {"width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px", "frame_rate_hz",
                                 "position_m", "look_at_m", "depth_min_m", "depth_max_m"})
    intr = Intrinsics(_positive(c, "width_px", int), _positive(c, "height_px", int), _positive(c, "fx_px"),
                      _positive(c, "fy_px"), c.get_typed("cx_px", float), c.get_typed("cy_px", float))
    for key, size in (("cx_px", intr.width_px), ("cy_px", intr.height_px)):
        if not 0.0 <= c[key] <= size - 1:
            raise c.error(key, f"the principal point must be inside the image (0 … {size - 1})")
    camera = CameraConfig(intr, _positive(c, "frame_rate_hz"), _vector(c, "position_m"),
                          _vector(c, "look_at_m"),
                          _positive(c, "depth_min_m"), _positive(c, "depth_max_m"))
    if camera.depth_max_m <= camera.depth_min_m:
        raise c.error("depth_max_m", "must be above depth_min_m")
    try:
        rotation = camera.world_from_camera
    except ValueError as err:
        raise c.error("look_at_m", str(err)) from None
    dn = _section(doc, "depth_noise", {"baseline_m", "depth_focal_px", "subpixel_rms_px", "invalid_fraction",
                                       "depth_unit_m"})
    noise = DepthNoise(_positive(dn, "baseline_m"), _positive(dn, "depth_focal_px"),
                       dn.get_typed("subpixel_rms_px", float), dn.get_typed("invalid_fraction", float),
                       dn.get_typed("depth_unit_m", float))
    if noise.subpixel_rms_px < 0:
        raise dn.error("subpixel_rms_px", "must be ≥ 0")
    if not 0.0 <= noise.invalid_fraction < 1.0:
        raise dn.error("invalid_fraction", "must be in [0, 1)")
    if noise.depth_unit_m < 0:
        raise dn.error("depth_unit_m", "must be ≥ 0 (0: no quantisation)")
    cal = _section(doc, "calibration", {"position_error_m", "rotation_error_rad"})
    calibration = Calibration(rotation @ rotation_from_vector(_vector(cal, "rotation_error_rad")),
                              camera.position_m + _vector(cal, "position_error_m"))
    leds_doc = doc.get_typed("leds", dict)
    leds_doc.check_keys(set(LED_NAMES), set(LED_NAMES))
    leds = []
    for led_name in LED_NAMES:
        e = _section(leds_doc, led_name, {"site", "offset_m", "radius_m", "rgb"})
        rgb = _vector(e, "rgb")
        if not np.all((rgb >= 0) & (rgb <= 1)):
            raise e.error("rgb", "each channel must be in [0, 1]")
        leds.append(Led(led_name, e.get_typed("site", str), _vector(e, "offset_m"), _positive(e, "radius_m"),
                        (float(rgb[0]), float(rgb[1]), float(rgb[2]))))
    det = _section(doc, "detection", {"hue_tolerance_deg", "min_saturation", "min_value", "morph_kernel_px",
                                      "min_area_px", "min_visible_fraction", "centroid_std_px"})
    detection = DetectionConfig(_positive(det, "hue_tolerance_deg"), det.get_typed("min_saturation", int),
                                det.get_typed("min_value", int), _positive(det, "morph_kernel_px", int),
                                _positive(det, "min_area_px", int),
                                det.get_typed("min_visible_fraction", float),
                                _positive(det, "centroid_std_px"))
    if not 0.0 <= detection.min_visible_fraction < 1.0:
        raise det.error("min_visible_fraction", "must be in [0, 1)")
    for key in ("min_saturation", "min_value"):
        if not 0 <= det[key] <= 255:
            raise det.error(key, "must be in 0 … 255")
    hues = [led.hue_deg for led in leds]
    for i in range(len(leds)):
        for j in range(i + 1, len(leds)):
            gap = abs((hues[i] - hues[j] + 180.0) % 360.0 - 180.0)
            if gap <= 2 * detection.hue_tolerance_deg:
                raise det.error("hue_tolerance_deg", f"LEDs {leds[i].name} and {leds[j].name} are {gap:.0f}° "
                                f"apart in hue: their ± {detection.hue_tolerance_deg}° bands overlap")
    f = _section(doc, "filter", {"rate_hz", "jerk_psd_m2_per_s5", "initial_vel_std_m_per_s",
                                 "initial_acc_std_m_per_s2", "max_coast_s", "gate_nis", "max_rejections"})
    filt = FilterConfig(_positive(f, "rate_hz"), _positive(f, "jerk_psd_m2_per_s5"),
                        _positive(f, "initial_vel_std_m_per_s"), _positive(f, "initial_acc_std_m_per_s2"),
                        _positive(f, "max_coast_s"), _positive(f, "gate_nis"),
                        _positive(f, "max_rejections", int))
    return Rig(name, camera, noise, calibration, tuple(leds), detection, filt)


