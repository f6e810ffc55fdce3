"""The formation task over the world: its batched core, observation, actions,
reward, termination and metrics.

``task.core.FormationCore`` steps the world and applies the task's terms;
``observation`` and ``actions`` are what agents see and send, ``reward`` and
``termination`` the task's terms as pure functions over the world's arrays,
``metrics`` the episode metrics. No RL library is imported here: the adapters
in ``envs`` translate the core for their clients. (Nothing is imported eagerly:
the world reads ``task.metrics`` while ``task.core`` reads the world.)
"""

from __future__ import annotations

from typing import Any


def __getattr__(name: str) -> Any:
    if name in ("FormationCore", "RewardConfig"):
        from . import core, reward

        return getattr(core if name == "FormationCore" else reward, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["FormationCore", "RewardConfig"]
