"""The camera pipeline on frames MuJoCo renders (scenarios.py, in a child process): LED positions against the
model's LED sites, one LED occluded (predicted, then recovered), a frame without LEDs, a principal point off
the image centre."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("filterpy")
pytest.importorskip("mujoco")

from ballu_rt.estimation.camera.rig import LED_NAMES, load_rig

HERE = Path(__file__).resolve().parent
#: The stated accuracy of detection + deprojection on exact depth: every LED in full view (≥ 80 % of its disc)
#: within 5 mm of its site, half of all within 2 mm, and partly hidden ones (≥ min_visible_fraction) within
#: 15 mm (their covariance says so: the centroid error grows with the hidden part).
MAX_ERROR_M = 0.005
MEDIAN_ERROR_M = 0.002
PARTLY_HIDDEN_MAX_ERROR_M = 0.015


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    out = tmp_path_factory.mktemp("camera") / "scenarios.npz"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    res = subprocess.run([sys.executable, str(HERE / "scenarios.py"), str(out)], capture_output=True,
                         text=True, timeout=600, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    with np.load(out) as d:
        return {k: d[k] for k in d.files}


def test_leds_on_rendered_frames_are_within_5_mm_of_the_model(runs: dict[str, np.ndarray]) -> None:
    found, hidden, err = runs["exact_found"], runs["hidden"], runs["exact_err"]
    assert not (found & hidden).any(), "a hidden LED was detected"
    # every LED is seen in most frames it is not hidden in (the near leg hides the far foot now and then)
    assert ((found | hidden).mean(axis=0) > 0.85).all(), (found | hidden).mean(axis=0)
    full = runs["exact_visible"] >= 0.8
    assert (full | ~found).mean() > 0.9
    for i, name in enumerate(LED_NAMES):
        e = np.linalg.norm(err[:, i], axis=1)
        whole, part = found[:, i] & full[:, i], found[:, i] & ~full[:, i]
        assert e[whole].max() <= MAX_ERROR_M, (name, e[whole].max())
        assert np.median(e[found[:, i]]) <= MEDIAN_ERROR_M, (name, np.median(e[found[:, i]]))
        assert not part.any() or e[part].max() <= PARTLY_HIDDEN_MAX_ERROR_M, (name, e[part].max())


def test_a_principal_point_off_the_centre_is_where_the_intrinsics_say(runs: dict[str, np.ndarray]) -> None:
    err = np.linalg.norm(runs["shifted_err"], axis=2)
    assert np.isfinite(err).all() and err.max() <= MAX_ERROR_M, err


def test_measurement_covariance_matches_the_noisy_depth(runs: dict[str, np.ndarray]) -> None:
    """With the D435i-like depth error the measurements scatter as their covariance says: the mean NIS of a
    3D measurement is 3 for a right covariance; above 6 would be overconfident, below 0.75 useless."""
    err, cov = runs["noisy_err"], runs["noisy_cov"]
    for i, name in enumerate(LED_NAMES):
        ok = np.isfinite(err[:, i, 0])
        nis = [e @ np.linalg.solve(c, e) for e, c in zip(err[ok, i], cov[ok, i], strict=True)]
        assert 0.75 <= np.mean(nis) <= 6.0, (name, np.mean(nis))


def test_an_occluded_led_is_predicted_and_recovers(runs: dict[str, np.ndarray]) -> None:
    rig = load_rig()
    t = runs["tick_t"] * 1e-9
    valid, err = runs["valid"], np.linalg.norm(runs["track_err"], axis=2)
    sd = np.sqrt(runs["track_pos_var"])
    (short_a, short_b), (long_a, long_b) = runs["hide"]
    right, left = LED_NAMES.index("right_foot"), LED_NAMES.index("left_foot")
    # hidden for 8 frames (< max_coast_s): predicted all along, its uncertainty growing, its error within 3 σ
    during = (t > short_a) & (t <= short_b)
    assert valid[during, right].all()
    assert np.all(np.diff(sd[during, right]) > 0), "the covariance did not grow while the LED was hidden"
    assert np.all(err[during, right] <= 3 * sd[during, right] + 0.01)
    # seen again: back within 2 cm at once, and as good as before the occlusion after 0.1 s
    after = (t > short_b) & (t <= short_b + 0.1)
    before = (t > short_a - 0.3) & (t <= short_a)
    assert err[after, right][0] < 0.02
    rms_before = np.sqrt(np.mean(err[before, right] ** 2))
    assert np.sqrt(np.mean(err[after, right][-3:] ** 2)) < 2 * rms_before + 0.005
    # hidden for 0.4 s (> max_coast_s): invalid after max_coast_s, valid again with the first frame after
    gone = (t > long_a + rig.filter.max_coast_s + 0.02) & (t <= long_b)
    assert not valid[gone, left].any()
    assert valid[(t > long_a) & (t < long_a + rig.filter.max_coast_s - 0.02), left].all()
    back = np.flatnonzero(t > long_b)[:3]
    assert valid[back, left].all() and err[back[0], left] < 0.03
    # the other LEDs never noticed
    assert valid[t > 0.1, LED_NAMES.index("pelvis")].all()


def test_the_pelvis_in_the_record_is_the_pelvis(runs: dict[str, np.ndarray]) -> None:
    """The record's pelvis centre (the LED minus its mounting offset) against the model's pelvis centre:
    x and z within 1 cm after the first half second."""
    t = runs["tick_t"] * 1e-9
    err = runs["pelvis_rec_err"][t > 0.5]
    assert np.isfinite(err).all() and np.abs(err).max() < 0.01, np.abs(err).max(axis=0)


def test_a_frame_without_leds_is_no_crash_and_no_state(runs: dict[str, np.ndarray]) -> None:
    assert int(runs["blank_found"]) == 0
    assert not runs["blank_pelvis_valid"] and not runs["blank_feet_valid"]
    # a tracker that had the LEDs: after max_coast_s without any, the state is invalid
    assert not runs["coasted_pelvis_valid"] and not runs["coasted_feet_valid"]
