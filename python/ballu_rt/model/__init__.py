"""Mathematical models of BALLU (dissertation Appendices A, B and §2.2.6); numpy only: they run on the robot.

- ``four_bar``: the knee's tendon four-bar (A.1): servo angle → knee angle, velocity, acceleration.
- ``leg_kinematics``: hip/knee → knee and foot positions and Jacobians (A.2).
- ``pelvis_forces``: the force one leg puts on the pelvis, split into spring and gravity parts (Appendix B).
- ``spring_design``: inequalities (2.1), (2.2), (2.5) → the admissible range of the knee spring rate κ.
"""
