"""The drag pitch/yaw table: the shipped estimate's shape, interpolation, precise errors for bad tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ballu_rt.errors import ConfigError
from ballu_rt.robot import load_drag_table
from ballu_rt.robot.drag_table import ESTIMATE_SEMI_AXES_M, ellipsoid_frontal_area, write_estimate

SHIPPED = Path(__file__).resolve().parents[2] / "config" / "robots" / "drag_pitch_yaw.csv"


def test_shipped_table_is_the_documented_estimate(tmp_path: Path) -> None:
    """The file is exactly what its generator writes (so its provenance comment is true)."""
    regenerated = tmp_path / "drag.csv"
    write_estimate(regenerated)
    assert regenerated.read_text() == SHIPPED.read_text()
    table = load_drag_table(SHIPPED)
    assert (table.pitch_deg[0], table.pitch_deg[-1], table.yaw_deg[0], table.yaw_deg[-1]) == (-40, 40, -5, 5)
    assert "PROVENANCE: ESTIMATED" in SHIPPED.read_text()


def test_estimate_is_one_at_zero_symmetric_and_falls_with_pitch() -> None:
    t = load_drag_table(SHIPPED)
    assert t.scale_at(0.0, 0.0) == pytest.approx(1.0)
    pitch = np.radians(np.linspace(0, 40, 9))
    assert np.allclose(t.scale_at(pitch, 0.0), t.scale_at(-pitch, 0.0))
    assert np.all(np.diff(t.scale_at(pitch, 0.0)) < 0)  # a flat cluster turned away shows less area
    left, right = t.scale_at(np.radians(2.0), np.radians(5.0)), t.scale_at(np.radians(2.0), np.radians(-5.0))
    assert left == pytest.approx(right)


def test_frontal_area_of_a_sphere_is_constant() -> None:
    p, y = np.meshgrid(np.radians([-40, 0, 17, 40]), np.radians([-5, 0, 3]))
    area = ellipsoid_frontal_area((0.3, 0.3, 0.3), p, y)
    assert np.allclose(area, np.pi * 0.3**2)
    thin = ellipsoid_frontal_area(ESTIMATE_SEMI_AXES_M, np.zeros(1), np.zeros(1))
    assert thin[0] == pytest.approx(np.pi * ESTIMATE_SEMI_AXES_M[1] * ESTIMATE_SEMI_AXES_M[2])


def test_bilinear_interpolation_and_clamping(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    path.write_text("# test\npitch_deg,yaw_deg,scale\n0,0,1\n10,0,3\n0,10,2\n10,10,4\n")
    t = load_drag_table(path)
    assert t.scale_at(np.radians(5), np.radians(5)) == pytest.approx(2.5)
    assert t.scale_at(np.radians(10), np.radians(0)) == pytest.approx(3.0)
    assert t.scale_at(np.radians(90), np.radians(-90)) == pytest.approx(3.0)  # clamped to (10, 0)


@pytest.mark.parametrize(("text", "line", "message"), [
    ("pitch,yaw,scale\n0,0,1\n", 1, "expected header"),
    ("# c\npitch_deg,yaw_deg,scale\n0,0,1\n0,1\n", 4, "expected 3 columns"),
    ("pitch_deg,yaw_deg,scale\n0,0,abc\n", 2, "not a number"),
    ("pitch_deg,yaw_deg,scale\n0,0,-1\n", 2, "scale >= 0"),
    ("pitch_deg,yaw_deg,scale\n0,0,1\n0,0,1\n", 3, "duplicate grid point"),
    ("pitch_deg,yaw_deg,scale\n0,0,1\n1,0,1\n0,1,1\n", None, "not a full grid: missing pitch=1.0, yaw=1.0"),
    ("pitch_deg,yaw_deg,scale\n0,0,1\n", None, "at least 2"),
    ("# only comments\n", None, "no header"),
])
def test_bad_tables_name_file_and_line(tmp_path: Path, text: str, line: int | None, message: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as err:
        load_drag_table(path)
    assert err.value.path == str(path)
    assert err.value.line == line
