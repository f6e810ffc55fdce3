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
metadata says ``"pooled_slots": true`` both apply it.
"""

from __future__ import annotations

import numpy as np

from .. import _obs_layout as L
from .observation import ObsLayout


def pooled_layout(layout: ObsLayout) -> ObsLayout:
    """The layout of :func:`pool_slots`'s output for observations of ``layout``."""
    return ObsLayout(1, layout.action_dim, layout.absolute, comms=False)


def pool_slots(obs: np.ndarray, layout: ObsLayout) -> np.ndarray:
    """Observations (..., layout.size + extra) as (..., pooled_layout(layout).size + extra),
    in ``obs``'s dtype (the module docstring says what the pooled slot holds)."""
    obs = np.asarray(obs)
    if obs.shape[-1] < layout.size:
        raise ValueError(
            f"observation has {obs.shape[-1]} entries; this layout has {layout.size} "
            "(and any memory features after them)"
        )
    head, tail = obs[..., : layout.size], obs[..., layout.size :]
    mask = layout.split(head)["neighbours"][..., L.SLOT_MASK]  # (..., K)
    heard = (mask > 0).any(axis=-1).astype(obs.dtype)
    pooled = np.zeros((*obs.shape[:-1], L.SLOT), obs.dtype)
    pooled[..., L.SLOT_MASK] = heard
    pooled[..., L.SLOT_WEIGHT] = heard
    pooled[..., L.SLOT_POSITION :] = layout.consensus_errors(head)
    kept = [head[..., : layout.neighbours], pooled]
    if layout.absolute:
        kept.append(head[..., layout.absolute_start : layout.comms_start])
    return np.concatenate([*kept, tail], axis=-1)


__all__ = ["pool_slots", "pooled_layout"]
