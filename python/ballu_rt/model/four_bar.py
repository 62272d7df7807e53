"""The knee's tendon four-bar (dissertation Appendix A.1): servo angle → knee angle, velocity, acceleration.

Loop (A.1): r_t + r_m = r_f + r_s, in a frame fixed to the tibia with its origin at the knee pivot K and +x
along the tibia towards the servo axis S (|KS| = r_t). The servo arm (S → arm tip P, length r_m) is at angle
θ4, the femur's tendon attachment (K → F, length r_f, on the femur axis) at θ2, the tendon (F → P, length r_s)
at θ3. The joint angles are θ_k = π − θ2 (knee bend: 0 = straight, positive = bent) and θ_m = π − θ4 (servo:
0 = arm pointing back at the knee = tendon slackest). F lies on the +y side (the inside of the bent knee).

The tendon only pulls: ``knee_angle(θ_m)`` is the knee angle with the tendon taut, i.e. the straightest the
knee can be at that servo angle; the spring holds it there unless a load bends it further (slack tendon).
Angles are radians; every function takes numpy arrays.

Two corrections to the printed appendix: (A.2)'s θ2 = atan2(cos, sin) has its arguments swapped (it is
atan2(sin, cos) = atan2(y − r_s sin θ3, x − r_s cos θ3)), and (A.4)'s sines read sin(θ4 − θ3), sin(θ2 − θ3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ballu_rt.robot import Robot

ArrayLike = float | np.ndarray


class FourBarError(ValueError):
    """The linkage cannot close for the given angle (tendon too short or too long)."""


@dataclass(frozen=True)
class FourBarState:
    """Angles (rad), velocities (rad/s) and accelerations (rad/s²) of one four-bar configuration."""

    theta2: np.ndarray
    theta3: np.ndarray
    theta4: np.ndarray
    knee_angle: np.ndarray
    knee_velocity: np.ndarray | None = None
    knee_acceleration: np.ndarray | None = None
    tendon_angular_velocity: np.ndarray | None = None


@dataclass(frozen=True)
class FourBar:
    """Link lengths in metres: tibia r_t (knee → servo axis), servo arm r_m, femur lever r_f, tendon r_s."""

    r_t: float
    r_m: float
    r_f: float
    r_s: float

    @classmethod
    def from_robot(cls, robot: Robot) -> FourBar:
        """The robot's four-bar; the tendon length makes the relaxed servo hold the knee at its rest angle."""
        t = robot.tendons
        r_t, r_m, r_f = t.servo_axis_from_knee_m, robot.servos.arm_length_m, t.femur_attachment_from_knee_m
        r_s = float(tendon_distance(r_t, r_m, r_f, t.knee_angle_at_relaxed_servo_rad,
                                    robot.servos.relaxed_command_rad))
        return cls(r_t=r_t, r_m=r_m, r_f=r_f, r_s=r_s)

    @property
    def tendon_length_m(self) -> float:
        return self.r_s

    # ---- points in the tibia frame ----
    def arm_tip(self, servo_angle: ArrayLike) -> np.ndarray:
        """P = r_t + r_m e^{jθ4}, shape (..., 2)."""
        theta4 = np.pi - np.asarray(servo_angle, dtype=float)
        return np.stack([self.r_t + self.r_m * np.cos(theta4), self.r_m * np.sin(theta4)], axis=-1)

    def femur_attachment(self, knee_angle: ArrayLike) -> np.ndarray:
        """F = r_f e^{jθ2}, shape (..., 2)."""
        theta2 = np.pi - np.asarray(knee_angle, dtype=float)
        return np.stack([self.r_f * np.cos(theta2), self.r_f * np.sin(theta2)], axis=-1)

    def tendon_distance(self, knee_angle: ArrayLike, servo_angle: ArrayLike) -> np.ndarray:
        """|F − P|: equal to r_s when the tendon is taut, smaller when it is slack."""
        return np.linalg.norm(self.femur_attachment(knee_angle) - self.arm_tip(servo_angle), axis=-1)

    # ---- A.1.1 position ----
    def position(self, servo_angle: ArrayLike) -> FourBarState:
        """Knee angle with a taut tendon for a servo angle (A.3); FourBarError where it cannot close."""
        theta4 = np.pi - np.asarray(servo_angle, dtype=float)
        x = self.r_t + self.r_m * np.cos(theta4)
        y = self.r_m * np.sin(theta4)
        d = np.hypot(x, y)
        c = (x**2 + y**2 + self.r_s**2 - self.r_f**2) / (2.0 * self.r_s * d)
        if np.any(np.abs(c) > 1.0):
            raise FourBarError(f"four-bar cannot close at servo angle(s) {np.degrees(servo_angle)} deg "
                               f"(r_t={self.r_t}, r_m={self.r_m}, r_f={self.r_f}, r_s={self.r_s})")
        # The minus branch puts F on the +y side (θ2 in (0, π)), the knee bending the way the tendon pulls it.
        theta3 = np.arctan2(y, x) - np.arccos(c)
        theta2 = np.arctan2(y - self.r_s * np.sin(theta3), x - self.r_s * np.cos(theta3))
        return FourBarState(theta2=theta2, theta3=theta3, theta4=theta4, knee_angle=np.pi - theta2)

    def knee_angle(self, servo_angle: ArrayLike) -> np.ndarray:
        return self.position(servo_angle).knee_angle

    # ---- A.1.2 velocity ----
    def knee_velocity_ratio(self, servo_angle: ArrayLike) -> np.ndarray:
        """dθ_k/dθ_m (A.4): θ̇2 = θ̇4 · r_m sin(θ4 − θ3) / (r_f sin(θ2 − θ3)), and θ̇_k/θ̇_m = θ̇2/θ̇4."""
        s = self.position(servo_angle)
        return self.r_m * np.sin(s.theta4 - s.theta3) / (self.r_f * np.sin(s.theta2 - s.theta3))

    def velocity(self, servo_angle: ArrayLike, servo_velocity: ArrayLike) -> FourBarState:
        s = self.position(servo_angle)
        omega4 = -np.asarray(servo_velocity, dtype=float)
        omega2 = omega4 * self.r_m * np.sin(s.theta4 - s.theta3) / (self.r_f * np.sin(s.theta2 - s.theta3))
        omega3 = (omega4 * self.r_m * np.cos(s.theta4 - s.theta3)
                  - omega2 * self.r_f * np.cos(s.theta2 - s.theta3)) / self.r_s
        return FourBarState(theta2=s.theta2, theta3=s.theta3, theta4=s.theta4, knee_angle=s.knee_angle,
                            knee_velocity=-omega2, tendon_angular_velocity=omega3)

    # ---- A.1.3 acceleration ----
    def acceleration(self, servo_angle: ArrayLike, servo_velocity: ArrayLike,
                     servo_acceleration: ArrayLike) -> FourBarState:
        """Real part of (jα4 − ω4²) r_m e^{j(θ4−θ3)} = (jα2 − ω2²) r_f e^{j(θ2−θ3)} + (jα3 − ω3²) r_s,
        i.e. (A.5) solved for α2."""
        v = self.velocity(servo_angle, servo_velocity)
        omega4 = -np.asarray(servo_velocity, dtype=float)
        alpha4 = -np.asarray(servo_acceleration, dtype=float)
        omega2, omega3 = -v.knee_velocity, v.tendon_angular_velocity
        d4, d2 = v.theta4 - v.theta3, v.theta2 - v.theta3
        alpha2 = (alpha4 * self.r_m * np.sin(d4) + omega4**2 * self.r_m * np.cos(d4)
                  - omega2**2 * self.r_f * np.cos(d2) - omega3**2 * self.r_s) / (self.r_f * np.sin(d2))
        return FourBarState(theta2=v.theta2, theta3=v.theta3, theta4=v.theta4, knee_angle=v.knee_angle,
                            knee_velocity=v.knee_velocity, knee_acceleration=-alpha2,
                            tendon_angular_velocity=omega3)

    # ---- inverse: which servo angle gives this knee angle ----
    def servo_angle(self, knee_angle: ArrayLike) -> np.ndarray:
        """Servo angle θ_m in [0, π] at which the taut tendon holds the knee at ``knee_angle``.

        P lies on the circle of radius r_m about S and at distance r_s from F. Of the two intersections
        this returns the working branch, θ4 below the direction S → F, where turning the servo further bends
        the knee further. (Within a few degrees of θ_m = 0 the arm still swings towards F, so there θ_m and
        this inverse can differ: both hold the knee at the same angle.)
        """
        f = self.femur_attachment(knee_angle)
        s = np.array([self.r_t, 0.0])
        fs = f - s
        d = np.linalg.norm(fs, axis=-1)
        c = (d**2 + self.r_m**2 - self.r_s**2) / (2.0 * self.r_m * d)
        if np.any(np.abs(c) > 1.0):
            raise FourBarError(f"no servo angle holds the knee at {np.degrees(knee_angle)} deg")
        base = np.arctan2(fs[..., 1], fs[..., 0])
        theta4 = base - np.arccos(c)
        return np.pi - np.arctan2(np.sin(theta4), np.cos(theta4))


def tendon_distance(r_t: float, r_m: float, r_f: float, knee_angle: ArrayLike, servo_angle: ArrayLike
                    ) -> np.ndarray:
    """|F − P| for the given link lengths (the tendon length that would be taut at this configuration)."""
    return FourBar(r_t=r_t, r_m=r_m, r_f=r_f, r_s=1.0).tendon_distance(knee_angle, servo_angle)
