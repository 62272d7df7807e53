"""The controller process's policy choice: a data-driven controller that cannot run becomes the pattern
generator, with the reason named; a valid one runs, and keeps the knees relaxed until a state arrives."""

from __future__ import annotations

import numpy as np

from ballu_rt.control.duration_model import ControllerModel, DurationModel
from ballu_rt.control.pattern import PatternGenerator
from ballu_rt.control.policy import make_policy
from ballu_rt.control.state import SOURCE_FIELDS
from ballu_rt.learn.features import StateDefinition


def model_file(path, ds_features=("p_cz[in]", "p_cz[out]"), ss_features=("v_cx[in]", "v_cx[out]")):
    rng = np.random.default_rng(0)
    models = {}
    for phase, names in (("DS", ds_features), ("SS", ss_features)):
        d = StateDefinition.from_names(phase, list(names))
        n = len(names)
        models[phase] = DurationModel(d, [rng.standard_normal((4, n)).astype(np.float32),
                                          rng.standard_normal((1, 4)).astype(np.float32)],
                                      [np.zeros(4, np.float32), np.zeros(1, np.float32)],
                                      np.zeros(n), np.ones(n), 0.5, 0.1, (0.1, 1.5))
    desired = {"DS": {"v_cx": (0.0, 1.0), "p_cz": (0.65, 0.0)}, "SS": {"v_cx": (0.0, 1.0)}}
    return ControllerModel(models, desired, {"t_DS_s": 0.3, "t_SS_s": 0.9}).save(path)


def test_missing_model_falls_back_to_the_pattern(tmp_path):
    logged = []
    pattern = PatternGenerator()
    p = make_policy("data-driven", pattern=pattern, model=str(tmp_path / "none.npz"),
                    state_fields=list(SOURCE_FIELDS), log=logged.append)
    assert p.name == "pattern" and "none.npz" in p.problem and "pattern generator" in logged[0]
    assert [p(t, None) for t in (0.0, 0.5, 1.0, 1.5)] == [pattern(t) for t in (0.0, 0.5, 1.0, 1.5)]


def test_state_channel_without_a_needed_field_falls_back(tmp_path):
    path = model_file(tmp_path / "c.npz")
    fields = [f for f in SOURCE_FIELDS if f != "v_c_x"]
    p = make_policy("data-driven", model=str(path), state_fields=fields, log=lambda m: None)
    assert p.name == "pattern" and "v_c_x" in p.problem


def test_damaged_model_falls_back(tmp_path):
    path = model_file(tmp_path / "c.npz")
    path.write_bytes(path.read_bytes()[:200])
    p = make_policy("data-driven", model=str(path), state_fields=list(SOURCE_FIELDS), log=lambda m: None)
    assert p.name == "pattern" and "truncated" in p.problem


def test_valid_model_runs_and_waits_for_the_state(tmp_path):
    path = model_file(tmp_path / "c.npz")
    p = make_policy("data-driven", model=str(path), state_fields=list(SOURCE_FIELDS), log=lambda m: None)
    assert p.name == "data-driven" and p.problem is None
    assert p(0.0, None) == (0, 0)
    state = dict.fromkeys(SOURCE_FIELDS, 0.0)
    state.update(p_c_z=0.6, v_c_x=0.1)
    cmds = {p(i * 0.01, state) for i in range(400)}
    assert cmds <= {(0, 0), (1, 0), (0, 1)} and {(1, 0), (0, 1)} <= cmds
    assert p.controller.fallbacks == 0
