"""LED detection on drawn images (OpenCV): sub-pixel centroids, the median depth, and every threshold knob."""

from __future__ import annotations

import colorsys
import dataclasses

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from ballu_rt.estimation.camera.detect import LedDetector, hsv_bands  # noqa: E402
from ballu_rt.estimation.camera.frames import Frame  # noqa: E402
from ballu_rt.estimation.camera.rig import Led, load_rig  # noqa: E402

RIG = load_rig()
SHIFT = 4  # cv2.circle's fractional bits: centres to 1/16 px
H, W = 120, 160


def image(*spots: tuple[tuple[float, float], float, tuple[float, float, float]]) -> np.ndarray:
    """A grey image with filled discs ((u, v), radius px, rgb 0–1), anti-aliased at sub-pixel centres."""
    img = np.full((H, W, 3), 140, np.uint8)
    for (u, v), r, rgb in spots:
        colour = tuple(round(c * 255) for c in rgb)
        cv2.circle(img, (round(u * 2 ** SHIFT), round(v * 2 ** SHIFT)), round(r * 2 ** SHIFT), colour,
                   thickness=-1, lineType=cv2.LINE_8, shift=SHIFT)
    return img


def frame(img: np.ndarray, depth_m: float | np.ndarray = 3.0) -> Frame:
    depth = np.full((H, W), depth_m, np.float32) if np.isscalar(depth_m) else depth_m
    return Frame(0, img, depth)


def test_each_led_is_found_at_its_sub_pixel_centre() -> None:
    det = LedDetector(RIG.leds, RIG.detection)
    spots = {"pelvis": (40.3, 30.7), "left_foot": (100.6, 80.2), "right_foot": (70.45, 90.9)}
    img = image(*[(spots[led.name], 4.0, led.rgb) for led in RIG.leds])
    found = det.detect(frame(img))
    assert set(found) == set(spots)
    for name, (u, v) in spots.items():
        # a binary disc of radius 4 px: its centroid is within 0.15 px of the true centre
        assert abs(found[name].u_px - u) < 0.15 and abs(found[name].v_px - v) < 0.15, (name, found[name])


def test_the_depth_is_the_median_of_the_valid_pixels_in_the_blob() -> None:
    det = LedDetector(RIG.leds, RIG.detection)
    img = image(((50.0, 50.0), 5.0, RIG.led("pelvis").rgb))
    depth = np.full((H, W), 7.0, np.float32)            # the background far behind
    ys, xs = np.mgrid[0:H, 0:W]
    inside = (xs - 50) ** 2 + (ys - 50) ** 2 <= 36   # the whole drawn disc
    rng = np.random.default_rng(0)
    depth[inside] = 3.0 + rng.normal(0.0, 0.01, inside.sum())
    holes = inside & (rng.random((H, W)) < 0.3)
    depth[holes] = 0.0                                   # no depth there
    spikes = inside & ~holes & (rng.random((H, W)) < 0.1)
    depth[spikes] = 9.0                                  # a few wild values
    blob = det.detect(frame(img, depth))["pelvis"]
    assert abs(blob.depth_m - 3.0) < 0.01
    assert 0 < blob.depth_px < blob.area_px                # the holes do not count
    no_depth = det.detect(frame(img, np.zeros((H, W), np.float32)))["pelvis"]
    assert np.isnan(no_depth.depth_m) and no_depth.depth_px == 0


def test_the_largest_blob_of_a_colour_wins() -> None:
    det = LedDetector(RIG.leds, RIG.detection)
    green = RIG.led("pelvis").rgb
    found = det.detect(frame(image(((30.0, 30.0), 2.5, green), ((110.0, 60.0), 5.0, green))))
    assert abs(found["pelvis"].u_px - 110.0) < 0.2


def test_hue_tolerance_decides_what_colour_counts() -> None:
    led = RIG.led("pelvis")
    hue = (led.hue_deg + 25.0) / 360.0                   # 25° off the LED's hue
    off = colorsys.hsv_to_rgb(hue, 1.0, 1.0)
    img = image(((50.0, 50.0), 5.0, off))
    narrow = LedDetector((led,), RIG.detection)
    wide = LedDetector((led,), dataclasses.replace(RIG.detection, hue_tolerance_deg=30.0))
    assert "pelvis" not in narrow.detect(frame(img)) and "pelvis" in wide.detect(frame(img))


def test_saturation_and_value_thresholds() -> None:
    led = RIG.led("pelvis")
    pale = image(((50.0, 50.0), 5.0, (0.7, 1.0, 0.7)))   # S = 0.3 · 255 ≈ 77
    dark = image(((50.0, 50.0), 5.0, (0.0, 0.4, 0.0)))   # V = 0.4 · 255 ≈ 102
    det = LedDetector((led,), RIG.detection)              # S ≥ 100, V ≥ 120
    assert "pelvis" not in det.detect(frame(pale)) and "pelvis" not in det.detect(frame(dark))
    lax = LedDetector((led,), dataclasses.replace(RIG.detection, min_saturation=60, min_value=90))
    assert "pelvis" in lax.detect(frame(pale)) and "pelvis" in lax.detect(frame(dark))


def test_a_red_led_wraps_around_hue_zero() -> None:
    red = Led("pelvis", "pelvis_center", np.zeros(3), 0.02, (1.0, 0.0, 0.0))
    bands = hsv_bands(red, RIG.detection)
    assert len(bands) == 2 and bands[0][0][0] == 0 and bands[1][1][0] == 179
    for rgb in ((1.0, 0.1, 0.0), (1.0, 0.0, 0.1)):   # a little to either side of red
        assert "pelvis" in LedDetector((red,), RIG.detection).detect(frame(image(((50.0, 50.0), 5.0, rgb))))


def test_morphology_removes_specks_and_min_area_drops_small_blobs() -> None:
    led = RIG.led("pelvis")
    img = np.full((H, W, 3), 140, np.uint8)
    img[40, 40] = img[41, 41] = img[40, 41] = (0, 255, 0)  # a 3-pixel speck
    one = dataclasses.replace(RIG.detection, morph_kernel_px=1, min_area_px=1)
    assert "pelvis" in LedDetector((led,), one).detect(frame(img))
    assert "pelvis" not in LedDetector((led,), dataclasses.replace(one, morph_kernel_px=3)).detect(frame(img))
    assert "pelvis" not in LedDetector((led,), dataclasses.replace(one, min_area_px=4)).detect(frame(img))


def test_nothing_there_is_an_empty_answer() -> None:
    assert LedDetector(RIG.leds, RIG.detection).detect(frame(np.full((H, W, 3), 140, np.uint8))) == {}
