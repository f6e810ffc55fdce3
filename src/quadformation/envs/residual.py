"""Residual RL on top of an analytic policy: action = clip(base + scale · π(o), −1, 1).

:class:`ResidualVecEnv` wraps an agents-as-envs SB3 VecEnv: the learner's action
is a residual in [-1, 1]^A; the wrapper computes the base policy's action (the
paper's expert by default, or any name of ``policies.POLICIES``) from the same
observation, adds ``scale`` times the residual, and clips the sum to the action
box (``policies.combine_residual``, the one deliberate clipping in the project).
The base policy's observer state is reset for the rows of an env that
auto-resets.

``penalty`` (default 0) subtracts ``penalty · ‖π(o)‖²`` from each row's reward:
a training-time regulariser that keeps the residual at zero wherever it does
not pay for itself (the steady state, where the expert is already accurate).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from ..policies import combine_residual, make_policy


class ResidualVecEnv(VecEnvWrapper):
    """Residual-action wrapper over :class:`~quadformation.envs.sb3.FormationSB3VecEnv`."""

    def __init__(
        self, venv: Any, scale: float = 0.2, base: str = "expert", penalty: float = 0.0
    ) -> None:
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"residual scale={scale!r}: must be finite and > 0")
        if not (np.isfinite(penalty) and penalty >= 0):
            raise ValueError(f"residual penalty={penalty!r}: must be finite and >= 0")
        self.penalty = float(penalty)
        self._residual: np.ndarray | None = None
        super().__init__(venv)
        self.scale = float(scale)
        self.base = base
        self.expert = make_policy(base, venv)
        self._obs: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        self.expert.reset()
        self._obs = obs
        return obs

    def expert_action(self) -> np.ndarray:
        if self._obs is None:
            raise RuntimeError("call reset() first")
        return self.expert.act(self._obs)

    def step_async(self, actions: np.ndarray) -> None:
        residual = np.asarray(actions, dtype=np.float32)
        if not np.all(np.isfinite(residual)):
            raise ValueError("residual actions must be finite")
        base = self.expert_action()
        self._residual = residual
        self.venv.step_async(combine_residual(base, residual, self.scale))

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rew, dones, infos = self.venv.step_wait()
        if self.penalty and self._residual is not None:
            rew = rew - self.penalty * np.einsum("ra,ra->r", self._residual, self._residual)
        if dones.any():
            self.expert.reset(np.flatnonzero(dones))
        self._obs = obs
        return obs, rew, dones, infos
