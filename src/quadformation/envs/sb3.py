"""stable-baselines3 ``VecEnv`` over one batched world, agents as envs.

Every agent of every env is one row (parameter sharing): with B envs of n
agents the VecEnv has ``num_envs = B·n`` rows, row ``b·n + i`` being agent i of
env b. Rewards are per agent; when env b ends, all of its n rows are done
together, carry ``terminal_observation`` and ``TimeLimit.truncated`` in their
infos (SB3's ``DummyVecEnv`` contract), and the env is reset inside
``step_wait``. Seeds follow SB3: ``seed(s)`` then ``reset()`` gives env b the
stream ``s + b``, the same as a single ``formation_v0`` env reset with
``seed = s + b``.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from .core import CRASH_REASONS, FormationCore
from .formation import OBS_BOUND


class FormationSB3VecEnv(VecEnv):
    """Agents-as-envs SB3 VecEnv (see module docstring)."""

    def __init__(self, core: FormationCore) -> None:
        self.core = core
        self.n_agents = core.n_agents
        self.render_mode = None
        obs_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (core.layout.size,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (core.actions.dim,), np.float32)
        super().__init__(core.batch * core.n_agents, obs_space, act_space)
        self._actions: np.ndarray | None = None
        self._reset_seed: int | None = None

    # -- seeding -----------------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next ``reset()``: env b draws from ``seed + b`` (rows share their env's)."""
        if seed is None:
            seed = int(np.random.default_rng().integers(2**31))
        self._reset_seed = int(seed)
        return [self._reset_seed + r // self.n_agents for r in range(self.num_envs)]

    def reset(self) -> np.ndarray:
        obs = self.core.reset(seed=self._reset_seed)
        self._reset_seed = None
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs.reshape(self.num_envs, -1)

    # -- stepping ----------------------------------------------------------------------------
    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions)
        expected = (self.num_envs, self.core.actions.dim)
        if a.shape != expected:
            raise ValueError(f"actions have shape {a.shape}; expected {expected}")
        self._actions = a

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("step_wait() called before step_async()")
        core = self.core
        B, n = core.batch, self.n_agents
        obs, rew, term, trunc, info = core.step(self._actions.reshape(B, n, -1))
        self._actions = None
        flat = obs.reshape(self.num_envs, -1)
        done_env = term | trunc
        dones = np.repeat(done_env, n)
        # Every row's info carries TimeLimit.truncated (SB3 reads it on done rows):
        # B·n copies of one template, made by dict() through map (no Python loop),
        # cheaper than a setdefault pass or a list comprehension.
        template = {"TimeLimit.truncated": False}
        infos: list[dict[str, Any]] = list(map(dict, itertools.repeat(template, self.num_envs)))
        if done_env.any():
            rows_env = np.flatnonzero(done_env)
            for b in rows_env:
                reason = CRASH_REASONS[int(info["crash_reason"][b])]
                for i in range(n):
                    r = b * n + i
                    d = infos[r]
                    d["terminal_observation"] = flat[r].copy()
                    d["TimeLimit.truncated"] = bool(trunc[b])
                    d["formation_error"] = float(info["formation_error"][b])
                    d["centroid_error"] = float(info["centroid_error"][b])
                    if reason:
                        d["crash_reason"] = reason
            core.reset_rows(rows_env)
            fresh = core.observe(rows_env).reshape(len(rows_env) * n, -1)
            rows = (rows_env[:, None] * n + np.arange(n)).reshape(-1)
            flat[rows] = fresh
        return flat, rew.reshape(-1).astype(np.float32), dones, infos

    # -- VecEnv plumbing ---------------------------------------------------------------------
    def close(self) -> None:
        """Nothing to release: one in-process world."""

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attributes of the shared world, the same for every row (e.g. ``render_mode``)."""
        value = (
            getattr(self, attr_name)
            if attr_name == "render_mode"
            else getattr(self.core, attr_name)
        )
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(
            f"cannot set {attr_name!r} per row: every row shares one batched world; "
            "create a new VecEnv with the changed argument"
        )

    def env_method(
        self, method_name: str, *args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        """Call a method of the shared core once and return its result for each row."""
        result = getattr(self.core, method_name)(*args, **kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
