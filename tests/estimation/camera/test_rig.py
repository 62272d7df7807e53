"""The camera rig file: the shipped one loads, every mistake is a ConfigError naming its key, the pose and
the calibration mean what they say."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ballu_rt.config.located_yaml import parse_yaml
from ballu_rt.errors import ConfigError
from ballu_rt.estimation.camera.deproject import camera_to_world, deproject, project
from ballu_rt.estimation.camera.rig import (
    LED_NAMES,
    load_rig,
    look_at_rotation,
    parse_rig,
    rotation_from_vector,
)

SHIPPED = Path(__file__).resolve().parents[3] / "config" / "cameras" / "ballu2-d435i.yaml"


def edited(old: str, new: str) -> str:
    text = SHIPPED.read_text()
    assert old in text, old
    return text.replace(old, new, 1)


def test_the_shipped_rig_loads_by_name() -> None:
    rig = load_rig("ballu2-d435i")
    assert tuple(led.name for led in rig.leds) == LED_NAMES
    assert rig.camera.frame_rate_hz == 60.0 and rig.filter.rate_hz == 100.0   # §4.5.2
    assert [round(led.hue_deg) for led in rig.leds] == [120, 300, 180]


@pytest.mark.parametrize(("old", "new", "key", "words"), [
    ("  fx_px: 612.0", "  fx_px: -612.0", "camera.fx_px", "must be > 0"),
    ("  cx_px: 423.5", "  cx_px: 900.0", "camera.cx_px", "inside the image"),
    ("  look_at_m: [2.0, 0.0, 0.3]", "  look_at_m: [2.0, -3.6, 1.1]", "camera.look_at_m", "its own position"),
    ("  look_at_m: [2.0, 0.0, 0.3]", "  look_at_m: [2.0, 0.0]", "camera.look_at_m", "list of 3 numbers"),
    ("  depth_max_m: 10.0", "  depth_max_m: 0.1", "camera.depth_max_m", "above depth_min_m"),
    ("  invalid_fraction: 0.02", "  invalid_fraction: 1.5", "depth_noise.invalid_fraction", "[0, 1)"),
    ("  hue_tolerance_deg: 20.0", "  hue_tolerance_deg: 40.0", "detection.hue_tolerance_deg", "overlap"),
    ("  min_value: 120", "  min_value: 300", "detection.min_value", "0 … 255"),
    ("    rgb: [0.0, 1.0, 0.0]", "    rgb: [0.0, 2.0, 0.0]", "leds.pelvis.rgb", "[0, 1]"),
    ("  max_coast_s: 0.2", "  max_coast_s: 0.2\n  max_coats_s: 0.3", "filter.max_coats_s", "unknown key"),
    ("  right_foot:", "  third_foot:", "leds.third_foot", "unknown key"),
])
def test_mistakes_name_their_key(old: str, new: str, key: str, words: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_rig(parse_yaml(edited(old, new), "rig.yaml"))
    assert err.value.key == key and words in err.value.reason, str(err.value)
    assert err.value.path == "rig.yaml" and err.value.line is not None


def test_the_camera_looks_at_its_look_at_point_with_image_x_level() -> None:
    pos, target = np.array([1.5, -3.2, 1.1]), np.array([1.0, 0.2, 0.3])
    rot = look_at_rotation(pos, target)
    assert np.allclose(rot.T @ rot, np.eye(3)) and np.isclose(np.linalg.det(rot), 1.0)
    in_cam = rot.T @ (target - pos)
    assert np.allclose(in_cam[:2], 0.0) and in_cam[2] > 0     # on the optical axis, in front
    assert np.isclose(rot[2, 0], 0.0)                          # image x horizontal (no roll)
    assert rot[2, 1] < 0                                       # image y (down) points down in the world


def test_deprojection_inverts_projection() -> None:
    k = load_rig().camera.intrinsics
    p = np.array([0.3, -0.2, 3.1])
    u, v = project(p, k)
    assert np.allclose(deproject(u, v, p[2], k), p)


def test_a_calibration_error_moves_the_world_positions() -> None:
    exact = load_rig()
    shifted = parse_rig(parse_yaml(edited("  position_error_m: [0.0, 0.0, 0.0]",
                                          "  position_error_m: [0.0, 0.0, 0.02]"), "rig.yaml"))
    turned = parse_rig(parse_yaml(edited("  rotation_error_rad: [0.0, 0.0, 0.0]",
                                         "  rotation_error_rad: [0.01, 0.0, 0.0]"), "rig.yaml"))
    p_cam = np.array([0.0, 0.0, 3.3])
    base = camera_to_world(p_cam, exact.calibration)
    assert np.allclose(camera_to_world(p_cam, shifted.calibration) - base, [0.0, 0.0, 0.02])
    moved = np.linalg.norm(camera_to_world(p_cam, turned.calibration) - base)
    assert np.isclose(moved, 3.3 * 0.01, rtol=1e-3)   # 10 mrad about the camera's x at 3.3 m
    assert np.allclose(rotation_from_vector(np.array([0.0, 0.0, np.pi / 2])) @ [1.0, 0.0, 0.0], [0, 1, 0])
