"""The state record (``robot_state`` in config/channels.yaml) and the observation, both ways, in one place.

Every state source fills a ``robot_state`` record; every controller reads one. This module is the one map
between that record and the Table 4.1 observation (``ballu_rt.state.observation``):

- ``fill_record`` writes a record from an observation vector plus what the observation does not hold (the
  orientation quaternion, angular velocity, 3D balloon state, foot tips, contact phase): the simulator
  bridge's truth and its perfect-estimator ``state``;
- ``observation_from_record`` reads a record back into an observation vector (a dict with
  ``observation_dict``). A group whose ``*_valid`` flag is clear gives NaN for its variables, so a controller
  sees "unknown", never a stale or made-up number; the derived variables (Euler angles, front/hind foot) are
  computed with the same formulas as the simulator's read-out, so the round trip is exact. Front and hind
  foot are taken along the pelvis heading (its yaw); a source without an orientation (the camera tracker:
  three LEDs give positions only) gets them along world x, the walking direction at reset.

numpy only: runs on the robot.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ballu_rt.errors import BalluError
from ballu_rt.state.observation import FIELD_INDEX, OBSERVATION_FIELDS, euler_zyx, front_and_hind_feet

RECORD = "robot_state"
"""The record type of the ``state`` and ``sim_truth`` channels."""

SOURCE_SIM_TRUTH, SOURCE_ESTIMATOR, SOURCE_CAMERA = 1, 2, 3
SOURCES = {SOURCE_SIM_TRUTH: "simulator truth", SOURCE_ESTIMATOR: "on-board estimator",
           SOURCE_CAMERA: "camera tracker"}
PHASE_DS, PHASE_SS, PHASE_AIR = 0, 1, 2
PHASES = {"DS": PHASE_DS, "SS": PHASE_SS, "AIR": PHASE_AIR}

#: joint_valid's order: left hip, right hip, left knee, right knee, left motor, right motor.
JOINTS = (("q_h", "hip"), ("q_k", "knee"), ("q_m", "motor"))
_SIDES = ("L", "R")

_I = FIELD_INDEX
_N = len(OBSERVATION_FIELDS)


def _pair(obs: Any, prefix: str) -> tuple[float, float]:
    return obs[_I[f"{prefix}_L"]], obs[_I[f"{prefix}_R"]]


def fill_record(rec: np.ndarray, obs: np.ndarray, *, t_ns: int, source: int, phase: int,
                pelvis_quat_wxyz: Any, pelvis_omega_rad_per_s: Any, pelvis_acc_m_per_s2: Any,
                balloon_pos_m: Any, balloon_vel_m_per_s: Any, foot_pos_m: Any) -> np.ndarray:
    """Write every field of the ``robot_state`` record ``rec`` (a 0-d array) from an exact observation
    ``obs`` (``OBSERVATION_FIELDS`` order) and the rest; every group valid, covariances zero (exact)."""
    rec["t_ns"] = t_ns
    rec["source"] = source
    rec["pelvis_valid"] = rec["orientation_valid"] = rec["balloon_valid"] = True
    rec["feet_valid"] = rec["contact_valid"] = True
    rec["joint_valid"] = True
    rec["pelvis_pos_m"] = obs[_I["p_c_x"]:_I["p_c_z"] + 1]
    rec["pelvis_vel_m_per_s"] = obs[_I["v_c_x"]:_I["v_c_z"] + 1]
    rec["pelvis_acc_m_per_s2"] = pelvis_acc_m_per_s2
    rec["pelvis_pos_cov_m2"] = 0.0
    rec["pelvis_vel_cov_m2_per_s2"] = 0.0
    rec["pelvis_quat_wxyz"] = pelvis_quat_wxyz
    rec["pelvis_omega_rad_per_s"] = pelvis_omega_rad_per_s
    rec["orientation_cov_rad2"] = 0.0
    rec["balloon_pos_m"] = balloon_pos_m
    rec["balloon_vel_m_per_s"] = balloon_vel_m_per_s
    rec["neck_rad"] = obs[_I["q_n"]]
    rec["neck_rate_rad_per_s"] = obs[_I["w_n"]]
    for (q, name) in JOINTS:
        rec[f"{name}_rad"] = _pair(obs, q)
        rec[f"{name}_rate_rad_per_s"] = _pair(obs, "w" + q[1:])
    rec["foot_pos_m"] = foot_pos_m
    rec["foot_contact"] = (obs[_I["contact_L"]] > 0.5, obs[_I["contact_R"]] > 0.5)
    rec["phase"] = phase
    rec["phase_time_s"] = obs[_I["t_phase"]]
    rec["knee_bent_cmd"] = (obs[_I["cmd_L"]] > 0.5, obs[_I["cmd_R"]] > 0.5)
    rec["knee_bent_s"] = _pair(obs, "t_act")
    return rec


def observation_from_record(rec: Any, out: np.ndarray | None = None) -> np.ndarray:
    """The observation vector (``OBSERVATION_FIELDS`` order) of a ``robot_state`` record; NaN for the
    variables of invalid groups."""
    o = np.full(_N, math.nan) if out is None else out
    if out is not None:
        o.fill(math.nan)
    cmd = rec["knee_bent_cmd"].tolist()
    bent = rec["knee_bent_s"].tolist()
    o[_I["cmd_L"]], o[_I["cmd_R"]] = float(cmd[0]), float(cmd[1])
    o[_I["t_act_L"]], o[_I["t_act_R"]] = bent
    if rec["contact_valid"]:
        contact = rec["foot_contact"].tolist()
        o[_I["t_phase"]] = rec["phase_time_s"]
        o[_I["phase_ds"]] = 1.0 if int(rec["phase"]) == PHASE_DS else 0.0
        o[_I["contact_L"]], o[_I["contact_R"]] = float(contact[0]), float(contact[1])
    if rec["pelvis_valid"]:
        o[_I["p_c_x"]:_I["p_c_z"] + 1] = rec["pelvis_pos_m"]
        o[_I["v_c_x"]:_I["v_c_z"] + 1] = rec["pelvis_vel_m_per_s"]
    if rec["balloon_valid"]:
        o[_I["p_b_x"]] = rec["balloon_pos_m"][0]
        o[_I["v_b_x"]] = rec["balloon_vel_m_per_s"][0]
        o[_I["q_n"]] = rec["neck_rad"]
        o[_I["w_n"]] = rec["neck_rate_rad_per_s"]
    valid = rec["joint_valid"].tolist()
    for k, (q, name) in enumerate(JOINTS):
        angles, rates = rec[f"{name}_rad"].tolist(), rec[f"{name}_rate_rad_per_s"].tolist()
        for side in (0, 1):
            if valid[2 * k + side]:
                o[_I[f"{q}_{_SIDES[side]}"]] = angles[side]
                o[_I[f"w{q[1:]}_{_SIDES[side]}"]] = rates[side]
    yaw = 0.0  # no orientation: the front foot is the one farther along world x (the heading at reset)
    if rec["orientation_valid"]:
        roll, pitch, yaw = euler_zyx(*rec["pelvis_quat_wxyz"].tolist())
        o[_I["alpha_p"]], o[_I["beta_p"]], o[_I["gamma_p"]] = roll, pitch, yaw
    if rec["feet_valid"]:
        left, right = rec["foot_pos_m"].tolist()
        feet = front_and_hind_feet(left, right, yaw)
        o[[_I["s"], _I["p_FF_x"], _I["p_FF_z"], _I["p_HF_x"], _I["p_HF_z"]]] = feet
    return o


def check_record(dtype: np.dtype, channel: str) -> None:
    """A BalluError naming the field if records of ``dtype`` (channel ``channel``) are not ``robot_state``
    records this module can read."""
    try:
        observation_from_record(np.zeros((), dtype))
    except (KeyError, ValueError) as err:
        raise BalluError(f"channel {channel!r} does not carry {RECORD} records: {err}") from None


def observation_dict(rec: Any) -> dict[str, float]:
    """``observation_from_record`` as a dict of plain floats (what the controllers take)."""
    return dict(zip(OBSERVATION_FIELDS, observation_from_record(rec).tolist(), strict=True))


def columns_from_records(records: np.ndarray) -> dict[str, np.ndarray]:
    """A log's ``robot_state`` records as trace columns: ``time_s`` (from ``t_ns``) + one array per
    observation field (what ``ballu_rt.analysis`` summarises and plots)."""
    table = np.array([observation_from_record(r) for r in records]).reshape(len(records), _N)
    cols = {"time_s": records["t_ns"].astype(np.float64) * 1e-9}
    cols.update({name: table[:, i] for i, name in enumerate(OBSERVATION_FIELDS)})
    return cols
