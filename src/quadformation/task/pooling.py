"""A slot-free view of an agent's observation: its neighbour slots summed into one.

The observation holds one slot per in-neighbour, padded to the team's largest
in-degree K and ordered by the neighbours' indices. A network that reads each
slot with weights of its own learns what each slot's neighbour *is* in the
graphs it was trained on: in the training team's chain, slot 0 is always the
neighbour on the leader's side. It then depends on how the agents are
numbered, and cannot read another K at all. The pooled view replaces the K
slots by one, per agent::

    mask           = 1 if any neighbour is heard, else 0      (and weight = mask)
    position_error = Σ_k mask_k·a_ik·position_error_k          (m)
    velocity_error = Σ_k mask_k·a_ik·velocity_error_k          (m/s)

the consensus errors that the paper's law (23) reads. It is the same for every
numbering of the neighbours, and it has one width for every graph: that of
:func:`pooled_layout` (K = 1, no data ages). The fixed parts, the previous
action and the absolute part are kept as they are, and entries after the
observation (memory features, :mod:`~quadformation.task.memory`) are carried
over unchanged. :func:`pool_slots` computes it; the SB3 wrapper
(:class:`~quadformation.envs.pooling.PooledVecEnv`) and a loaded policy whose
metadata says ``"pooled_slots": true`` (or ``"hop"``, below) both apply it.

**Split by hops** (``pooling="hop"``). The one sum keeps no cue of where the
leader is, which the per-slot network read from slot 0. The hop view keeps
that cue without the numbering: two pooled slots, the same sums over two
groups of heard neighbours, slot 0 over those *nearer the leader* than the
agent and slot 1 over the rest. "Nearer" counts hops of the communication
graph (:func:`hops_to_leader`: 0 for an agent with b_i > 0, else one more
than its nearest in-neighbour), a static fact of the graph that each agent
learns once from its neighbours. It needs one graph: a scenario whose
``[comms.switching]`` changes the graph is refused.

**Normalised** (``pooling="hop_normalised"``). The hop view's sums grow with
the number of neighbours in a group (a star's hub sums all its leaves). This
view divides them, and the leader error and leader velocity error times b_i,
by the agent's heard weight b_i + Σ_k mask_k·a_ik: the weights the expert's
``default`` law gives its terms (row-stochastic: ``consensus_weights = "normalised"``),
so every input reads on the scale of one neighbour whatever the degree.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _obs_layout as L
from .observation import ObsLayout

#: The pooled views: one sum, two split by hops to the leader, and those two with
#: the expert's normalisation.
POOLINGS = ("sum", "hop", "hop_normalised")


def check_pooling(pooling: Any, where: str) -> str:
    """``pooling`` if it is one of :data:`POOLINGS`, else a ValueError naming ``where``."""
    if not isinstance(pooling, str) or pooling not in POOLINGS:
        raise ValueError(f"{where}={pooling!r}, expected one of {POOLINGS}")
    return pooling


def pooling_of(pooled_slots: Any, where: str) -> str | None:
    """The pooling a model's ``pooled_slots`` metadata names: None for false (the
    model reads the slots), ``"sum"`` for true, or a hop view by its name; any
    other value is a ValueError naming ``where``."""
    if pooled_slots is False:
        return None
    if pooled_slots is True:
        return "sum"
    if isinstance(pooled_slots, str) and pooled_slots in POOLINGS[1:]:
        return pooled_slots
    raise ValueError(
        f"{where}: pooled_slots={pooled_slots!r}, expected true, false or one of {POOLINGS[1:]}"
    )


def pooled_layout(layout: ObsLayout, pooling: str = "sum") -> ObsLayout:
    """The layout of :func:`pool_slots`'s output for observations of ``layout``."""
    slots = 1 if check_pooling(pooling, "pooling") == "sum" else 2
    return ObsLayout(slots, layout.action_dim, layout.absolute, comms=False)


def hops_to_leader(topology: Any) -> np.ndarray:
    """(n,) int64: each agent's hops to the leader along the links it hears.

    0 for an agent with a leader link (b_i > 0), else 1 + the least of its
    in-neighbours' (every agent is reached: a Topology checks that it is).
    """
    n = topology.n_agents
    hops = np.where(topology.leader > 0, 0, n).astype(np.int64)
    for _ in range(n):
        heard = np.where(topology.mask, hops[topology.neighbors], n)
        nearer = np.minimum(hops, np.minimum(heard.min(axis=1, initial=n) + 1, n))
        if np.array_equal(nearer, hops):
            break
        hops = nearer
    return hops


def upstream_slots(scenario: Any) -> np.ndarray:
    """(n, K) bool: slot k of agent i holds an in-neighbour nearer the leader
    (:func:`hops_to_leader`) than agent i, for the observations of ``scenario``.

    Raises ValueError for a scenario whose ``[comms.switching]`` changes the graph
    (the slots then hold other neighbours from one graph to the next).
    """
    comms = getattr(scenario, "comms", None)
    switching = None if comms is None else comms.switching
    if switching is not None and len(switching.graphs) > 1:
        raise ValueError(
            f"scenario {scenario.name!r}: pooling by hops needs one communication graph; "
            f"its [comms.switching] has {len(switching.graphs)} (use pooling='sum')"
        )
    topo = scenario.topology
    hops = hops_to_leader(topo)
    return topo.mask & (hops[topo.neighbors] < hops[:, None])


def pool_slots(
    obs: np.ndarray,
    layout: ObsLayout,
    upstream: np.ndarray | None = None,
    normalise: bool = False,
) -> np.ndarray:
    """Observations (..., layout.size + extra) as (..., pooled_layout(layout).size + extra),
    in ``obs``'s dtype (the module docstring says what the pooled slots hold).

    ``upstream``: None for one pooled slot; for the hop view, each row's slots
    that hold a neighbour nearer the leader, (..., K) bool broadcast against the
    rows (:func:`upstream_slots`, indexed by each row's agent). ``normalise``:
    divide the sums, and the leader errors times b_i, by b_i + Σ heard a_ik.
    """
    obs = np.asarray(obs)
    if obs.shape[-1] < layout.size:
        raise ValueError(
            f"observation has {obs.shape[-1]} entries; this layout has {layout.size} "
            "(and any memory features after them)"
        )
    head, tail = obs[..., : layout.size], obs[..., layout.size :]
    parts = layout.split(head)
    heard = parts["neighbours"][..., L.SLOT_MASK] > 0  # (..., K)
    if upstream is None:
        groups = [None]
    else:
        near = np.broadcast_to(np.asarray(upstream, dtype=bool), heard.shape)
        groups = [near, ~near]
    kept = [head[..., : layout.neighbours]]
    scale = 1
    if normalise:
        b = parts["leader_weight"][..., 0]
        total = b + np.where(heard, parts["neighbours"][..., L.SLOT_WEIGHT], 0).sum(axis=-1)
        # An agent that hears no one and no leader has only zeros to scale.
        scale = (1 / np.where(total > 0, total, 1)).astype(obs.dtype)
        at = layout.parts()
        lead = slice(at["leader_error"].start, at["leader_velocity"].stop)
        fixed = kept[0].copy()
        fixed[..., lead] *= (b * scale)[..., None]
        kept = [fixed]
        scale = scale[..., None]
    for group in groups:
        anyone = (heard if group is None else heard & group).any(axis=-1).astype(obs.dtype)
        pooled = np.zeros((*obs.shape[:-1], L.SLOT), obs.dtype)
        pooled[..., L.SLOT_MASK] = anyone
        pooled[..., L.SLOT_WEIGHT] = anyone
        pooled[..., L.SLOT_POSITION :] = scale * layout.consensus_errors(head, group)
        kept.append(pooled)
    if layout.absolute:
        kept.append(head[..., layout.absolute_start : layout.comms_start])
    return np.concatenate([*kept, tail], axis=-1)


class SlotPooling:
    """:func:`pool_slots` for the agent rows of a batch of envs of one scenario
    (rows env-major: row r is agent ``r % n`` of env ``r // n``).

    ``pooling``: one of :data:`POOLINGS`. ``layout``: the full observation's;
    :attr:`pooled` is the output's.
    """

    def __init__(self, scenario: Any, layout: ObsLayout, pooling: str) -> None:
        self.pooling = check_pooling(pooling, "pooling")
        self.layout = layout
        self.pooled = pooled_layout(layout, pooling)
        self.n_agents = scenario.n_agents
        self.upstream = None if pooling == "sum" else upstream_slots(scenario)
        self.normalise = pooling == "hop_normalised"

    def __call__(self, obs: np.ndarray, rows: Any = None) -> np.ndarray:
        """``obs``: (R, size + extra) agent rows, or one row (size + extra,);
        ``rows``: their row numbers (None: 0..R-1; an int for one row)."""
        if self.upstream is None:
            return pool_slots(obs, self.layout)
        obs = np.asarray(obs)
        if rows is None:
            rows = np.arange(obs.shape[0]) if obs.ndim > 1 else 0
        upstream = self.upstream[np.asarray(rows) % self.n_agents]
        return pool_slots(obs, self.layout, upstream, self.normalise)


__all__ = [
    "POOLINGS",
    "SlotPooling",
    "check_pooling",
    "hops_to_leader",
    "pool_slots",
    "pooled_layout",
    "pooling_of",
    "upstream_slots",
]
