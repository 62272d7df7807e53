"""deploy/: the rendered unit passes systemd-analyze; a dry run of install.sh changes nothing."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
INSTALL = REPO / "deploy" / "install.sh"


def dry_run(tmp_path: Path, *args: str) -> str:
    prefix = tmp_path / "prefix"
    prefix.mkdir(exist_ok=True)
    venv = prefix / "venv"
    if not venv.exists():
        venv.symlink_to(REPO / ".venv")  # an existing venv with ballu-rt in it: the unit's ExecStart exists
    res = subprocess.run(["bash", str(INSTALL), "--dry-run", "--prefix", str(prefix), *args],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    return res.stdout


def rendered_unit(output: str) -> str:
    lines = [line[len("[dry-run]   "):] for line in output.splitlines() if line.startswith("[dry-run]   ")]
    assert lines, "the dry run did not show the unit"
    return "\n".join(lines) + "\n"


def test_dry_run_shows_every_step_and_changes_nothing(tmp_path: Path) -> None:
    before = {p: p.exists() for p in (Path("/etc/systemd/system/ballu-rt.service"), Path("/etc/ballu-rt"))}
    out = dry_run(tmp_path, "--user", "balluci")
    assert "useradd --system" in out and "balluci" in out  # a system user: exempt from logind's RemoveIPC
    assert "pip install" in out and "systemctl enable ballu-rt.service" in out
    assert "nothing was changed" in out
    assert {p: p.exists() for p in before} == before


def test_unit_has_the_settings_the_robot_needs(tmp_path: Path) -> None:
    unit = rendered_unit(dry_run(tmp_path))
    for line in ("User=ballu", "RemoveIPC=no", "RuntimeDirectory=ballu-rt", "Restart=on-failure",
                 "StartLimitBurst=5", "KillMode=mixed", "LimitRTPRIO=90",
                 f"ExecStart={tmp_path / 'prefix' / 'venv'}/bin/ballu-rt up ${{BALLU_CONFIG}}"):
        assert line in unit.splitlines(), line
    assert "@" not in unit.replace("@USER@", "")  # every placeholder filled in


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_unit_passes_systemd_analyze_verify(tmp_path: Path) -> None:
    path = tmp_path / "ballu-rt.service"
    path.write_text(rendered_unit(dry_run(tmp_path)))
    res = subprocess.run(["systemd-analyze", "verify", str(path)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    problems = [line for line in res.stderr.splitlines() if "ballu-rt.service" in line]
    assert not problems, problems


def test_install_script_is_valid_bash_and_rejects_unknown_options(tmp_path: Path) -> None:
    assert subprocess.run(["bash", "-n", str(INSTALL)], timeout=30).returncode == 0
    res = subprocess.run(["bash", str(INSTALL), "--dry-run", "--frobnicate"], capture_output=True, text=True,
                         timeout=30)
    assert res.returncode == 2 and "unknown option: --frobnicate" in res.stderr
