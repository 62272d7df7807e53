"""`ballu-rt model check`: prints the spring check and exits 0 only when the robot's spring is admissible."""

from __future__ import annotations

import pytest

from ballu_rt.cli import main


def test_check_reports_the_admissible_range(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["model", "check", "ballu2"]) == 0
    out = capsys.readouterr().out
    assert "on the scale 55.0 gf" in out
    assert "robot's κ = 0.1409 N·mm/deg: INSIDE" in out
    assert "servo 80° → knee 63.2°" in out


def test_other_preload_reading_fails(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["model", "check", "ballu2", "--preload-deg", "135"]) == 1
    assert "OUTSIDE" in capsys.readouterr().out


def test_overrides_and_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["model", "check", "ballu2", "--set", "feet.mass_kg=+16.5%"]) == 0
    assert "overrides: {'feet.mass_kg': '+16.5%'}" in capsys.readouterr().out
    assert main(["model", "check", "ballu2", "--set", "feet.mas_kg=1"]) == 2
    assert "unknown key 'mas_kg'" in capsys.readouterr().err


def test_plot_is_written(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "spring.png"
    assert main(["model", "check", "ballu3", "--plot", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    assert str(out) in capsys.readouterr().out
