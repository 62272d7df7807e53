"""Binary knee commands ↔ the ``knee_cmd`` channel's knee target angles.

The dissertation's controllers (pattern generator, data-driven, the operator in the expert data) speak binary
commands per knee: 0 = relaxed, 1 = bent (servo at its extreme). The bus carries knee target angles, so that
the servo driver and the estimator need not know a controller's vocabulary. The two meet through the robot
file: a binary command is the servo's relaxed/bent command angle, and its knee target is the knee angle the
tendon four-bar gives for that servo angle (``ballu_rt.model.four_bar``). Back from angles, a target nearer
the bent angle than the relaxed one is "bent".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class KneeCommandMap:
    relaxed_knee_rad: float
    bent_knee_rad: float

    @classmethod
    def from_robot(cls, robot: Any) -> KneeCommandMap:
        from ballu_rt.model.four_bar import FourBar

        servos = robot.servos
        relaxed, bent = FourBar.from_robot(robot).knee_angle(
            np.array([servos.relaxed_command_rad, servos.bent_command_rad]))
        return cls(float(relaxed), float(bent))

    def to_targets(self, left: int, right: int) -> np.ndarray:
        """Knee target angles (left, right) for binary commands."""
        return np.array([self.bent_knee_rad if c else self.relaxed_knee_rad for c in (left, right)])

    def to_binary(self, targets: Any) -> tuple[int, int]:
        """Binary commands (left, right) for knee target angles."""
        middle = 0.5 * (self.relaxed_knee_rad + self.bent_knee_rad)
        left, right = (int(float(t) > middle) for t in targets)
        return left, right
