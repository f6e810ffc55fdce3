"""Batched Gymnasium ``VectorEnv`` over one world of B envs × n agents.

Each sub-env is the joint view of :class:`~quadformation.envs.gym_env.CentralizedFormationEnv`
(observation (n·obs_dim,), action (n·A,), team reward); the batch behaves as
``gymnasium.vector.SyncVectorEnv`` over B such envs seeded ``seed + k``, with
the same auto-reset modes (``autoreset_mode``, declared in ``metadata``):

* ``NEXT_STEP`` (default, Gymnasium's): an env that ends returns its last
  observation, reward, ``terminated``/``truncated`` and info as usual; on the
  next ``step`` it ignores its action and returns its reset observation, reward
  0, ``terminated = truncated = False`` and its reset info. Vector wrappers such
  as ``gymnasium.wrappers.vector.NormalizeObservation`` need this mode.
* ``SAME_STEP``: an env that ends is reset in the same call and returns its
  reset observation and info; the step's own observation and info are under
  ``infos["final_obs"]`` (an object array) and ``infos["final_info"]`` (a dict
  of arrays), masked by ``"_final_obs"`` / ``"_final_info"``.

Infos have the keys of the single env's (``formation_error``,
``centroid_error``, ``crash_code``, ``saturated``), batched, each with its
Gymnasium mask ``"_key"``, on every step and at reset.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..sim.world import team_errors
from ..task.actions import as_real_array, check_actions
from .core import (
    CORE_ARGUMENTS,
    build_core,
    check_reset_options,
    check_seed,
    reject_unknown_kwargs,
)
from .formation import OBS_BOUND

AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)


def _autoreset_mode(value: object) -> AutoresetMode:
    if isinstance(value, AutoresetMode) and value in AUTORESET_MODES:
        return value
    if isinstance(value, str):
        for mode in AUTORESET_MODES:
            if value in (mode.value, mode.name):
                return mode
    raise ValueError(
        f"autoreset_mode={value!r} is not supported; expected one of "
        f"{[str(m) for m in AUTORESET_MODES]} (or their values "
        f"{[m.value for m in AUTORESET_MODES]})"
    )


class FormationVectorEnv(VectorEnv):
    """``gymnasium.make_vec("quadformation/Formation-v0", num_envs=B)``: B joint-view envs.

    ``autoreset_mode``: ``AutoresetMode.NEXT_STEP`` (default) or ``SAME_STEP``
    (see the module docstring); other keywords as ``FormationEnv``'s.
    """

    metadata = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        **kwargs: Any,
    ) -> None:
        reject_unknown_kwargs(
            "FormationVectorEnv.__init__", kwargs, _VECTOR_ARGUMENTS | {"render_mode"}
        )
        if "render_mode" in kwargs and kwargs.pop("render_mode") is not None:
            raise ValueError("the batched vector env does not render; use the ParallelEnv")
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        if max_episode_steps is not None:
            kwargs.setdefault("max_cycles", max_episode_steps)
        kwargs.setdefault("scenario", "paper")
        scenario = kwargs.pop("scenario")
        self.core = build_core(scenario, num_envs, **kwargs)
        n = self.core.n_agents
        d, a = self.core.layout.size, self.core.actions.dim
        self.num_envs = self.core.batch
        self.single_observation_space = spaces.Box(
            -self.core.obs_dtype.type(OBS_BOUND),
            self.core.obs_dtype.type(OBS_BOUND),
            (n * d,),
            self.core.obs_dtype,
        )
        self.single_action_space = spaces.Box(-1.0, 1.0, (n * a,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        # NEXT_STEP: envs that ended on the last step and reset on the next one.
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if isinstance(seed, list | tuple):
            raise ValueError(
                "one world serves every sub-env: pass a single int seed (per-env streams "
                "derive from it)"
            )
        seed = check_seed(seed)
        check_reset_options(options)
        super().reset(seed=seed)
        if seed is None and self.core.state is None:
            seed = int(self.np_random.integers(2**63))
        obs = self.core.reset(seed=seed)
        self._autoreset[:] = False
        s = self.core.state
        assert s is not None
        e_f, e_c = team_errors(s, self.core.scenario)
        code = np.zeros(self.num_envs, dtype=np.int64)
        info = self._infos(e_f, e_c, code, np.zeros(s.saturated.shape, dtype=bool))
        return obs.reshape(self.num_envs, -1), info

    def _infos(
        self, e_f: np.ndarray, e_c: np.ndarray, code: np.ndarray, saturated: np.ndarray
    ) -> dict[str, Any]:
        """The batched infos, with the comms entries of the core's current state."""
        infos: dict[str, Any] = {}
        values = {
            "formation_error": np.asarray(e_f, dtype=np.float64),
            "centroid_error": np.asarray(e_c, dtype=np.float64),
            "crash_code": np.asarray(code, dtype=np.int64),
            "saturated": np.asarray(saturated, dtype=bool),
        }
        if self.core.comms is not None:
            values.update(self.core.comms_info())
        if self.core.scenario.failures:
            values.update(self.core.failure_info())
        for key, value in values.items():
            infos[key] = value.copy()
            infos[f"_{key}"] = np.ones(self.num_envs, dtype=bool)
        return infos

    def _check(self, actions: object) -> np.ndarray:
        core = self.core
        n, dim = core.n_agents, core.actions.dim
        a = as_real_array(actions, "actions")
        if a.shape != (self.num_envs, n * dim):
            raise ValueError(f"actions have shape {a.shape}; expected {(self.num_envs, n * dim)}")
        live = ~self._autoreset  # an env about to auto-reset ignores its action
        agents = core.scenario.agents

        def name(idx: tuple[int, ...]) -> str:
            i, k = divmod(idx[1], dim)
            return f"actions[{idx[0]}, {idx[1]}] (env {idx[0]}, {agents[i]}'s component {k})"

        if live.all():
            check_actions(a, "actions", name)
            return a
        a = a.copy()
        a[~live] = 0
        check_actions(a, "actions", name)
        return a

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        core = self.core
        if core.state is None:
            raise RuntimeError("step() called before reset(): reset() has not been called yet")
        n, dim = core.n_agents, core.actions.dim
        a = self._check(actions).reshape(self.num_envs, n, dim)
        pending = np.flatnonzero(self._autoreset)
        saved = [core.rngs[r].bit_generator.state for r in pending]
        obs, rew, term, trunc, info = core.step(a, checked=True)
        flat = obs.reshape(self.num_envs, -1)
        reward = rew.mean(axis=1)
        e_f, e_c = info["formation_error"], info["centroid_error"]
        code, saturated = info["crash_code"], info["saturated"]
        if pending.size:
            # NEXT_STEP: the envs that ended last step were stepped along (one
            # kernel call for the batch) and are now reset as a single env's
            # reset() would be: their generators are rewound to where the
            # episode ended, so the stepped-and-discarded period draws nothing.
            for r, state in zip(pending, saved, strict=True):
                core.rngs[r].bit_generator.state = state
            e_f, e_c, code, saturated = self._reset_rows(pending, flat, e_f, e_c, code, saturated)
            reward[pending] = 0.0
            term, trunc = term.copy(), trunc.copy()
            term[pending], trunc[pending] = False, False
        done = term | trunc
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            infos = self._infos(e_f, e_c, code, saturated)
            self._autoreset = done.copy()
            return flat, reward, term, trunc, infos
        # SAME_STEP
        if not done.any():
            return flat, reward, term, trunc, self._infos(e_f, e_c, code, saturated)
        rows = np.flatnonzero(done)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for r in rows:
            final_obs[r] = flat[r].copy()
        final_info = self._infos(e_f, e_c, code, saturated)
        for key in [k for k in final_info if not k.startswith("_")]:
            final_info[key][~done] = 0  # as SyncVectorEnv leaves the envs without one
            final_info[f"_{key}"] = done.copy()
        e_f, e_c, code, saturated = self._reset_rows(rows, flat, e_f, e_c, code, saturated)
        infos = self._infos(e_f, e_c, code, saturated)
        infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
        infos["final_info"], infos["_final_info"] = final_info, done.copy()
        return flat, reward, term, trunc, infos

    def _reset_rows(
        self,
        rows: np.ndarray,
        flat: np.ndarray,
        e_f: np.ndarray,
        e_c: np.ndarray,
        code: np.ndarray,
        saturated: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Reset the envs ``rows``: their observations into ``flat`` in place, and the
        step's info arrays with those envs' entries as at a reset (copies)."""
        core = self.core
        core.reset_rows(rows)
        flat[rows] = core.observe(rows).reshape(len(rows), -1)
        s = core.state
        assert s is not None
        fresh_f, fresh_c = team_errors(s, core.scenario)
        e_f, e_c = e_f.copy(), e_c.copy()
        e_f[rows], e_c[rows] = fresh_f[rows], fresh_c[rows]
        code, saturated = code.copy(), saturated.copy()
        code[rows], saturated[rows] = 0, False
        return e_f, e_c, code, saturated


_VECTOR_ARGUMENTS = CORE_ARGUMENTS | {"scenario"}
