"""`config/sim-camera.yaml` end to end: the camera tracker, not the bridge, writes `state`, in lockstep, and
the controller walks on it."""

from __future__ import annotations

import numpy as np
import pytest

from ballu_rt.log import read_log
from ballu_rt.state.record import SOURCE_CAMERA, columns_from_records

pytest.importorskip("cv2")
pytest.importorskip("filterpy")
pytest.importorskip("mujoco")

pytestmark = pytest.mark.slow


def test_the_camera_tracker_writes_the_state_the_controller_walks_on(launch_file) -> None:
    up = launch_file("config/sim-camera.yaml", ["--duration", "1.5", "--no-after-stop"], wait=False)
    assert up.wait_exit(timeout_s=300) == 0, up.output()
    log = read_log(up.run_dir / "log")
    state, truth = log["state"].records, log["sim_truth"].records
    ticks = round(1.5 / 0.01) + 1
    assert len(state) == len(truth) == ticks                      # one state per tick, in lockstep
    assert np.array_equal(state["t_ns"], truth["t_ns"])
    assert (state["source"] == SOURCE_CAMERA).all()               # the bridge wrote no state
    assert state["pelvis_valid"].all() and state["feet_valid"].mean() > 0.9
    est, tru = columns_from_records(state), columns_from_records(truth)
    for key in ("p_c_x", "p_c_z"):   # the D435i-like depth error at 3.6 m: a few mm RMS
        err = est[key] - tru[key]
        assert np.sqrt(np.mean(err ** 2)) < 0.005 and np.abs(err).max() < 0.02, key
    late = tru["time_s"] >= 0.5
    assert np.sqrt(np.mean((est["v_c_x"] - tru["v_c_x"])[late] ** 2)) < 0.06
    # the knee command the tracker reports (from knee_cmd) is the one the simulator applied
    assert np.array_equal(state["knee_bent_cmd"], truth["knee_bent_cmd"])
    assert np.allclose(state["knee_bent_s"], truth["knee_bent_s"], atol=0.011)
    assert tru["cmd_L"].any() or tru["cmd_R"].any()               # the controller commanded steps
    # the rig's frame rate: frame k at k/60 s, so 90 frames in [0, 1.5 s]; the filter's: a state every tick
    text = (up.run_dir / "proc" / "camera_tracker.log").read_text()
    assert "camera_tracker: 90 frames;" in text and "frames 60 Hz, filter 100 Hz" in text, text
