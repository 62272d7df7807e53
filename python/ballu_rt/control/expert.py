"""The automated expert: a feedback walking controller built on §3.2, standing in for the human teleoperators.

It uses the two phases the way the operators did (§3.2.4–3.2.6):

* **double support raises the pelvis** (§3.2.4.1): DS lasts until the pelvis has risen to the height band's
  top, or has stopped rising, and at least ``ds_min_s``;
* **single support lowers it and gains speed** (§3.2.4.2, §3.2.5): the hind leg is lifted and swings; SS ends
  when the swing foot has reached the footstep target of Eq. 3.2 measured from the pelvis,
  x_f = ½·v·T_s − k_v·(v − v_des) (BALLU's sign: a slow robot steps further, a fast one closer), or earlier
  when the pelvis sinks to the band's bottom (a sink-down is the one "fall" BALLU has, §3.2.2);
* legs alternate, actuation is binary.

For data collection (§4.2.1) it also *perturbs* phases on purpose: with probability ``perturb_probability`` a
phase is lengthened (held ``lengthen`` times longer than the feedback rule says) or shortened (cut at
``shorten`` times the recent duration of that phase type); the phases after it are the recoveries. Each sample
is labelled with the perturbation mode of its phase.

numpy only, so it could run on the robot as a baseline controller too.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

NONE, LENGTHENED, SHORTENED = 0, 1, 2
LIFTED_M = 0.01
"""A foot this high above the floor is in the air (the swing foot)."""
PERTURBATIONS = ("none", "lengthened", "shortened")


@dataclass(frozen=True)
class ExpertParams:
    speed_mps: float = 0.18
    z_top_m: float = 0.66            # DS ends when the pelvis is this high ...
    z_bottom_m: float = 0.56         # ... SS ends early when it sinks this low
    ds_min_s: float = 0.15
    ds_max_s: float = 1.2
    ss_min_s: float = 0.35
    ss_max_s: float = 1.4
    ss_nominal_s: float = 0.7        # swing time at the commanded speed
    swing_time_gain_s2_per_m: float = 3.0  # k_T: how much longer the swing when too fast
    step_gain_s: float = 0.8         # k_v of Eq. 3.2
    step_offset_m: float = 0.1       # added to x_f: BALLU's feet stay behind the pelvis (§3.2.1)
    perturb_probability: float = 0.0
    lengthen: tuple[float, float] = (1.3, 2.2)
    shorten: tuple[float, float] = (0.3, 0.7)

    def footstep_target_m(self, v_mps: float, t_ss: float) -> float:
        """Eq. 3.2: where the swing foot should be, ahead of the pelvis, when it is put down."""
        return 0.5 * v_mps * t_ss - self.step_gain_s * (v_mps - self.speed_mps) + self.step_offset_m


@dataclass
class Expert:
    """Knee commands from the §3.2 feedback rules (plus deliberate perturbations when asked)."""

    params: ExpertParams = field(default_factory=ExpertParams)
    first_leg: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._phase = 0                 # 0 DS / 1 SS
        self._start_s = 0.0
        self._swing = -1
        self._next_swing = self.first_leg
        self._mode = NONE
        self._factor = 1.0
        self._rule_met_s: float | None = None
        self._recent = {0: self.params.ds_min_s + 0.2, 1: self.params.ss_nominal_s}
        self._started = False
        self._speed = self.params.speed_mps   # v̄: mean speed over the last step cycle
        self._cycle_start: tuple[float, float] | None = None
        self._x = 0.0

    # -- what the collector records ------------------------------------------------------------------------
    @property
    def phase(self) -> int:
        return self._phase

    @property
    def swing_leg(self) -> int:
        """The actuated leg in SS, -1 in DS."""
        return self._swing

    @property
    def role_leg(self) -> int:
        """The role-S leg (``control.state``): the actuated leg in SS, the next one to swing in DS."""
        return self._swing if self._phase == 1 else self._next_swing

    @property
    def perturbation(self) -> int:
        return self._mode

    # -- the loop --------------------------------------------------------------------------------------------
    def command(self, t_s: float, obs: Mapping[str, float]) -> tuple[int, int]:
        self._x = obs["p_c_x"]
        if not self._started:
            self._started = True
            self._begin(0, t_s)
        elapsed = t_s - self._start_s
        if self._should_end(elapsed, t_s, obs):
            self._recent[self._phase] = elapsed
            self._begin(1 - self._phase, t_s)
        if self._phase == 0:
            return 0, 0
        return (1, 0) if self._swing == 0 else (0, 1)

    __call__ = command

    def _begin(self, phase: int, t_s: float) -> None:
        self._phase, self._start_s, self._rule_met_s = phase, t_s, None
        self._lifted = False
        if phase == 0:
            if self._cycle_start is not None and t_s > self._cycle_start[0]:
                self._speed = (self._x - self._cycle_start[1]) / (t_s - self._cycle_start[0])
            self._cycle_start = (t_s, self._x)
        if phase == 1:
            self._swing, self._next_swing = self._next_swing, 1 - self._next_swing
        else:
            self._swing = -1
        p = self.params
        self._mode, self._factor = NONE, 1.0
        if p.perturb_probability > 0 and self._rng.random() < p.perturb_probability:
            if self._rng.random() < 0.5:
                self._mode, self._factor = LENGTHENED, float(self._rng.uniform(*p.lengthen))
            else:
                self._mode, self._factor = SHORTENED, float(self._rng.uniform(*p.shorten))

    def _rule(self, elapsed: float, obs: Mapping[str, float]) -> bool:
        """The unperturbed §3.2 exit condition of the current phase."""
        p = self.params
        z, vz = obs["p_c_z"], obs["v_c_z"]
        if self._phase == 0:
            if elapsed < p.ds_min_s:
                return False
            return z >= p.z_top_m or (vz <= 0.0 and elapsed >= 2 * p.ds_min_s) or elapsed >= p.ds_max_s
        if elapsed < p.ss_min_s:
            return False
        swing_x = _swing_foot_x(obs) - obs["p_c_x"]
        self._lifted |= max(obs["p_FF_z"], obs["p_HF_z"]) >= LIFTED_M
        t_ss = self.swing_time_s()
        reached = self._lifted and swing_x >= p.footstep_target_m(self._speed, t_ss)
        return reached or elapsed >= t_ss or z <= p.z_bottom_m

    def swing_time_s(self) -> float:
        """§3.2.5's swing-time lever: T_ss = T_0 − k_T·(v_des − v̄), within [ss_min_s, ss_max_s].

        In this model a swing held past its forward apex costs speed (the leg swings back, the step shrinks),
        so a robot slower than commanded swings shorter and one faster than commanded swings longer.
        """
        p = self.params
        t = p.ss_nominal_s - p.swing_time_gain_s2_per_m * (p.speed_mps - self._speed)
        return float(np.clip(t, p.ss_min_s, p.ss_max_s))

    def _should_end(self, elapsed: float, t_s: float, obs: Mapping[str, float]) -> bool:
        p = self.params
        hard_max = p.ds_max_s if self._phase == 0 else p.ss_max_s
        if self._mode == SHORTENED:
            return elapsed >= max(0.05, self._factor * self._recent[self._phase])
        if self._mode == LENGTHENED:
            if self._rule_met_s is None and self._rule(elapsed, obs):
                self._rule_met_s = max(elapsed, 1e-3)
            return self._rule_met_s is not None and elapsed >= min(self._factor * self._rule_met_s,
                                                                   self._factor * hard_max)
        return self._rule(elapsed, obs)


def _swing_foot_x(obs: Mapping[str, float]) -> float:
    """The swing foot's x: the lifted (higher) foot once it is off the floor, the hind foot before."""
    if max(obs["p_FF_z"], obs["p_HF_z"]) < LIFTED_M:
        return obs["p_HF_x"]
    return obs["p_FF_x"] if obs["p_FF_z"] >= obs["p_HF_z"] else obs["p_HF_x"]
