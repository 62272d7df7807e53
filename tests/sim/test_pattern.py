"""The pattern generator of section 4.5.1."""

from __future__ import annotations

import numpy as np
import pytest

from ballu_rt.control.pattern import PatternGenerator
from ballu_rt.errors import BalluError


def test_default_pattern_alternates_legs_with_dissertation_durations() -> None:
    gen = PatternGenerator()
    assert (gen.actuation_s, gen.rest_s) == (0.94, 0.31)
    t = np.arange(0.0, 2 * gen.period_s, 0.001)
    cmds = np.array([gen(x) for x in t])
    assert not np.any(cmds.sum(axis=1) == 2)  # never both legs
    left_on = np.count_nonzero(cmds[:, 0]) * 0.001
    right_on = np.count_nonzero(cmds[:, 1]) * 0.001
    assert left_on == pytest.approx(2 * 0.94, abs=0.003) and right_on == pytest.approx(2 * 0.94, abs=0.003)
    assert gen(0.5) == (1, 0) and gen(1.0) == (0, 0) and gen(1.5) == (0, 1) and gen(2.3) == (0, 0)
    assert PatternGenerator(first_leg="right")(0.5) == (0, 1)
    assert PatternGenerator(start_delay_s=1.0)(0.5) == (0, 0)


@pytest.mark.parametrize("kwargs", [{"actuation_s": 0}, {"rest_s": -1}, {"first_leg": "middle"}])
def test_bad_parameters_are_rejected(kwargs) -> None:
    with pytest.raises(BalluError):
        PatternGenerator(**kwargs)
