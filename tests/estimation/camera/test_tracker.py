"""The constant-acceleration Kalman filter per LED on synthetic measurements (no camera): consistency (NEES
within its χ² bounds), the gate, coasting, restarts, and the robot_state record it fills."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("filterpy")
from scipy.stats import chi2

from ballu_rt.bus.table import ChannelTable
from ballu_rt.config.paths import channels_file
from ballu_rt.estimation.camera.detect import Blob
from ballu_rt.estimation.camera.rig import FilterConfig, load_rig
from ballu_rt.estimation.camera.tracker import (
    ACC,
    POS,
    VEL,
    CameraTracker,
    LedTrack,
    process_noise,
    transition,
)
from ballu_rt.state.observation import FIELD_INDEX
from ballu_rt.state.record import SOURCE_CAMERA, observation_from_record

RIG = load_rig()
FILTER_HZ, FRAME_HZ, FINE_HZ = 100, 60, 300   # the truth is simulated at 300 Hz: both rates fall on its grid
#: A measurement covariance like a foot LED's at 3.3 m (the depth error along the viewing ray dominates).
R = np.array([[30.0, -40.0, 8.0], [-40.0, 130.0, -25.0], [8.0, -25.0, 16.0]]) * 1e-6


def ns(k_fine: int) -> int:
    return round(k_fine * 1e9 / FINE_HZ)


def consistency(cfg: FilterConfig, r_filter: np.ndarray, runs: int = 40, duration_s: float = 2.0,
                seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean NEES over ``runs`` Monte-Carlo runs at every filter tick, and its two-sided 99 % bounds. The
    truth follows the filter's own model (white jerk of cfg's spectral density, initial velocity and
    acceleration drawn with the filter's initial uncertainty); measurements at 60 Hz have covariance R, the
    filter is told ``r_filter``."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / FINE_HZ
    f, q = transition(dt), process_noise(dt, cfg.jerk_psd_m2_per_s5)
    steps = round(duration_s * FINE_HZ)
    nees = np.zeros((runs, steps // (FINE_HZ // FILTER_HZ) + 1))
    for run in range(runs):
        x = np.zeros(9)
        x[VEL] = rng.normal(0.0, cfg.initial_vel_std_m_per_s, 3)
        x[ACC] = rng.normal(0.0, cfg.initial_acc_std_m_per_s2, 3)
        track = LedTrack(cfg)
        col = 0
        for k in range(steps + 1):
            if k:
                x = f @ x + rng.multivariate_normal(np.zeros(9), q)
            if k % (FINE_HZ // FRAME_HZ) == 0:
                z = x[POS] + rng.multivariate_normal(np.zeros(3), R)
                track.update(z, r_filter, ns(k))
            if k % (FINE_HZ // FILTER_HZ) == 0:
                track.predict(ns(k))
                e = x - track.kf.x[:, 0]
                nees[run, col] = e @ np.linalg.solve(track.kf.P, e)
                col += 1
    lo, hi = chi2.ppf([0.005, 0.995], 9 * runs) / runs
    return nees.mean(axis=0), np.array([lo, hi])


def test_the_filter_is_consistent_nees_within_chi2_bounds() -> None:
    mean, (lo, hi) = consistency(RIG.filter, R)
    inside = (mean >= lo) & (mean <= hi)
    assert inside.mean() >= 0.95, (inside.mean(), mean.min(), mean.max(), lo, hi)
    assert lo <= mean.mean() <= hi


def test_an_overconfident_filter_fails_the_same_check() -> None:
    """The check can fail: told a measurement covariance ten times too small, the filter's NEES is out."""
    mean, (lo, hi) = consistency(RIG.filter, R / 10.0, runs=20, duration_s=1.0)
    assert ((mean >= lo) & (mean <= hi)).mean() < 0.5


def test_jerk_psd_sets_how_fast_an_unseen_led_grows_uncertain() -> None:
    growth = []
    for psd in (4.0, 40.0, 400.0):
        track = LedTrack(dataclasses.replace(RIG.filter, jerk_psd_m2_per_s5=psd))
        for k in range(30):  # 0.5 s of frames at rest
            track.update(np.zeros(3), R, round(k * 1e9 / 60))
        before = np.trace(track.cov(POS))
        track.predict(round(29 * 1e9 / 60) + 100_000_000)
        growth.append(np.trace(track.cov(POS)) - before)
    assert growth[0] < growth[1] < growth[2]


def test_coasting_grows_the_covariance_then_gives_up_after_max_coast_s() -> None:
    cfg = RIG.filter
    track = LedTrack(cfg)
    for k in range(20):
        track.update(np.array([0.01 * k, 0.0, 0.5]), R, k * 10_000_000)
    last = 19 * 10_000_000
    var = []
    for k in range(1, 40):
        t = last + k * 10_000_000
        track.predict(t)
        var.append(np.trace(track.cov(POS)))
        assert track.valid(t) == (k * 0.01 <= cfg.max_coast_s + 1e-9), k
    assert np.all(np.diff(var) > 0)
    # seen again after giving up: starts afresh on the measurement (velocity uncertainty back to its start)
    t = last + 40 * 10_000_000
    assert track.update(np.array([2.0, 0.0, 0.5]), R, t)
    assert track.valid(t) and np.allclose(track.position, [2.0, 0.0, 0.5])
    assert np.allclose(np.diag(track.cov(VEL)), cfg.initial_vel_std_m_per_s ** 2)


def test_max_coast_s_is_the_knob() -> None:
    short = LedTrack(dataclasses.replace(RIG.filter, max_coast_s=0.05))
    long = LedTrack(dataclasses.replace(RIG.filter, max_coast_s=0.5))
    for track in (short, long):
        track.update(np.zeros(3), R, 0)
    assert not short.valid(100_000_000) and long.valid(100_000_000)


def test_the_gate_rejects_an_outlier_and_restarts_after_max_rejections() -> None:
    cfg = dataclasses.replace(RIG.filter, max_rejections=3)
    track = LedTrack(cfg)
    for k in range(30):
        assert track.update(np.array([0.0, 0.0, 0.5]), R, k * 16_666_667)
    t = 30 * 16_666_667
    before = track.position
    assert not track.update(np.array([0.5, 0.0, 0.5]), R, t)   # a reflection half a metre away
    assert track.last_nis > cfg.gate_nis and np.allclose(track.position, before, atol=1e-3)
    assert not track.update(np.array([0.5, 0.0, 0.5]), R, t + 16_666_667)
    assert track.update(np.array([0.5, 0.0, 0.5]), R, t + 2 * 16_666_667)   # the 3rd: it really moved
    assert np.allclose(track.position, [0.5, 0.0, 0.5])
    # a wider gate takes the same jump as a measurement
    wide = LedTrack(dataclasses.replace(RIG.filter, gate_nis=1e9))
    for k in range(30):
        wide.update(np.array([0.0, 0.0, 0.5]), R, k * 16_666_667)
    assert wide.update(np.array([0.5, 0.0, 0.5]), R, t)


def _blob(name: str) -> Blob:
    return Blob(name, 0.0, 0.0, 3.0, 30, 30)


def test_the_record_holds_pelvis_and_feet_from_their_leds_minus_offsets() -> None:
    dtype = ChannelTable.load(channels_file()).record_dtype("robot_state")
    tracker = CameraTracker(RIG)
    truth = {"pelvis": np.array([0.3, -0.11, 0.7]), "left_foot": np.array([0.45, 0.08, 0.016]),
             "right_foot": np.array([0.2, -0.08, 0.016])}
    for k in range(30):
        t = round(k * 1e9 / 60)
        moving = {n: p + np.array([0.1 * t * 1e-9, 0.0, 0.0]) for n, p in truth.items()}
        tracker.update({n: (_blob(n), p, R) for n, p in moving.items()}, t)
    t = round(29 * 1e9 / 60)
    rec = tracker.fill_record(np.zeros((), dtype), t)
    assert int(rec["source"]) == SOURCE_CAMERA and int(rec["t_ns"]) == t
    assert rec["pelvis_valid"] and rec["feet_valid"]
    assert not rec["orientation_valid"] and not rec["balloon_valid"] and not rec["contact_valid"]
    assert not rec["joint_valid"].any()
    moved = 0.1 * t * 1e-9
    pelvis = truth["pelvis"] - RIG.led("pelvis").offset_m + [moved, 0, 0]
    assert np.allclose(rec["pelvis_pos_m"], pelvis, atol=0.01)
    assert np.allclose(rec["pelvis_vel_m_per_s"], [0.1, 0.0, 0.0], atol=0.05)
    left = truth["left_foot"] - RIG.led("left_foot").offset_m + [moved, 0, 0]
    assert np.allclose(rec["foot_pos_m"][0], left, atol=0.01)
    for key in ("pelvis_pos_cov_m2", "pelvis_vel_cov_m2_per_s2"):
        c = rec[key]
        assert np.allclose(c, c.T) and np.all(np.linalg.eigvalsh(c) > 0)
    # what a controller sees: pelvis and front/hind feet along x (no orientation), no pitch
    obs = observation_from_record(rec)
    assert np.isclose(obs[FIELD_INDEX["p_FF_x"]], rec["foot_pos_m"][0][0])   # the left foot is ahead
    assert np.isclose(obs[FIELD_INDEX["p_HF_x"]], rec["foot_pos_m"][1][0])
    assert np.isfinite(obs[FIELD_INDEX["v_c_x"]]) and np.isnan(obs[FIELD_INDEX["beta_p"]])
    # one foot unseen past max_coast_s: the feet are invalid, the pelvis is not
    late = t + round(RIG.filter.max_coast_s * 1e9) + 20_000_000
    tracker.update({n: (_blob(n), truth[n], R) for n in ("pelvis", "left_foot")}, late)
    rec = tracker.fill_record(np.zeros((), dtype), late)
    assert rec["pelvis_valid"] and not rec["feet_valid"]
    assert np.isnan(observation_from_record(rec)[FIELD_INDEX["p_FF_x"]])


def test_no_measurement_at_all_is_an_invalid_state_not_an_error() -> None:
    dtype = ChannelTable.load(channels_file()).record_dtype("robot_state")
    tracker = CameraTracker(RIG)
    tracker.update({}, 0)
    rec = tracker.fill_record(np.zeros((), dtype), 10_000_000)
    assert not rec["pelvis_valid"] and not rec["feet_valid"]
    assert np.isnan(observation_from_record(rec)[FIELD_INDEX["p_c_x"]])


def _disc_area_px(led: str, depth_m: float) -> float:
    k = RIG.camera.intrinsics
    radius = RIG.led(led).radius_m
    return np.pi * (k.fx_px * radius / (depth_m + np.sqrt(0.5) * radius)) ** 2


def test_a_mostly_hidden_led_is_not_measured_and_a_partly_hidden_one_is_less_certain() -> None:
    k = RIG.camera.intrinsics
    full = _disc_area_px("pelvis", 3.5)

    def blob(fraction: float) -> Blob:
        return Blob("pelvis", k.cx_px, k.cy_px, 3.5, round(fraction * full), round(fraction * full))

    tracker = CameraTracker(RIG)   # min_visible_fraction 0.4
    measured = tracker.measure({"pelvis": blob(1.0)})
    partly = tracker.measure({"pelvis": blob(0.6)})
    assert "pelvis" in measured and "pelvis" in partly
    assert "pelvis" not in tracker.measure({"pelvis": blob(0.3)})
    lax = CameraTracker(dataclasses.replace(RIG, detection=dataclasses.replace(RIG.detection,
                                                                               min_visible_fraction=0.2)))
    assert "pelvis" in lax.measure({"pelvis": blob(0.3)})
    # across the view (world x, z here: the camera looks along y) the partly hidden one is less certain
    across = [0, 2]
    assert np.all(np.diag(partly["pelvis"][2])[across] > 1.5 * np.diag(measured["pelvis"][2])[across])


def test_centroid_std_px_sets_the_measurement_covariance_across_the_view() -> None:
    k = RIG.camera.intrinsics
    b = Blob("pelvis", k.cx_px, k.cy_px, 3.5, round(_disc_area_px("pelvis", 3.5)), 30)
    covs = []
    for std in (0.3, 1.0):
        rig = dataclasses.replace(RIG, detection=dataclasses.replace(RIG.detection, centroid_std_px=std))
        covs.append(CameraTracker(rig).measure({"pelvis": b})["pelvis"][2])
    ratio = covs[1][0, 0] / covs[0][0, 0]     # world x: across the optical axis, at the image centre
    assert np.isclose(ratio, (1.0 / 0.3) ** 2, rtol=0.05)
