"""Leg forward kinematics and Jacobians (dissertation Appendix A.2): hip and knee angles → knee and foot.

Frame: the pelvis frame, origin at the pelvis centre, x forward, y left, z up; the hips sit at y = ±l_pelvis/2
(+ left leg, − right leg). Each leg is a double pendulum in its sagittal (x–z) plane:

- ``q_h`` (hip): the femur's angle from straight down, positive swings the knee forward,
  knee = hip + l_femur·(sin q_h, 0, −cos q_h)   (A.2's x_knee = l_femur·cos(−π/2 + q_h));
- ``q_k`` (knee): the bend, 0 = straight leg, positive folds the foot backwards (the tendon behind the tibia
  pulls it that way, §2.2.6), foot = knee + l_tibia·(sin(q_h − q_k), 0, −cos(q_h − q_k)).

In MuJoCo terms: hip hinge axis (0, −1, 0), knee hinge axis (0, 1, 0). The printed A.2 mixes signs (its z_knee
is +l·cos q_h, i.e. above the hip, and its Jacobian is not the derivative of its x); here the Jacobians are
the exact derivatives of these positions, which the tests check by finite differences.
All functions broadcast over numpy arrays of angles; points have shape (..., 3), Jacobians (..., 3, 2) with
columns (∂/∂q_h, ∂/∂q_k).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

if TYPE_CHECKING:
    from ballu_rt.robot import Robot

ArrayLike = float | np.ndarray
Side = Literal["left", "right"]


def _direction(angle: np.ndarray) -> np.ndarray:
    """Unit vector at ``angle`` from straight down, rotating towards +x: (sin a, 0, −cos a)."""
    return np.stack([np.sin(angle), np.zeros_like(angle), -np.cos(angle)], axis=-1)


def _direction_derivative(angle: np.ndarray) -> np.ndarray:
    return np.stack([np.cos(angle), np.zeros_like(angle), np.sin(angle)], axis=-1)


@dataclass(frozen=True)
class LegKinematics:
    """Lengths in metres: femur (hip → knee), tibia (knee → foot contact), pelvis (hip → hip)."""

    femur_length_m: float
    tibia_length_m: float
    pelvis_length_m: float

    @classmethod
    def from_robot(cls, robot: Robot) -> LegKinematics:
        return cls(femur_length_m=robot.femurs.length_m, tibia_length_m=robot.tibias.length_m,
                   pelvis_length_m=robot.pelvis.length_m)

    def hip(self, side: Side, shape: tuple[int, ...] = ()) -> np.ndarray:
        y = {"left": 0.5, "right": -0.5}[side] * self.pelvis_length_m
        return np.broadcast_to(np.array([0.0, y, 0.0]), (*shape, 3)).copy()

    def knee(self, q_hip: ArrayLike, side: Side = "left") -> np.ndarray:
        q_h = np.asarray(q_hip, dtype=float)
        return self.hip(side, q_h.shape) + self.femur_length_m * _direction(q_h)

    def foot(self, q_hip: ArrayLike, q_knee: ArrayLike, side: Side = "left") -> np.ndarray:
        q_h, q_k = np.broadcast_arrays(np.asarray(q_hip, dtype=float), np.asarray(q_knee, dtype=float))
        return self.knee(q_h, side) + self.tibia_length_m * _direction(q_h - q_k)

    def point_on_femur(self, q_hip: ArrayLike, distance_from_knee_m: float, side: Side = "left"
                       ) -> np.ndarray:
        """A point on the femur axis, ``distance_from_knee_m`` from the knee towards the hip."""
        q_h = np.asarray(q_hip, dtype=float)
        return self.knee(q_h, side) - distance_from_knee_m * _direction(q_h)

    def point_on_tibia(self, q_hip: ArrayLike, q_knee: ArrayLike, distance_from_knee_m: float,
                       side: Side = "left") -> np.ndarray:
        """A point on the tibia axis, ``distance_from_knee_m`` from the knee towards the foot."""
        q_h, q_k = np.broadcast_arrays(np.asarray(q_hip, dtype=float), np.asarray(q_knee, dtype=float))
        return self.knee(q_h, side) + distance_from_knee_m * _direction(q_h - q_k)

    def knee_jacobian(self, q_hip: ArrayLike) -> np.ndarray:
        """∂knee/∂(q_h, q_k), shape (..., 3, 2); the knee does not move with q_k."""
        q_h = np.asarray(q_hip, dtype=float)
        column_h = self.femur_length_m * _direction_derivative(q_h)
        return np.stack([column_h, np.zeros_like(column_h)], axis=-1)

    def foot_jacobian(self, q_hip: ArrayLike, q_knee: ArrayLike) -> np.ndarray:
        """∂foot/∂(q_h, q_k), shape (..., 3, 2)."""
        q_h, q_k = np.broadcast_arrays(np.asarray(q_hip, dtype=float), np.asarray(q_knee, dtype=float))
        tibia = self.tibia_length_m * _direction_derivative(q_h - q_k)
        column_h = self.femur_length_m * _direction_derivative(q_h) + tibia
        return np.stack([column_h, -tibia], axis=-1)

    def foot_velocity(self, q_hip: ArrayLike, q_knee: ArrayLike, dq_hip: ArrayLike, dq_knee: ArrayLike
                      ) -> np.ndarray:
        """d foot/dt = J_foot(q)·q̇."""
        dq = np.stack(np.broadcast_arrays(np.asarray(dq_hip, dtype=float), np.asarray(dq_knee, dtype=float)),
                      axis=-1)
        return np.einsum("...ij,...j->...i", self.foot_jacobian(q_hip, q_knee), dq)

    def hip_angle_for_foot_below_hip(self, q_knee: ArrayLike) -> np.ndarray:
        """The q_h that puts the foot straight below the hip for a knee bend (the spring-design pose)."""
        q_k = np.asarray(q_knee, dtype=float)
        lf, lt = self.femur_length_m, self.tibia_length_m
        # l_f sin q_h + l_t sin(q_h − q_k) = 0  ⇔  tan q_h = l_t sin q_k / (l_f + l_t cos q_k)
        return np.arctan2(lt * np.sin(q_k), lf + lt * np.cos(q_k))
