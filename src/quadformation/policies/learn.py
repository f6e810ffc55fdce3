"""The residual baseline's network: an actor that is exactly zero at the formation.

:class:`ErrorResidualPolicy` is an SB3 ``ActorCriticPolicy`` for the residual of
:mod:`quadformation.envs.residual`. Its actor sees only the agent's *errors*:
the leader error and leader velocity error, and per neighbour slot the
relative position and velocity errors weighted by ``mask·a_ij``, all of them
zero when the team flies the formation along the reference. They pass through
``symlog(x) = sign(x)·log(1 + |x|)`` and a tanh MLP whose layers (and output
layer) have no bias, so the mean residual is an odd function of the errors and
``π(0) = 0``: the residual cannot shift the expert's equilibrium, only act
while there is an error to remove. (An unconstrained MLP learns near-constant
per-agent offsets that leave a steady error; docs/benchmark.md.) The critic
sees the whole observation through ``symlog`` and an ordinary MLP.

With ``edge=True`` the actor is one bias-free MLP applied to each neighbour
slot's weighted errors on its own and summed over the slots (then the bias-free
head), and it reads no leader error: on an undirected graph (a_ij = a_ji, and
the relative errors of an edge opposite at its two ends) its mean residuals sum
to zero over the team, so it reshapes the formation without pushing the
centroid (before the gate, the clip and the attitude loop), and it runs on any
in-degree (:func:`edge_mean`). ``edge_leader=True`` adds a term on the leader
error, which acts on the leader-linked agents only.

Needs the ``rl`` extra (torch, stable-baselines3); ``PPO.load`` imports this
module to rebuild a saved model.
"""

from __future__ import annotations

from itertools import pairwise
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from .. import _obs_layout as L
from ..task.observation import SLOT, ObsLayout


def error_indices(layout: ObsLayout) -> tuple[list[int], list[int], list[int]]:
    """Indices of the error entries in an observation of ``layout``.

    Returns ``(leader, slot_errors, slot_weights)``: the 6 leader-error entries,
    the 6·K neighbour error entries (slot k's relative position and velocity),
    and for each of those the index of its slot's ``mask`` and ``a_ij``
    (as two interleaved lists: ``slot_weights[2m]`` = mask, ``[2m+1]`` = a_ij
    of slot_errors[m]).
    """
    parts = layout.parts()
    leader = [*range(parts["leader_error"].start, parts["leader_error"].stop)]
    leader += [*range(parts["leader_velocity"].start, parts["leader_velocity"].stop)]
    errors, weights = [], []
    for k in range(layout.max_in_degree):
        base = layout.neighbours + SLOT * k
        for j in range(L.SLOT_POSITION, SLOT):  # the position then the velocity error
            errors.append(base + j)
            weights += [base + L.SLOT_MASK, base + L.SLOT_WEIGHT]
    return leader, errors, weights


def symlog(x: th.Tensor) -> th.Tensor:
    return th.sign(x) * th.log1p(th.abs(x))


def _mlp(sizes: list[int], bias: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in pairwise(sizes):
        layers += [nn.Linear(a, b, bias=bias), nn.Tanh()]
    return nn.Sequential(*layers)


class ErrorMlpExtractor(nn.Module):
    """SB3 ``mlp_extractor``: a bias-free actor on the errors, a full critic."""

    def __init__(self, feature_dim: int, indices: dict[str, list[int]], hidden: list[int]) -> None:
        super().__init__()
        self.register_buffer("leader", th.as_tensor(indices["leader"], dtype=th.long))
        self.register_buffer("errors", th.as_tensor(indices["errors"], dtype=th.long))
        w = th.as_tensor(indices["weights"], dtype=th.long).reshape(-1, 2)
        self.register_buffer("mask_idx", w[:, 0].clone())
        self.register_buffer("weight_idx", w[:, 1].clone())
        n_in = len(indices["leader"]) + len(indices["errors"])
        self.policy_net = _mlp([n_in, *hidden], bias=False)
        self.value_net = _mlp([feature_dim, *hidden], bias=True)
        self.latent_dim_pi = hidden[-1]
        self.latent_dim_vf = hidden[-1]

    def weighted_errors(self, obs: th.Tensor) -> th.Tensor:
        """(rows, 6·K): each slot's mask·a_ij times its position and velocity errors."""
        return obs[:, self.mask_idx] * obs[:, self.weight_idx] * obs[:, self.errors]

    def actor_input(self, obs: th.Tensor) -> th.Tensor:
        return symlog(th.cat([obs[:, self.leader], self.weighted_errors(obs)], dim=1))

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self.policy_net(self.actor_input(features))

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self.value_net(symlog(features))


class EdgeMlpExtractor(ErrorMlpExtractor):
    """SB3 ``mlp_extractor`` of the edge actor: one bias-free MLP on each slot's
    weighted errors (``symlog``), summed over the slots; the same critic. With
    ``leader_term``, a second bias-free MLP on the ``indices["leader"]`` entries
    (the leader error and leader velocity error, 0 for an agent without a leader
    link) is added to the sum; without it they are not read."""

    def __init__(
        self,
        feature_dim: int,
        indices: dict[str, list[int]],
        hidden: list[int],
        leader_term: bool = False,
    ) -> None:
        leader = indices["leader"] if leader_term else []
        super().__init__(feature_dim, {**indices, "leader": leader}, hidden)
        self.policy_net = _mlp([SLOT_ERRORS, *hidden], bias=False)
        self.leader_net = _mlp([len(leader), *hidden], bias=False) if leader_term else None

    def actor_input(self, obs: th.Tensor) -> th.Tensor:
        """(rows, K, 6): :meth:`weighted_errors` per slot."""
        return self.weighted_errors(obs).reshape(obs.shape[0], -1, SLOT_ERRORS)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        leader = features[:, self.leader] if self.leader_net is not None else None
        return self.slot_sum(self.actor_input(features), leader)

    def slot_sum(self, slots: th.Tensor, leader: th.Tensor | None = None) -> th.Tensor:
        """The actor's latent from (rows, K, 6) weighted slot errors, for any K, and
        (with a leader term) the rows' leader entries."""
        latent = self.policy_net(symlog(slots)).sum(dim=1)
        if self.leader_net is not None:
            if leader is None:
                raise ValueError("this edge actor has a leader term: pass the leader entries")
            latent = latent + self.leader_net(symlog(leader))
        return latent


#: Errors per neighbour slot the edge actor reads: relative position and velocity.
SLOT_ERRORS = 6


def edge_slot_errors(obs: np.ndarray, layout: ObsLayout) -> np.ndarray:
    """(rows, K, 6) float32: each neighbour slot's ``mask·a_ij`` times its relative
    position and velocity errors (``ObsLayout.weighted_slot_errors``), from
    observations of ``layout`` (any in-degree K)."""
    return layout.weighted_slot_errors(np.asarray(obs, dtype=np.float32))


def edge_mean(
    policy: ActorCriticPolicy, slots: np.ndarray, leader: np.ndarray | None = None
) -> np.ndarray:
    """The edge actor's mean action for (rows, K, 6) weighted slot errors
    (:func:`edge_slot_errors`), for any K: ``head(Σ_k MLP(symlog(slot_k)))``, plus
    the leader term's MLP of ``leader`` (rows, 6) where the actor has one."""
    extractor = policy.mlp_extractor
    if not isinstance(extractor, EdgeMlpExtractor):
        raise TypeError(f"the policy's actor is {type(extractor).__name__}, not an edge actor")
    with th.no_grad():
        lead = None if leader is None else th.as_tensor(leader, dtype=th.float32)
        latent = extractor.slot_sum(th.as_tensor(slots, dtype=th.float32), lead)
        return policy.action_net(latent).numpy()


def edge_has_leader_term(policy: ActorCriticPolicy) -> bool:
    """Whether an edge actor also reads the leader error (``edge_leader``)."""
    return getattr(policy.mlp_extractor, "leader_net", None) is not None


class ErrorResidualPolicy(ActorCriticPolicy):
    """Actor-critic whose mean action is an odd function of the errors, 0 at 0.

    ``policy_kwargs``: ``indices`` (from :func:`error_indices`, as a dict with
    keys ``leader``, ``errors``, ``weights``), ``hidden`` (layer widths,
    default [64, 64]), ``edge`` (the edge actor, :class:`EdgeMlpExtractor`; it
    ignores ``leader``) and ``edge_leader`` (the edge actor's term on
    ``leader``). The output layer starts at zero (the residual starts as the
    expert) and has no bias. Works with the flatten features extractor (the
    observation as is).
    """

    def __init__(
        self,
        *args: Any,
        indices: dict[str, list[int]],
        hidden: list[int] | None = None,
        edge: bool = False,
        edge_leader: bool = False,
        **kwargs: Any,
    ) -> None:
        self._indices = {k: [int(i) for i in v] for k, v in indices.items()}
        self._hidden = [int(h) for h in (hidden or [64, 64])]
        self._edge = bool(edge)
        self._edge_leader = bool(edge_leader)
        if self._edge_leader and not self._edge:
            raise ValueError("edge_leader is a term of the edge actor: pass edge=True too")
        if kwargs.get("use_sde"):
            raise ValueError("ErrorResidualPolicy supports Gaussian exploration only (no gSDE)")
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        if self._edge:
            self.mlp_extractor = EdgeMlpExtractor(
                self.features_dim, self._indices, self._hidden, self._edge_leader
            )
        else:
            self.mlp_extractor = ErrorMlpExtractor(self.features_dim, self._indices, self._hidden)

    def _build(self, lr_schedule: Any) -> None:
        super()._build(lr_schedule)
        width, dim = self.mlp_extractor.latent_dim_pi, self.action_space.shape[0]
        self.action_net = nn.Linear(width, dim, bias=False)
        nn.init.zeros_(self.action_net.weight)
        self.optimizer = self.optimizer_class(
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )


def policy_kwargs_for(
    layout: ObsLayout,
    hidden: list[int] | None = None,
    feedforward: bool = False,
    memory: int = 0,
    edge: bool = False,
    edge_leader: bool = False,
) -> dict[str, Any]:
    """``policy_kwargs`` of :class:`ErrorResidualPolicy` for observations of ``layout``.

    ``feedforward``: the actor also reads the reference's acceleration χ̈_d (the
    ``reference_accel`` entries), which a policy flying without the expert needs
    to follow a turning reference with no steady lag; its mean action is then 0
    where the errors and χ̈_d are all 0.

    ``memory``: the number of memory entries after the observation
    (:mod:`~quadformation.task.memory`: 3 per feature), which the actor reads too
    (odd inputs like the errors, so the mean action stays 0 where they and the
    features are 0).

    ``edge``: the edge actor (:class:`EdgeMlpExtractor`), which reads the
    neighbour slots only (no ``feedforward`` or ``memory``); ``edge_leader``: and
    a term of its own on the leader error and leader velocity error.
    """
    if edge and (feedforward or memory):
        raise ValueError("the edge actor reads the neighbour slots only: no feedforward or memory")
    if edge_leader and not edge:
        raise ValueError("edge_leader is a term of the edge actor: pass edge=True too")
    leader, errors, weights = error_indices(layout)
    if feedforward:
        ref = layout.parts()["reference_accel"]
        leader = [*range(ref.start, ref.stop), *leader]
    leader += [*range(layout.size, layout.size + memory)]
    return {
        "indices": {"leader": leader, "errors": errors, "weights": weights},
        "hidden": list(hidden or [64, 64]),
        **({"edge": True} if edge else {}),
        **({"edge_leader": True} if edge_leader else {}),
    }


__all__ = [
    "EdgeMlpExtractor",
    "ErrorResidualPolicy",
    "edge_has_leader_term",
    "edge_mean",
    "edge_slot_errors",
    "error_indices",
    "policy_kwargs_for",
    "symlog",
]
