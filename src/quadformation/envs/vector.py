"""Batched Gymnasium ``VectorEnv`` over one world of B envs × n agents.

Each sub-env is the joint view of :class:`~quadformation.envs.gym_env.CentralizedFormationEnv`
(observation (n·obs_dim,), action (n·A,), team reward). Auto-reset is
``SAME_STEP``: an env that ends returns its reset observation in the same call,
with the final observation and info under ``infos["final_obs"]`` /
``infos["final_info"]`` (masks ``"_final_obs"``, ``"_final_info"``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .core import build_core
from .formation import OBS_BOUND


class FormationVectorEnv(VectorEnv):
    """``gymnasium.make_vec("quadformation/Formation-v0", num_envs=B)``: B joint-view envs."""

    metadata = {
        "autoreset_mode": AutoresetMode.SAME_STEP,
        "render_modes": [],
    }

    def __init__(
        self, num_envs: int = 1, max_episode_steps: int | None = None, **kwargs: Any
    ) -> None:
        if "render_mode" in kwargs and kwargs.pop("render_mode") is not None:
            raise ValueError("the batched vector env does not render; use the ParallelEnv")
        if max_episode_steps is not None:
            kwargs.setdefault("max_cycles", max_episode_steps)
        kwargs.setdefault("scenario", "paper")
        scenario = kwargs.pop("scenario")
        self.core = build_core(scenario, num_envs, **kwargs)
        n = self.core.n_agents
        d, a = self.core.layout.size, self.core.actions.dim
        self.num_envs = num_envs
        self.single_observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n * d,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (n * a,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if isinstance(seed, list):
            raise ValueError(
                "one world serves every sub-env: pass a single int seed (per-env streams "
                "derive from it)"
            )
        super().reset(seed=seed)
        if seed is None and self.core.state is None:
            seed = int(self.np_random.integers(2**63))
        obs = self.core.reset(seed=seed)
        return obs.reshape(self.num_envs, -1), {}

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        core = self.core
        n, dim = core.n_agents, core.actions.dim
        a = np.asarray(actions)
        if a.shape != (self.num_envs, n * dim):
            raise ValueError(f"actions have shape {a.shape}; expected {(self.num_envs, n * dim)}")
        obs, rew, term, trunc, info = core.step(a.reshape(self.num_envs, n, dim))
        infos: dict[str, Any] = {
            "formation_error": info["formation_error"],
            "centroid_error": info["centroid_error"],
            "crash_reason": info["crash_reason"],
        }
        done = term | trunc
        flat = obs.reshape(self.num_envs, -1)
        if done.any():
            rows = np.flatnonzero(done)
            final = np.empty(self.num_envs, dtype=object)
            final[rows] = list(flat[rows].copy())
            infos["final_obs"] = final
            infos["_final_obs"] = done.copy()
            final_info = np.empty(self.num_envs, dtype=object)
            for r in rows:
                final_info[r] = {
                    "formation_error": float(info["formation_error"][r]),
                    "centroid_error": float(info["centroid_error"][r]),
                }
            infos["final_info"] = final_info
            infos["_final_info"] = done.copy()
            core.reset_rows(rows)
            flat[rows] = core.observe(rows).reshape(len(rows), -1)
        return flat, rew.mean(axis=1), term, trunc, infos
