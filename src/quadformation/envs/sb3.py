"""stable-baselines3 ``VecEnv`` over one batched world, agents as envs.

Every agent of every env is one row (parameter sharing): with B envs of n
agents the VecEnv has ``num_envs = B·n`` rows, row ``b·n + i`` being agent i of
env b. Rewards are per agent; when env b ends, all of its n rows are done
together, carry ``terminal_observation`` and ``TimeLimit.truncated`` in their
infos (SB3's ``DummyVecEnv`` contract), and the env is reset inside
``step_wait``. Every row's info carries ``TimeLimit.truncated`` and
``crash_code`` (``quadformation.CrashCode``, 0 unless its env crashed in this
step) on every step, ``reset_infos`` ``crash_code``; the rows of an env that
ended also carry its terminal step's ``formation_error`` and
``centroid_error`` (m, capped on a crash step). The rows of the envs that did
not end share one read-only info (:class:`ReadOnlyInfo`, a ``dict`` whose
mutators raise): building a dict per row cost more than the physics' last
fifth at 12,288 rows, and SB3's wrappers only write to the infos of done rows,
which are ordinary dicts of their own. Seeds follow SB3: ``seed(s)`` then
``reset()`` gives env b the stream ``s + b``, the same as a single
``formation_v0`` env reset with ``seed = s + b``.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from ..task.actions import as_real_array, check_actions
from .core import FormationCore, check_seed
from .formation import OBS_BOUND


class ReadOnlyInfo(dict):
    """A ``dict`` that refuses changes: the info shared by the rows that did not end.

    Reading works as on any dict (``info["crash_code"]``, ``.get``, ``.copy()``,
    which returns an ordinary dict to change). Every mutator raises TypeError.
    """

    def _refuse(self, *args: Any, **kwargs: Any) -> Any:
        raise TypeError(
            "this info is shared by every row whose episode did not end, and is read-only; "
            "copy it first (dict(info) or info.copy())"
        )

    __setitem__ = __delitem__ = __ior__ = _refuse
    clear = pop = popitem = setdefault = update = _refuse

    def __reduce__(self) -> Any:  # pickles (e.g. to a subprocess) as a plain dict
        return (dict, (dict(self),))


#: What every row whose env did not end carries (one object, shared).
_RUNNING_INFO = ReadOnlyInfo({"TimeLimit.truncated": False, "crash_code": 0})


class FormationSB3VecEnv(VecEnv):
    """Agents-as-envs SB3 VecEnv (see module docstring)."""

    def __init__(self, core: FormationCore) -> None:
        self.core = core
        self.n_agents = core.n_agents
        self.render_mode = None
        obs_space = spaces.Box(
            -core.obs_dtype.type(OBS_BOUND),
            core.obs_dtype.type(OBS_BOUND),
            (core.layout.size,),
            core.obs_dtype,
        )
        act_space = spaces.Box(-1.0, 1.0, (core.actions.dim,), np.float32)
        super().__init__(core.batch * core.n_agents, obs_space, act_space)
        self._actions: np.ndarray | None = None
        self._reset_seed: int | None = None

    # -- seeding -----------------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next ``reset()``: env b draws from ``seed + b`` (rows share their env's)."""
        seed = check_seed(seed)
        if seed is None:
            seed = int(np.random.default_rng().integers(2**31))
        self._reset_seed = seed
        return [self._reset_seed + r // self.n_agents for r in range(self.num_envs)]

    def reset(self) -> np.ndarray:
        obs = self.core.reset(seed=self._reset_seed)
        self._reset_seed = None
        self._reset_options()
        self.reset_infos = list(map(dict, itertools.repeat({"crash_code": 0}, self.num_envs)))
        return obs.reshape(self.num_envs, -1)

    # -- stepping ----------------------------------------------------------------------------
    def step_async(self, actions: np.ndarray) -> None:
        if self.core.state is None:
            raise RuntimeError("step() called before reset(): reset() has not been called yet")
        a = as_real_array(actions, "actions")
        dim = self.core.actions.dim
        expected = (self.num_envs, dim)
        if a.shape != expected:
            raise ValueError(f"actions have shape {a.shape}; expected {expected}")
        n, agents = self.n_agents, self.core.scenario.agents

        def name(idx: tuple[int, ...]) -> str:
            b, i = divmod(idx[0], n)
            return f"actions[{idx[0]}, {idx[1]}] (env {b}, {agents[i]}'s component {idx[1]})"

        check_actions(a, "actions", name)
        self._actions = a

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("step_wait() called before step_async()")
        core = self.core
        B, n = core.batch, self.n_agents
        obs, rew, term, trunc, info = core.step(self._actions.reshape(B, n, -1), checked=True)
        self._actions = None
        flat = obs.reshape(self.num_envs, -1)
        done_env = term | trunc
        dones = np.repeat(done_env, n)
        # Every row's info carries TimeLimit.truncated (SB3 reads it on done rows)
        # and crash_code (0 unless its env crashed now) on every step. The rows
        # that go on share one read-only dict (a list of one object, repeated):
        # a dict per row cost ~0.65 ms at B·n = 12,288, 15 % of the step.
        infos: list[dict[str, Any]] = [_RUNNING_INFO] * self.num_envs
        if done_env.any():
            rows_env = np.flatnonzero(done_env)
            for b in rows_env:
                truncated, code = bool(trunc[b]), int(info["crash_code"][b])
                e_f, e_c = float(info["formation_error"][b]), float(info["centroid_error"][b])
                for r in range(b * n, (b + 1) * n):
                    infos[r] = {
                        "TimeLimit.truncated": truncated,
                        "crash_code": code,
                        "terminal_observation": flat[r].copy(),
                        "formation_error": e_f,
                        "centroid_error": e_c,
                    }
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
