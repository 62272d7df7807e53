"""The on-board estimator against the simulator's truth: MuJoCo's BALLU walking, the sensors with the robot
file's noise, bias and quantisation (ballu_rt.sim.sensors), the estimator fed them in one process
(ballu_rt.eval.on_estimate). The bounds are stated here and measured in benchmarks/results/estimation.json."""

from __future__ import annotations

import pytest

from ballu_rt.eval.on_estimate import walk_on_estimate

#: RMS error bounds after the first second (measured: ≈ 0.004 m, 0.016 rad, 0.07 m/s, 0.013 m on seed 0).
BOUNDS = {"pelvis_height_m": 0.01, "pitch_rad": 0.03, "forward_velocity_m_per_s": 0.10, "foot_x_m": 0.025}


@pytest.fixture(scope="module")
def pattern_on_estimate():
    return walk_on_estimate("ballu2", controller="pattern", on="estimate", duration_s=15.0, seed=1)


def test_rms_errors_against_the_truth_are_within_the_stated_bounds(pattern_on_estimate) -> None:
    errors = pattern_on_estimate.rms_errors()
    for name, bound in BOUNDS.items():
        assert errors[name] < bound, (name, errors[name])
    assert pattern_on_estimate.contact_agreement > 0.85


def test_the_estimate_is_better_than_a_standing_guess(pattern_on_estimate) -> None:
    """The bounds are not loose: the estimate beats "the robot stands at its standing height, level"."""
    import numpy as np

    run = pattern_on_estimate
    keep = run.time_s >= 1.0
    from ballu_rt.robot import load_robot

    standing = load_robot("ballu2").standing_height_m
    guess = float(np.sqrt(np.mean((run.truth["pelvis_height_m"][keep] - standing) ** 2)))
    assert run.rms_errors()["pelvis_height_m"] < guess / 5
    assert run.rms_errors()["pitch_rad"] < float(np.sqrt(np.mean(run.truth["pitch_rad"][keep] ** 2))) / 5


def test_the_data_driven_controller_walks_on_the_estimate() -> None:
    on_truth = walk_on_estimate("ballu2", controller="data-driven", on="truth", duration_s=20.0, seed=0)
    on_est = walk_on_estimate("ballu2", controller="data-driven", on="estimate", duration_s=20.0, seed=0)
    key = "mean_forward_speed_after_settle_m_per_s"
    assert on_est.summary[key] > 0.9 * on_truth.summary[key], (on_est.summary[key], on_truth.summary[key])
    assert on_est.summary["sink_down_events"] == 0


def test_the_eval_runs_on_the_estimate_use_the_estimator() -> None:
    """`ballu-rt eval`'s "on the on-board estimate" experiment: the data-driven controller decides from the
    estimate (its inputs differ from the truth-fed run's) and never falls back."""
    from ballu_rt.eval.experiments import EXPERIMENTS, EvalConfig, run_one

    cfg = EvalConfig(duration_s=8.0, settle_s=4.0)
    runs = {name: run_one(next(e for e in EXPERIMENTS if e.name == name), cfg, 0)
            for name in ("nominal_2d", "nominal_2d_estimate")}
    on_est = runs["nominal_2d_estimate"]["metrics"]
    assert on_est["fallback_decisions"] == 0 and on_est["speed_m_per_s"] > 0.05
    assert runs["nominal_2d"]["columns"]["p_c_x"][-1] != runs["nominal_2d_estimate"]["columns"]["p_c_x"][-1]
