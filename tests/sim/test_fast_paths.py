"""The simulator's fast paths give exactly what the plain ones give."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ballu_rt.control.pattern import PatternGenerator
from ballu_rt.robot import load_robot
from ballu_rt.sim.simulator import BalluSim


@pytest.mark.parametrize("mode", ["2d", "3d"])
def test_skipping_sensors_in_substeps_leaves_the_trajectory_bit_identical(mode: str) -> None:
    """``step`` evaluates sensors only in a period's last physics step; plain ``mj_step`` evaluates all."""
    fast, plain = BalluSim("ballu2", mode), BalluSim("ballu2", mode)
    fast.reset(seed=2)
    plain.reset(seed=2)
    gen = PatternGenerator()
    for k in range(150):  # 1.5 s: a full actuation, the rest and the start of the other leg
        cmd = gen(k * fast.control_period_s)
        fast.step(cmd)
        plain.set_knee_command(cmd)
        plain._update_drag()  # once per control period, as step does
        mujoco.mj_step(plain.model, plain.data, nstep=plain.substeps)
        np.testing.assert_array_equal(fast.data.qpos, plain.data.qpos)
        np.testing.assert_array_equal(fast.data.qvel, plain.data.qvel)
        np.testing.assert_array_equal(fast.data.sensordata, plain.data.sensordata)
    assert fast.model.opt.disableflags == plain.model.opt.disableflags == 0  # flags restored


def test_scalar_drag_lookup_equals_the_table() -> None:
    table = load_robot("ballu2").drag.table
    lookup = table.scalar_lookup()
    rng = np.random.default_rng(0)
    # Inside the table, on its grid lines, and far outside it (clamped).
    pitch = np.concatenate([rng.uniform(-0.9, 0.9, 200), np.radians(table.pitch_deg)])
    on_grid_yaw = np.resize(table.yaw_deg, table.pitch_deg.size)
    yaw = np.concatenate([rng.uniform(-0.2, 0.2, 200), np.radians(on_grid_yaw)])
    expected = table.scale_at(pitch, yaw)
    got = np.array([lookup(float(p), float(y)) for p, y in zip(pitch, yaw, strict=True)])
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=0)
