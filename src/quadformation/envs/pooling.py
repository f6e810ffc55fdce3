"""An SB3 VecEnv wrapper that shows the learner each agent's observation with its
neighbour slots pooled into one, or into two split by hops to the leader
(:mod:`quadformation.task.pooling` says what the pooled slots hold and why).

Wraps an agents-as-rows VecEnv of :func:`~quadformation.make_sb3_vec_env`, or any
wrapper of one that keeps its observation first (the residual wrapper, the action
repeat, :class:`~quadformation.envs.memory.MemoryVecEnv`, whose features are
carried over). The inner envs (a residual's expert, its gate) still read the
full observation; only what the learner sees changes, its terminal observations
included. The observation space has the width of
:func:`~quadformation.task.pooling.pooled_layout`'s layout (plus any memory
entries), whatever the graph's largest in-degree.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnvWrapper

from .. import _obs_layout as L
from ..policies.analytic import _core
from ..task.pooling import SlotPooling, pool_slots


class PooledVecEnv(VecEnvWrapper):
    """``venv``'s observations through :func:`~quadformation.task.pooling.pool_slots`.

    ``pooling``: ``"sum"`` (one slot), ``"hop"`` or ``"hop_normalised"`` (two, split
    by hops to the leader; the scenario must have one communication graph).
    """

    def __init__(self, venv: Any, pooling: str = "sum") -> None:
        core = _core(venv)
        self.pool = SlotPooling(core.scenario, core.layout, pooling)
        inner = venv.observation_space
        # Bounds: the view of the bounds, unnormalised (the normalisation only
        # shrinks the entries it scales, by b_i/(d_i + b_i) and 1/(d_i + b_i)).
        up = None if self.pool.upstream is None else self.pool.upstream[0]
        low, high = pool_slots(inner.low, core.layout, up), pool_slots(inner.high, core.layout, up)
        start = core.layout.neighbours
        for s in range(self.pool.pooled.max_in_degree):
            slot = slice(start + s * L.SLOT, start + (s + 1) * L.SLOT)
            low[slot], high[slot] = -np.inf, np.inf  # a sum of K bounded errors
            for k in (L.SLOT_MASK, L.SLOT_WEIGHT):
                low[slot.start + k], high[slot.start + k] = 0.0, 1.0
        super().__init__(venv, observation_space=spaces.Box(low, high, dtype=inner.dtype))

    def reset(self) -> np.ndarray:
        return self.pool(self.venv.reset())

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rew, dones, infos = self.venv.step_wait()
        for r in np.flatnonzero(dones):
            terminal = infos[r].get("terminal_observation")
            if terminal is not None:
                infos[r]["terminal_observation"] = self.pool(terminal, r)
        return self.pool(obs), rew, dones, infos


__all__ = ["PooledVecEnv"]
