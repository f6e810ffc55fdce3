"""Centralised single-agent Gymnasium view of the formation task.

One controller sees the joint observation (every agent's local observation,
concatenated in agent order, (n·obs_dim,)) and sends the joint action (n·A,).
Reward: the team reward. For single-agent learners and Gymnasium tooling.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from ..scenario import Scenario
from .core import CRASH_REASONS, build_core
from .formation import OBS_BOUND, RenderingMixin


class CentralizedFormationEnv(RenderingMixin, gymnasium.Env):
    """Joint-observation, joint-action view of ``formation_v0``.

    Keyword arguments are those of ``FormationEnv`` (``envs.core.build_core``);
    the reward is the mean of the agents' rewards.

    The registered id ``quadformation/Formation-v0`` sets no Gymnasium time limit
    of its own: episodes truncate at the scenario's duration (``max_cycles``),
    reported as ``truncated=True``.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper",
        *,
        render_mode: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r} is not one of {self.metadata['render_modes']}"
            )
        self.core = build_core(scenario, 1, **env_kwargs)
        self.scenario = self.core.scenario
        n = self.scenario.n_agents
        d, a = self.core.layout.size, self.core.actions.dim
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n * d,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (n * a,), np.float32)
        self.render_mode = render_mode
        self._renderer: Any = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.core.seed(seed)
        elif self.core.state is None:
            # Unseeded first reset: derive the core's generator from Gymnasium's.
            self.core.seed(int(self.np_random.integers(2**63)))
        obs = self.core.reset()
        self._render_update()
        return obs.reshape(-1), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action)
        n, dim = self.scenario.n_agents, self.core.actions.dim
        if a.shape != (n * dim,):
            raise ValueError(f"action has shape {a.shape}; expected ({n * dim},)")
        obs, rew, term, trunc, info = self.core.step(a.reshape(1, n, dim))
        out = {
            "formation_error": float(info["formation_error"][0]),
            "centroid_error": float(info["centroid_error"][0]),
            "saturated": info["saturated"][0].copy(),
        }
        if term[0]:
            out["crash_reason"] = CRASH_REASONS[int(info["crash_reason"][0])]
        self._render_update()
        return obs.reshape(-1), float(rew[0].mean()), bool(term[0]), bool(trunc[0]), out

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._renderer is None:
            raise RuntimeError("call reset() before render()")
        return self._renderer.render()
