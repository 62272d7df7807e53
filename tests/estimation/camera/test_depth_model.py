"""The simulated depth error (ballu_rt.sim.camera.with_depth_error): stereo σ_z = z²·s/(f·b), the depth unit,
the range, holes — each knob of the rig's depth_noise and camera range."""

from __future__ import annotations

import dataclasses

import numpy as np

from ballu_rt.estimation.camera.rig import load_rig
from ballu_rt.sim.camera import with_depth_error

RIG = load_rig()


def test_stereo_error_grows_with_the_square_of_depth() -> None:
    rng = np.random.default_rng(0)
    for z in (1.0, 3.0):
        depth = with_depth_error(np.full((400, 400), z, np.float32), RIG, rng)
        ok = depth > 0
        expected = z * z * RIG.depth_noise.subpixel_rms_px / (RIG.depth_noise.depth_focal_px *
                                                              RIG.depth_noise.baseline_m)
        assert abs(depth[ok].std() / expected - 1.0) < 0.05, (z, depth[ok].std(), expected)
        assert abs(depth[ok].mean() - z) < 0.01
        assert abs((~ok).mean() - RIG.depth_noise.invalid_fraction) < 0.005


def test_the_depth_unit_quantises_and_zero_turns_it_off() -> None:
    rng = np.random.default_rng(1)
    quiet = dataclasses.replace(RIG, depth_noise=dataclasses.replace(RIG.depth_noise, subpixel_rms_px=0.0,
                                                                     invalid_fraction=0.0))
    exact = np.full((10, 10), 2.0004, np.float32)
    assert np.allclose(with_depth_error(exact, quiet, rng), 2.000, atol=1e-6)
    raw = dataclasses.replace(quiet, depth_noise=dataclasses.replace(quiet.depth_noise, depth_unit_m=0.0))
    assert np.allclose(with_depth_error(exact, raw, rng), 2.0004, atol=1e-6)


def test_out_of_range_and_background_have_no_depth() -> None:
    rng = np.random.default_rng(2)
    quiet = dataclasses.replace(RIG, depth_noise=dataclasses.replace(RIG.depth_noise, subpixel_rms_px=0.0,
                                                                     invalid_fraction=0.0))
    depth = np.array([[0.0, 0.1, 2.0, 20.0]], np.float32)
    assert np.array_equal(with_depth_error(depth, quiet, rng), [[0.0, 0.0, 2.0, 0.0]])
