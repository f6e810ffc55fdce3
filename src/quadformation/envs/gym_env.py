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
from ..sim.world import team_errors
from ..task.actions import as_real_array, check_actions
from .core import build_core, check_reset_options, check_seed, reject_unknown_kwargs
from .formation import ENV_ARGUMENTS, OBS_BOUND, RenderingMixin


class CentralizedFormationEnv(RenderingMixin, gymnasium.Env):
    """Joint-observation, joint-action view of ``formation_v0``.

    Keyword arguments are those of ``FormationEnv`` (``envs.core.build_core``);
    the reward is the mean of the agents' rewards.

    The registered id ``quadformation/Formation-v0`` sets no Gymnasium time limit
    of its own: episodes truncate at the scenario's duration (``max_cycles``),
    reported as ``truncated=True``. Stepping after ``terminated`` or
    ``truncated`` raises until ``reset()``.

    Infos, the same keys and dtypes from ``reset`` on: ``formation_error`` and
    ``centroid_error`` (float64 scalars, m), ``crash_code`` (int64 scalar,
    ``quadformation.CrashCode``, 0 unless this step crashed) and ``saturated``
    ((n,) bool).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper",
        *,
        render_mode: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        reject_unknown_kwargs("CentralizedFormationEnv.__init__", env_kwargs, ENV_ARGUMENTS)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r} is not one of {self.metadata['render_modes']}"
            )
        self.core = build_core(scenario, 1, **env_kwargs)
        self.scenario = self.core.scenario
        n = self.scenario.n_agents
        d, a = self.core.layout.size, self.core.actions.dim
        self.observation_space = spaces.Box(
            -self.core.obs_dtype.type(OBS_BOUND),
            self.core.obs_dtype.type(OBS_BOUND),
            (n * d,),
            self.core.obs_dtype,
        )
        self.action_space = spaces.Box(-1.0, 1.0, (n * a,), np.float32)
        self.render_mode = render_mode
        self._renderer: Any = None
        self._done = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        seed = check_seed(seed)
        check_reset_options(options)
        super().reset(seed=seed)
        if seed is not None:
            self.core.seed(seed)
        elif self.core.state is None:
            # Unseeded first reset: derive the core's generator from Gymnasium's.
            self.core.seed(int(self.np_random.integers(2**63)))
        obs = self.core.reset()
        self._done = False
        self._render_update()
        s = self.core.state
        assert s is not None
        e_f, e_c = team_errors(s, self.scenario)
        n = self.scenario.n_agents
        info = self._info(e_f[0], e_c[0], 0, np.zeros(n, dtype=bool))
        return obs.reshape(-1), info

    def _info(self, e_f: Any, e_c: Any, code: Any, saturated: np.ndarray) -> dict[str, Any]:
        info = {
            "formation_error": np.float64(e_f),
            "centroid_error": np.float64(e_c),
            "crash_code": np.int64(code),
            "saturated": np.array(saturated, dtype=bool),
        }
        if self.core.comms is not None:  # the one env's comms entries: (n, K), (n,), ()
            info.update({k: v[0] for k, v in self.core.comms_info().items()})
        if self.scenario.failures:  # alive, failed: (n,)
            info.update({k: v[0] for k, v in self.core.failure_info().items()})
        return info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.core.state is None:
            raise RuntimeError("step() called before reset(): reset() has not been called yet")
        if self._done:
            raise RuntimeError(
                "step() called after the episode ended (terminated or truncated); "
                "call reset() to start a new one"
            )
        n, dim = self.scenario.n_agents, self.core.actions.dim
        a = as_real_array(action, "action")
        if a.shape != (n * dim,):
            raise ValueError(f"action has shape {a.shape}; expected ({n * dim},)")
        agents = self.scenario.agents

        def name(idx: tuple[int, ...]) -> str:
            i, k = divmod(idx[0], dim)
            return f"action[{idx[0]}] ({agents[i]}'s component {k})"

        check_actions(a, "action", name)
        obs, rew, term, trunc, info = self.core.step(a.reshape(1, n, dim), checked=True)
        out = self._info(
            info["formation_error"][0],
            info["centroid_error"][0],
            info["crash_code"][0],
            info["saturated"][0],
        )
        self._done = bool(term[0]) or bool(trunc[0])
        self._render_update()
        return obs.reshape(-1), float(rew[0].mean()), bool(term[0]), bool(trunc[0]), out

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._renderer is None:
            raise RuntimeError("call reset() before render()")
        return self._renderer.render()
