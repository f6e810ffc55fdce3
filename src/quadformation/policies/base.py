"""What the benchmark and the studies call a policy: ``reset(rows=None)`` and ``act(obs_rows)``.

:func:`act_on_agents` and :class:`AgentDictPolicy` put any such policy on one
ParallelEnv's dicts (PettingZoo style), so a learned policy is driven as the
expert is: ``env.step(policy(obs))``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np


class BatchPolicy(Protocol):
    """What the harness drives: rows (B·n, obs_dim) in, actions (B·n, A) out."""

    def reset(self, rows: np.ndarray | None = None) -> None: ...

    def act(self, obs: np.ndarray) -> np.ndarray: ...


class CallablePolicy:
    """A stateless callable ``obs_rows -> action_rows`` as a :class:`BatchPolicy`."""

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray]) -> None:
        self.fn = fn

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Stateless."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.fn(obs), dtype=np.float32)


def act_on_agents(
    act: Callable[[np.ndarray], np.ndarray],
    core: Any,
    observations: dict[str, np.ndarray],
    live: Sequence[str] | None,
) -> dict[str, np.ndarray]:
    """Actions for the live agents of one env from a dict of observations, by ``act``
    on the team's rows (agent order ``core.scenario.agents``).

    ``live``: the env's ``agents`` (None: the keys of ``observations``). With
    ``[[failures]]`` a departed drone's row is zeros (it is not heard, and the env
    takes no action for it); otherwise every agent's observation is needed.
    """
    if core.batch != 1:
        raise ValueError(
            f"a dict of observations is one env's, but this policy was built for a batch "
            f"of {core.batch} envs; pass their rows to act(obs_rows) instead"
        )
    agents = core.scenario.agents
    live = list(observations) if live is None else [a for a in live if a in observations]
    unknown = [a for a in observations if a not in agents]
    if unknown:
        raise ValueError(f"observations name agents {unknown} not in the team {list(agents)}")
    missing = [a for a in agents if a not in observations]
    if missing and len(missing) < len(agents) and not core.scenario.failures:
        raise ValueError(
            f"observations lack agents {missing}; the policy acts on the whole team's rows"
        )
    if not live:
        return {}
    zeros = np.zeros(core.layout.size, core.obs_dtype)
    acts = act(np.stack([observations.get(a, zeros) for a in agents]))
    index = {a: i for i, a in enumerate(agents)}
    return {a: acts[index[a]] for a in live}


class AgentDictPolicy:
    """A :class:`BatchPolicy` on one env, also callable on its dicts (PettingZoo style).

    ``reset`` and ``act`` are the policy's; ``policy(observations)`` is
    :func:`act_on_agents`. :func:`~quadformation.policies.make_policy` hands learned
    policies out this way. Call :meth:`reset` at the start of every episode, as
    for the expert: a policy's memory and held actions are its own state.
    """

    def __init__(self, policy: BatchPolicy, env: Any) -> None:
        from .analytic import _core

        self.policy = policy
        self._env = env
        self.core = _core(env)

    def reset(self, rows: np.ndarray | None = None) -> None:
        self.policy.reset(rows)

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.policy.act(obs)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return act_on_agents(self.act, self.core, observations, getattr(self._env, "agents", None))
