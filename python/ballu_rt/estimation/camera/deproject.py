"""From a blob (pixel centroid + depth) to the LED's centre in the world frame, with its covariance.

The depth of a blob is that of the sphere's visible surface: over the sphere's disk the surface lies
r·√(1 − ρ²) in front of the centre (ρ the distance from the disk's centre over r), and ρ² is uniform over
the disk, so the median surface point is r·√½ in front of the centre. The centre is therefore √½·r farther
along the viewing ray than the deprojected median point. numpy only.
"""

from __future__ import annotations

import math

import numpy as np

from ballu_rt.estimation.camera.detect import Blob
from ballu_rt.estimation.camera.rig import Calibration, DepthNoise, Intrinsics

MEDIAN_SURFACE_DEPTH_OF_RADIUS = math.sqrt(0.5)
"""How far in front of a sphere's centre (in radii) the median depth of its visible disk lies."""


def deproject(u_px: float, v_px: float, depth_m: float, k: Intrinsics) -> np.ndarray:
    """The camera-frame point (OpenCV axes: x right, y down, z forward) of pixel (u, v) at depth z."""
    return np.array([(u_px - k.cx_px) * depth_m / k.fx_px, (v_px - k.cy_px) * depth_m / k.fy_px, depth_m])


def project(p_cam: np.ndarray, k: Intrinsics) -> tuple[float, float]:
    """The pixel of a camera-frame point (the inverse of ``deproject``)."""
    return (k.fx_px * p_cam[0] / p_cam[2] + k.cx_px, k.fy_px * p_cam[1] / p_cam[2] + k.cy_px)


def led_centre_camera(blob: Blob, radius_m: float, k: Intrinsics) -> np.ndarray:
    """The LED sphere's centre in the camera frame: the median surface point pushed √½·r along the ray."""
    surface = deproject(blob.u_px, blob.v_px, blob.depth_m, k)
    ray = surface / np.linalg.norm(surface)
    return surface + MEDIAN_SURFACE_DEPTH_OF_RADIUS * radius_m * ray


def visible_fraction(blob: Blob, radius_m: float, p_cam: np.ndarray, k: Intrinsics) -> float:
    """The blob's area over the area of the LED's disk at its depth (1: all of it in view, less: partly
    hidden; pixelisation and morphology make a whole small disc read within about ±20 % of 1)."""
    radius_px = math.sqrt(k.fx_px * k.fy_px) * radius_m / float(p_cam[2])
    return blob.area_px / (math.pi * radius_px * radius_px)


def measurement_covariance_camera(p_cam: np.ndarray, blob: Blob, k: Intrinsics, noise: DepthNoise,
                                  centroid_std_px: float) -> np.ndarray:
    """The camera-frame covariance (3×3, m²) of ``led_centre_camera``: the centroid error and the depth
    error (the stereo σ_z of one pixel; the median of n independent pixels has √(π/2)·σ/√n; the depth unit's
    quantisation adds unit/√12) through the Jacobian of the deprojection."""
    z = float(p_cam[2])
    n = max(blob.depth_px, 1)
    depth_std = float(noise.std_m(z)) * math.sqrt(math.pi / 2.0 / n)
    depth_std = math.hypot(depth_std, noise.depth_unit_m / math.sqrt(12.0))
    u, v = project(p_cam, k)
    jac = np.array([[z / k.fx_px, 0.0, (u - k.cx_px) / k.fx_px],
                    [0.0, z / k.fy_px, (v - k.cy_px) / k.fy_px],
                    [0.0, 0.0, 1.0]])
    cov = np.diag([centroid_std_px ** 2, centroid_std_px ** 2, depth_std ** 2])
    return jac @ cov @ jac.T


def camera_to_world(p_cam: np.ndarray, cal: Calibration) -> np.ndarray:
    return cal.rotation @ p_cam + cal.position_m


def covariance_to_world(cov_cam: np.ndarray, cal: Calibration) -> np.ndarray:
    return cal.rotation @ cov_cam @ cal.rotation.T
