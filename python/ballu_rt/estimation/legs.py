"""Feet, contacts and leg odometry from the joint encoders (Appendix A.2, ``ballu_rt.model.leg_kinematics``).

- Joint angles are the encoders' (``joint_enc``: left hip, right hip, left knee, right knee); rates are their
  finite differences, low-passed with ``estimator.joint_rate_time_constant_s`` (one count per sample is
  0.3 rad/s of noise at 200 Hz).
- A foot's contact point is the A.2 foot (the centre of the foot's sphere) ``contact.foot_radius_m`` below it,
  in the world: ``p_pelvis + R·foot(q)`` − r·e_z.
- Contact (§3.2's phases, from the kinematics and the motion): touchdown when the contact point is within
  ``estimator.contact_height_m`` of the floor and moves slower than ``estimator.contact_speed_m_per_s``;
  lift-off when it rises above that height.
- Leg odometry: a foot in contact stays where it touched down (its anchor, taken from the estimate at
  touchdown), so the pelvis is at ``anchor − R·foot(q)`` horizontally, and on the floor at z = 0 its height
  is ``r − (R·foot(q))_z`` of the foot lowest under it: both are measurements for the pelvis filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ballu_rt.model.leg_kinematics import LegKinematics


@dataclass(frozen=True)
class LegConfig:
    kinematics: LegKinematics
    foot_radius_m: float
    contact_height_m: float
    contact_speed_m_per_s: float
    rate_time_constant_s: float

    @classmethod
    def from_robot(cls, robot: object) -> LegConfig:
        e = robot.estimator  # type: ignore[attr-defined]
        return cls(kinematics=LegKinematics.from_robot(robot), foot_radius_m=robot.contact.foot_radius_m,  # type: ignore[attr-defined,arg-type]
                   contact_height_m=e.contact_height_m, contact_speed_m_per_s=e.contact_speed_m_per_s,
                   rate_time_constant_s=e.joint_rate_time_constant_s)


class Legs:
    """Joint angles and rates, feet in the pelvis frame, contacts and odometry anchors."""

    def __init__(self, config: LegConfig) -> None:
        self.config = config
        self.angle = np.full(4, math.nan)   # left hip, right hip, left knee, right knee
        self.rate = np.zeros(4)
        self.valid = np.zeros(4, dtype=bool)
        self._last_t_ns = -1
        self.feet_pelvis = np.full((2, 3), math.nan)   # A.2 feet (sphere centres), pelvis frame
        self._r_feet = np.full((2, 3), math.nan)   # R·foot at the last estimate, and its time
        self._feet_t_ns = -1
        self._foot_vel = np.zeros((2, 3))          # d/dt R·foot, low-passed
        self.contact = [False, False]
        self.anchor = np.full((2, 3), math.nan)        # world contact point of each foot in contact
        self.samples = 0

    def update_encoders(self, t_ns: int, angle_rad: Any, valid: Any) -> None:
        """One ``joint_enc`` sample (plain floats: it runs at the encoder rate, 200 Hz)."""
        angles = [float(v) for v in angle_rad]
        oks = [bool(v) for v in valid]
        old_a, old_r, old_ok = self.angle.tolist(), self.rate.tolist(), self.valid.tolist()
        dt = (t_ns - self._last_t_ns) * 1e-9 if self._last_t_ns >= 0 and t_ns > self._last_t_ns else 0.0
        k = dt / (self.config.rate_time_constant_s + dt)
        two_pi = 2.0 * math.pi
        for j in range(4):
            if not oks[j]:
                angles[j] = old_a[j]          # keep the last good angle; its group is invalid
                old_r[j] = 0.0
            elif dt > 0.0 and old_ok[j]:
                diff = (angles[j] - old_a[j] + math.pi) % two_pi - math.pi   # one turn: wrap
                old_r[j] += k * (diff / dt - old_r[j])
        self.angle[:] = angles
        self.rate[:] = old_r
        self.valid[:] = [ok and math.isfinite(a) for ok, a in zip(oks, angles, strict=True)]
        self._last_t_ns = t_ns
        self.samples += 1

    def compute_feet(self) -> None:
        """The feet in the pelvis frame for the newest angles: once per estimate, not per encoder sample."""
        k_m = self.config.kinematics
        feet = k_m.foot(self.angle[:2], self.angle[2:], "left")   # both legs in one call; the right hip's y:
        feet[1, 1] = k_m.hip("right")[1]
        ok = self.valid[:2] & self.valid[2:]
        self.feet_pelvis = np.where(ok[:, None], feet, math.nan)

    def leg_valid(self, leg: int) -> bool:
        return bool(self.valid[leg] and self.valid[2 + leg])

    def feet_world(self, pelvis_pos: np.ndarray, rotation: np.ndarray) -> np.ndarray:
        """Each foot's contact point in the world (NaN for a leg without valid encoders)."""
        out = pelvis_pos + self.feet_pelvis @ rotation.T
        out[:, 2] -= self.config.foot_radius_m
        return out

    def update_contacts(self, t_ns: int, pelvis_pos: np.ndarray, pelvis_vel: np.ndarray, rotation: np.ndarray
                        ) -> list[bool]:
        """Contacts from the kinematics and the vertical motion; anchors set at touchdown, cleared at
        lift-off.

        A foot's velocity is the pelvis's plus the change of R·foot between estimates, low-passed as the
        joint rates are (``joint_rate_time_constant_s``: one encoder count at the foot, per period, is
        0.15 m/s). A foot touches down when it is low and slow, horizontally too (at mid-swing the foot
        passes close to the floor with no vertical speed, fast forward: not an anchor), and stays in contact
        while it is low."""
        c = self.config
        r_feet = self.feet_pelvis @ rotation.T
        feet = pelvis_pos + r_feet
        feet[:, 2] -= c.foot_radius_m
        dt = (t_ns - self._feet_t_ns) * 1e-9 if self._feet_t_ns >= 0 else 0.0
        for leg in (0, 1):
            if not self.leg_valid(leg):
                self.contact[leg] = False
                self.anchor[leg] = math.nan
                continue
            if dt > 0.0 and math.isfinite(self._r_feet[leg, 0]):
                k = dt / (c.rate_time_constant_s + dt)   # the joint rates' low-pass, on the foot's motion
                self._foot_vel[leg] += k * ((r_feet[leg] - self._r_feet[leg]) / dt - self._foot_vel[leg])
            vx = float(pelvis_vel[0]) + self._foot_vel[leg, 0]
            vz = float(pelvis_vel[2]) + self._foot_vel[leg, 2]
            low = feet[leg, 2] < c.contact_height_m
            slow = math.hypot(vx, vz) < c.contact_speed_m_per_s
            touching = bool(low and (slow or self.contact[leg]))  # a foot on the floor stays on it while low
            if touching and not self.contact[leg]:
                self.anchor[leg] = feet[leg]
                self.anchor[leg, 2] = 0.0
            elif not touching:
                self.anchor[leg] = math.nan
            self.contact[leg] = touching
        self._feet_t_ns = t_ns
        self._r_feet = r_feet
        return self.contact

    def odometry(self) -> np.ndarray | None:
        """The pelvis position the feet in contact imply, or None without contact: x, y from the anchors
        (the mean over the feet in contact), z from the foot lowest under the pelvis (the one that carries
        it: a foot being lifted implies a pelvis too low). For the rotation of the last
        ``update_contacts``."""
        xy, lowest = [], math.inf
        for leg in (0, 1):
            if self.leg_valid(leg):
                r_foot = self._r_feet[leg]
                lowest = min(lowest, float(r_foot[2]))
                if self.contact[leg]:
                    xy.append(self.anchor[leg, :2] - r_foot[:2])
        if not xy:
            return None
        p = np.empty(3)
        p[:2] = xy[0] if len(xy) == 1 else 0.5 * (xy[0] + xy[1])
        p[2] = self.config.foot_radius_m - lowest
        return p
