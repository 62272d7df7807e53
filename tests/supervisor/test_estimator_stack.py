"""The estimator node in the HIL stack (config/hil.yaml): it writes `state` with source = on-board estimator
from the C++ poller's samples, every group it can estimate valid, close to the simulator's truth (`sim_truth`,
logged beside it), and the robot walks on it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ballu_rt.log import read_log
from ballu_rt.state.observation import euler_zyx
from ballu_rt.state.record import SOURCE_ESTIMATOR, SOURCE_SIM_TRUTH

pytestmark = pytest.mark.slow

DURATION_S = 14.0


def nearest(t_ref: np.ndarray, t: np.ndarray) -> np.ndarray:
    """For each time in t, the index of the nearest time in the sorted t_ref."""
    i = np.clip(np.searchsorted(t_ref, t), 1, len(t_ref) - 1)
    return np.where(np.abs(t_ref[i - 1] - t) < np.abs(t_ref[i] - t), i - 1, i)


def test_the_estimator_writes_state_from_the_sensors_in_the_hil_stack(launch_file) -> None:
    up = launch_file("config/hil.yaml", ["--duration", str(DURATION_S), "--no-after-stop"], wait=False)
    assert up.wait_exit(timeout_s=DURATION_S + 90) == 0, up.output()
    summary = json.loads((up.run_dir / "summary.json").read_text())
    est = {p["name"]: p for p in summary["processes"]}["estimator"]
    assert est["restarts"] == 0 and est["rate_hz"] == pytest.approx(100.0, rel=0.05)
    log = read_log(up.run_dir / "log")
    state, truth = log["state"].records, log["sim_truth"].records
    assert len(state) > 30 * DURATION_S   # the logger samples latest channels at 50 Hz
    assert (state["source"] == SOURCE_ESTIMATOR).all() and (truth["source"] == SOURCE_SIM_TRUTH).all()
    late = state[len(state) // 5:]   # past the start-up
    for group in ("pelvis_valid", "orientation_valid", "feet_valid", "contact_valid"):
        assert late[group].all(), group
    assert late["joint_valid"][:, :4].all() and not late["joint_valid"][:, 4:].any()   # no motor encoders
    assert not late["balloon_valid"].any()   # BALLU2's neck joint has no encoder
    # against the truth, matched by the state's time (wall clock) ↔ the log's publish time of sim_truth
    t_s, t_t = log["state"].t_ns, log["sim_truth"].t_ns
    j = nearest(t_t, t_s[len(state) // 5:])
    height_err = late["pelvis_pos_m"][:, 2] - truth["pelvis_pos_m"][j, 2]
    pitch_err = (np.array([euler_zyx(*q)[1] for q in late["pelvis_quat_wxyz"].tolist()])
                 - np.array([euler_zyx(*q)[1] for q in truth["pelvis_quat_wxyz"][j].tolist()]))
    # bounds: the in-process errors (tests/estimation/test_against_truth.py) plus the HIL's pipeline delay
    assert np.sqrt(np.mean(height_err ** 2)) < 0.02
    assert np.sqrt(np.mean(pitch_err ** 2)) < 0.05
    assert summary["walk"]["distance_m"] > 0.5 and summary["walk"]["sink_down_events"] == 0
