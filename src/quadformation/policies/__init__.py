"""Policies: the paper's expert, analytic baselines and learned models, in one registry.

* :mod:`.base`: the protocol every policy meets (``reset(rows=None)``,
  ``act(obs_rows)``), :class:`CallablePolicy` for plain functions and
  :class:`AgentDictPolicy`, any of them on a ParallelEnv's dicts;
* :mod:`.analytic`: :class:`ExpertPolicy` and the analytic baselines;
* :mod:`.sb3`: SB3 models (the shipped ``residual-ppo`` and ``ppo`` weights);
* :mod:`.registry`: the names (:func:`policy_names`), :func:`make_policy` and
  :func:`resolve_policy`, which the benchmark, the CLI and ``render`` use.
"""

from __future__ import annotations

from .analytic import (
    POLICIES,
    ExpertPolicy,
    HoverPolicy,
    combine_residual,
    error_gate,
    follower_mask,
    make_analytic,
)
from .base import AgentDictPolicy, BatchPolicy, CallablePolicy, act_on_agents
from .registry import make_policy, policy_names, resolve_policy
from .sb3 import LEARNED_POLICIES, SB3Policy, read_model_metadata, weights_path

__all__ = [
    "LEARNED_POLICIES",
    "POLICIES",
    "AgentDictPolicy",
    "BatchPolicy",
    "CallablePolicy",
    "ExpertPolicy",
    "HoverPolicy",
    "SB3Policy",
    "act_on_agents",
    "combine_residual",
    "error_gate",
    "follower_mask",
    "make_analytic",
    "make_policy",
    "policy_names",
    "read_model_metadata",
    "resolve_policy",
    "weights_path",
]
