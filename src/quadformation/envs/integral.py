"""An SB3 VecEnv wrapper that appends each agent's leaky error integral to its
observation (:mod:`quadformation.task.integral` says what ``z`` is and why).

Wraps an agents-as-rows VecEnv of :func:`~quadformation.make_sb3_vec_env`
(directly, before any action repeat, so that ``z`` integrates every control
period). The observation space gains 3 unbounded entries. A row whose episode
ends gets its terminal observation with the episode's last ``z``; the new
episode starts from ``z = 0``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from ..policies.analytic import _core
from ..task.integral import WIDTH, ErrorIntegral

#: The default leak time constant τ (s) of the training script's ``--error-integral``.
DEFAULT_LEAK_SECONDS = 5.0


class ErrorIntegralVecEnv(VecEnvWrapper):
    """``venv``'s observations with ``z`` (leak ``leak_seconds``) appended."""

    def __init__(self, venv: Any, leak_seconds: float = DEFAULT_LEAK_SECONDS) -> None:
        core = _core(venv)
        self.integral = ErrorIntegral(
            core.layout, venv.num_envs, core.scenario.time.control_period, leak_seconds
        )
        inner = venv.observation_space
        low = np.concatenate([inner.low, np.full(WIDTH, -np.inf, np.float32)])
        high = np.concatenate([inner.high, np.full(WIDTH, np.inf, np.float32)])
        super().__init__(venv, observation_space=spaces.Box(low, high, dtype=np.float32))

    @property
    def leak_seconds(self) -> float:
        return self.integral.leak_seconds

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        self.integral.reset()
        return self.integral.append(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rew, dones, infos = self.venv.step_wait()
        ended = np.flatnonzero(dones)
        if ended.size:
            # The ended rows' obs are already the next episode's first: integrate the
            # terminal observation instead, and start the new episode from 0.
            seen = obs.copy()
            for r in ended:
                seen[r] = infos[r]["terminal_observation"]
            self.integral.update(seen)
            for r in ended:
                terminal = infos[r]["terminal_observation"][None]
                infos[r]["terminal_observation"] = self.integral.append(terminal, [r])[0]
            self.integral.reset(ended)
        else:
            self.integral.update(obs)
        return self.integral.append(obs), rew, dones, infos


__all__ = ["DEFAULT_LEAK_SECONDS", "ErrorIntegralVecEnv"]
