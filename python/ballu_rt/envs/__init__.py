"""Gymnasium registration: ``import ballu_rt.envs`` then ``gymnasium.make("BalluWalk-v0", mode="3d")``
(or ``gymnasium.make("ballu_rt.envs:BalluWalk-v0")`` without the import). ``BalluWalk3D-v0`` is the 3D
variant."""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENTRY_POINT = "ballu_rt.sim.env:BalluWalkEnv"

if "BalluWalk-v0" not in registry:
    register(id="BalluWalk-v0", entry_point=ENTRY_POINT, kwargs={"mode": "2d"})
if "BalluWalk3D-v0" not in registry:
    register(id="BalluWalk3D-v0", entry_point=ENTRY_POINT, kwargs={"mode": "3d"})
