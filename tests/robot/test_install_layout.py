"""After a (non-editable) install the robot files are found inside the package: ballu_rt/_config/robots."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy
import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
def test_wheel_layout_finds_the_robot_files(tmp_path: Path) -> None:
    build, prefix = tmp_path / "build", tmp_path / "site"
    configure = ["cmake", "-S", str(REPO), "-B", str(build), "-DSKBUILD=ON", "-DBALLU_BUILD_PYTHON=OFF",
                 "-DBALLU_BUILD_TESTS=OFF"]
    subprocess.run(configure, check=True, capture_output=True)
    install = ["cmake", "--install", str(build), "--prefix", str(prefix)]
    subprocess.run(install, check=True, capture_output=True)
    shutil.copytree(REPO / "python" / "ballu_rt", prefix / "ballu_rt", dirs_exist_ok=True)
    # -S: no site hooks, so the editable install cannot redirect the import back to the checkout.
    paths = [str(prefix), str(Path(numpy.__file__).parents[1]), str(Path(yaml.__file__).parents[1])]
    code = (f"import sys; sys.path[:0] = {paths!r}\n"
            "from ballu_rt.robot import load_robot\n"
            "r = load_robot('ballu2'); print(r.path); print(round(r.normal_weight_gf, 6))")
    run = subprocess.run([sys.executable, "-S", "-c", code], check=True, capture_output=True, text=True)
    out = run.stdout
    path, weight = out.split()
    assert path == str(prefix / "ballu_rt" / "_config" / "robots" / "ballu2.yaml")
    assert float(weight) == 55.0
