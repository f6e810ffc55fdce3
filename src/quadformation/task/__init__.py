"""The formation task over the world: its batched core, reward and termination.

``task.core.FormationCore`` steps the world and applies the task's terms;
``task.reward`` and ``task.termination`` hold them as pure functions over the
world's arrays. No RL library is imported here: the adapters in ``envs``
translate the core for their clients.
"""

from .core import FormationCore
from .reward import RewardConfig

__all__ = ["FormationCore", "RewardConfig"]
