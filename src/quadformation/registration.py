"""Versioned env ids, registered in one place with string entry points.

* PettingZoo: ``pettingzoo.make("parallel" | "aec", "quadformation/Formation-v0", ...)``.
* Gymnasium: ``gymnasium.make("quadformation/Formation-v0", ...)`` gives the
  centralised single-agent view (joint observation and action);
  ``gymnasium.make_vec(..., num_envs=N)`` the batched vector env.
"""

from __future__ import annotations

FORMATION_V0 = "quadformation/Formation-v0"


def register_envs() -> None:
    """Register every id once (re-registering would warn)."""
    import gymnasium
    import pettingzoo

    if FORMATION_V0 not in pettingzoo.parallel_registry:
        pettingzoo.register(
            "parallel", FORMATION_V0, entry_point="quadformation.formation_v0:parallel_env"
        )
    if FORMATION_V0 not in pettingzoo.aec_registry:
        pettingzoo.register("aec", FORMATION_V0, entry_point="quadformation.formation_v0:env")
    if FORMATION_V0 not in gymnasium.registry:
        gymnasium.register(
            FORMATION_V0,
            entry_point="quadformation.envs.gym_env:CentralizedFormationEnv",
            vector_entry_point="quadformation.envs.vector:FormationVectorEnv",
        )
