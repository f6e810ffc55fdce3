"""PettingZoo-style module for ``quadformation/Formation-v0``.

``parallel_env(**kwargs)`` builds the ParallelEnv, ``env(**kwargs)`` its AEC view
(PettingZoo's converter), ``raw_env`` is the class.
"""

from __future__ import annotations

from typing import Any

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec

from .envs.formation import FormationEnv

raw_env = FormationEnv


def parallel_env(**kwargs: Any) -> FormationEnv:
    """The ParallelEnv; keyword arguments as documented on ``FormationEnv``."""
    return FormationEnv(**kwargs)


def env(**kwargs: Any) -> AECEnv:
    """The AEC view of the ParallelEnv (agents act in turn, steps apply together)."""
    return parallel_to_aec(FormationEnv(**kwargs))


__all__ = ["env", "parallel_env", "raw_env"]
