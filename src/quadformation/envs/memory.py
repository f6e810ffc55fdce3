"""An SB3 VecEnv wrapper that appends each agent's memory features (its leaky
error integral, its disturbance estimate, or both) to its observation
(:mod:`quadformation.task.memory` says what they are and why).

Wraps an agents-as-rows VecEnv of :func:`~quadformation.make_sb3_vec_env`
directly, before any action repeat, so that the features advance every control
period. The observation space gains 3 unbounded entries per feature. A row
whose episode ends gets its terminal observation with the episode's last
values; the new episode starts from 0.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from ..policies.analytic import _core
from ..task.memory import Memory


class MemoryVecEnv(VecEnvWrapper):
    """``venv``'s observations with :class:`~quadformation.task.memory.Memory`
    (``leak_seconds``: the error integral's τ; ``filter_seconds``: the
    disturbance estimate's τ_d; None leaves one out) appended."""

    def __init__(
        self, venv: Any, leak_seconds: float | None = None, filter_seconds: float | None = None
    ) -> None:
        core = _core(venv)
        self.memory = Memory(
            core.layout,
            venv.num_envs,
            core.scenario.time.control_period,
            leak_seconds,
            filter_seconds,
        )
        inner = venv.observation_space
        extra = np.full(self.memory.width, np.inf, np.float32)
        low = np.concatenate([inner.low, -extra])
        high = np.concatenate([inner.high, extra])
        super().__init__(venv, observation_space=spaces.Box(low, high, dtype=np.float32))

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        self.memory.reset()
        self.memory.update(obs)  # the first observation of every episode
        return self.memory.append(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rew, dones, infos = self.venv.step_wait()
        ended = np.flatnonzero(dones)
        if ended.size:
            # The ended rows' obs are already the next episode's first: advance on the
            # terminal observation instead, then start the new episode from it.
            seen = obs.copy()
            for r in ended:
                seen[r] = infos[r]["terminal_observation"]
            self.memory.update(seen)
            for r in ended:
                terminal = infos[r]["terminal_observation"][None]
                infos[r]["terminal_observation"] = self.memory.append(terminal, [r])[0]
            self.memory.reset(ended)
            self.memory.update(obs[ended], ended)
        else:
            self.memory.update(obs)
        return self.memory.append(obs), rew, dones, infos


__all__ = ["MemoryVecEnv"]
