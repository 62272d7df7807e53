"""The observation: the dissertation's Table 4.1 variables, named, as a dict or a flat float vector.

Names follow Table 4.1 with ASCII spelling; positions in metres (world frame: x forward at reset, z up),
velocities in m/s, angles in radians, durations in seconds.

| field | Table 4.1 | meaning |
|---|---|---|
| ``t_phase`` | t_phase | time spent in the current contact phase (DS or SS) |
| ``phase_ds`` | phase | 1 in double support, 0 in single support or in the air |
| ``t_act_L``, ``t_act_R`` | t_act,L/R | how long the knee has been commanded bent (0 when relaxed) |
| ``p_c_x``, ``p_c_y``, ``p_c_z`` | p_c | pelvis centre (``p_c_y``: 3D only, 0 in 2D) |
| ``v_c_x``, ``v_c_y``, ``v_c_z`` | v_c | pelvis centre velocity |
| ``p_b_x``, ``v_b_x`` | p_b,x, v_b,x | balloon centre position and velocity along x |
| ``alpha_p``, ``beta_p``, ``gamma_p`` | α_p, β_p, γ_p | pelvis roll, pitch, yaw (Z-Y-X Euler angles) |
| ``s`` | s | foot distance: front foot x minus hind foot x, along the heading |
| ``p_FF_x``, ``p_FF_z`` | p_FF | front foot tip (the foot farther along the heading) |
| ``p_HF_x``, ``p_HF_z`` | p_HF | hind foot tip |
| ``q_n`` / ``w_n`` | q_n, ω_n | neck angle and rate (0 when the balloons are rigidly mounted) |
| ``q_h_L``, ``q_h_R`` ... | q_h, q_k, q_m | hip, knee, motor angles per leg (hip positive = foot forward |
| | | as in A.2; knee positive = flexed; motor = the four-bar's servo horn angle) |
| ``w_h_L`` ... | ω_h, ω_k, ω_m | the matching joint rates |
| ``contact_L``, ``contact_R`` | — | 1 if that foot touches the floor |
| ``cmd_L``, ``cmd_R`` | — | the knee command in force (1 = bent) |
"""

from __future__ import annotations

OBSERVATION_FIELDS: tuple[str, ...] = (
    "t_phase",
    "phase_ds",
    "t_act_L",
    "t_act_R",
    "p_c_x",
    "p_c_y",
    "p_c_z",
    "v_c_x",
    "v_c_y",
    "v_c_z",
    "p_b_x",
    "v_b_x",
    "alpha_p",
    "beta_p",
    "gamma_p",
    "s",
    "p_FF_x",
    "p_FF_z",
    "p_HF_x",
    "p_HF_z",
    "q_n",
    "q_h_L",
    "q_h_R",
    "q_k_L",
    "q_k_R",
    "q_m_L",
    "q_m_R",
    "w_n",
    "w_h_L",
    "w_h_R",
    "w_k_L",
    "w_k_R",
    "w_m_L",
    "w_m_R",
    "contact_L",
    "contact_R",
    "cmd_L",
    "cmd_R",
)

FIELD_INDEX: dict[str, int] = {name: i for i, name in enumerate(OBSERVATION_FIELDS)}
