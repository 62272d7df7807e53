"""Finding the LEDs in a colour frame (OpenCV): per LED an HSV threshold band around its hue, an opening and
a closing, the largest contour, its sub-pixel centroid from the image moments, and its depth: the median of
the valid depth pixels inside the blob (robust to holes and to the edge pixels that see the background).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ballu_rt.estimation.camera.frames import Frame
from ballu_rt.estimation.camera.rig import DetectionConfig, Led


@dataclass(frozen=True)
class Blob:
    """One LED found in a frame: the centroid (OpenCV pixels), the median depth and the blob's size."""
    led: str
    u_px: float
    v_px: float
    depth_m: float          # NaN when no pixel of the blob has depth
    area_px: int            # pixels of the blob
    depth_px: int           # of which with a valid depth


def hsv_bands(led: Led, cfg: DetectionConfig) -> list[tuple[np.ndarray, np.ndarray]]:
    """The HSV ranges (OpenCV: hue 0–180) of ``led``: one, or two where the band wraps around red."""
    hue = led.hue_deg / 2.0
    tol = cfg.hue_tolerance_deg / 2.0
    lo, hi = hue - tol, hue + tol
    bands = []
    for a, b in ((lo, hi), (lo + 180.0, hi + 180.0), (lo - 180.0, hi - 180.0)):
        a, b = max(a, 0.0), min(b, 179.0)
        if a <= b:
            bands.append((np.array([np.ceil(a), cfg.min_saturation, cfg.min_value], np.uint8),
                          np.array([np.floor(b), 255, 255], np.uint8)))
    return bands


class LedDetector:
    """Finds each of ``leds`` in frames; ``detect`` returns the blobs found (a missing LED is absent)."""

    def __init__(self, leds: tuple[Led, ...], cfg: DetectionConfig) -> None:
        self.leds = leds
        self.cfg = cfg
        self.bands = {led.name: hsv_bands(led, cfg) for led in leds}
        k = cfg.morph_kernel_px
        self.kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) if k > 1 else None

    def mask(self, hsv: np.ndarray, led: str) -> np.ndarray:
        """The thresholded, cleaned mask (uint8 0/255) of one LED."""
        mask = None
        for lo, hi in self.bands[led]:
            m = cv2.inRange(hsv, lo, hi)
            mask = m if mask is None else cv2.bitwise_or(mask, m)
        assert mask is not None
        if self.kernel is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self.kernel)
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self.kernel)
        return mask

    def detect(self, frame: Frame) -> dict[str, Blob]:
        hsv = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2HSV)
        out: dict[str, Blob] = {}
        for led in self.leds:
            blob = self._largest_blob(self.mask(hsv, led.name), frame.depth_m, led.name)
            if blob is not None:
                out[led.name] = blob
        return out

    def _largest_blob(self, mask: np.ndarray, depth_m: np.ndarray, led: str) -> Blob | None:
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        best = max(contours, key=cv2.contourArea)
        x, y, w, h = cv2.boundingRect(best)
        # The blob's own pixels: its filled contour within the mask (other blobs of the colour excluded).
        region = np.zeros((h, w), np.uint8)
        cv2.drawContours(region, [best], -1, 255, thickness=cv2.FILLED, offset=(-x, -y))
        region = cv2.bitwise_and(region, mask[y:y + h, x:x + w])
        area = int(cv2.countNonZero(region))
        if area < self.cfg.min_area_px:
            return None
        m = cv2.moments(region, binaryImage=True)
        u, v = x + m["m10"] / m["m00"], y + m["m01"] / m["m00"]
        depths = depth_m[y:y + h, x:x + w][region > 0]
        valid = depths[depths > 0]
        z = float(np.median(valid)) if valid.size else float("nan")
        return Blob(led, float(u), float(v), z, area, int(valid.size))
