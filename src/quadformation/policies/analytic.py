"""Analytic policies acting from local observations: the paper's expert and baselines.

Each policy is a callable mapping a dict of observations to a dict of actions
(PettingZoo style) and, via :meth:`act`, arrays (R, obs_dim) to (R, A).

* :class:`ExpertPolicy`: the paper's controller (23)+(20) (and (26), (30), (32)
  in ``thrust_torque`` mode) with the env scenario's gains.
* ``expert-no-observer``: the same without the disturbance observers.
* ``expert-observer-layer``: the same with a boundary layer of 1 mm/s in the
  position observer's sign (``Gains.position_observer_layer``), so that its
  estimate is not held on the lattice of the printed Euler step.
* ``linear-consensus``: the classical PD consensus law, (23) with α1 = 1 (so
  α2 = 1) and no observer: Lipschitz, asymptotic convergence.
* ``hover``: the command that holds a nominal quadrotor level (zero u).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _obs_layout as L
from ..control.expert import make_expert
from ..control.gains import PRESETS, Gains
from .base import act_on_agents

#: The analytic policies, by name (:func:`make_analytic`).
POLICIES = (
    "expert",
    "expert-fast-attitude",
    "expert-no-observer",
    "expert-observer-layer",
    "linear-consensus",
    "hover",
)
# The boundary layer of ``expert-observer-layer`` (m/s): set once, not tuned (docs/benchmark.md).
OBSERVER_LAYER = 1e-3


def _core(env: Any) -> Any:
    """The batched core behind an env, a vector env, or a core itself."""
    from ..task.core import FormationCore

    if isinstance(env, FormationCore):
        return env
    core = getattr(getattr(env, "unwrapped", env), "core", None)
    if not isinstance(core, FormationCore):
        raise TypeError(f"{env!r} is not a quadformation env or FormationCore")
    return core


class ExpertPolicy:
    """The paper's expert for a quadformation env, from the agents' observations alone.

    ``ExpertPolicy(env)`` reads the env's scenario (nominal parameters, gains,
    control period) and action scaling. Its observers and differentiators are
    stateful: call :meth:`reset` at the start of every episode (the env's
    ``reset`` does not know about the policy). Works for the ParallelEnv (dicts)
    and, through :meth:`act`, for batched rows from the vector envs (rows in
    env-major order: env b, agent i is row b·n + i).

    Its output saturates at the action box; ``clipped`` counts rows clipped in
    the last call.
    """

    def __init__(self, env: Any, gains: Gains | None = None) -> None:
        self.core = _core(env)
        self._env = env
        self._expert = make_expert(self.core, gains)

    @property
    def gains(self) -> Gains:
        return self._expert.gains

    @property
    def clipped(self) -> int:
        return int(self._expert.clipped.sum())

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Clear observer state (all rows, or only ``rows`` after an auto-reset)."""
        self._expert.reset(rows)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions (R, A) float32 for observations (R, obs_dim) (float64 ones stay float64)."""
        obs = np.asarray(obs)
        return self._expert(obs if obs.dtype == np.float64 else obs.astype(np.float32))

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions for the env's live agents (``env.agents``) from a dict of observations
        (:func:`~quadformation.policies.base.act_on_agents`: with ``[[failures]]`` a
        departed drone's row is zeros; otherwise every agent's observation is needed)."""
        return act_on_agents(self.act, self.core, observations, getattr(self._env, "agents", None))


class HoverPolicy:
    """Holds every quadrotor level at nominal hover thrust; ignores observations."""

    def __init__(self, env: Any) -> None:
        core = _core(env)
        from ..sim.world import hover_command

        cmd = hover_command(core.scenario, 1, core.mode)[0, 0]
        self._action = core.actions.to_normalized(cmd).astype(np.float32)

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Stateless."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self._action, (len(obs), len(self._action))).copy()

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: self._action.copy() for a in observations}


def combine_residual(
    expert_action: np.ndarray,
    residual: np.ndarray,
    scale: float,
    gate: np.ndarray | None = None,
) -> np.ndarray:
    """The residual rule: ``clip(expert + scale·gate·residual, −1, 1)`` (float32).

    ``gate`` (R,): each row's factor in [0, 1] (:func:`error_gate`); None is 1.
    The clip keeps the sum inside the action box; it is the one deliberate
    clipping of actions in the project (residual RL, ``envs.residual``).
    """
    if gate is not None:
        residual = residual * gate[:, None]
    return np.clip(expert_action + scale * residual, -1.0, 1.0).astype(np.float32)


def check_gate_radius(radius: Any, where: str) -> float | None:
    """A residual's gate radius (m): None (no gate) or a finite number > 0."""
    if radius is None:
        return None
    bad = isinstance(radius, bool) or not isinstance(radius, int | float | np.floating)
    if bad or not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"{where}={radius!r}: expected None (no gate) or a number of metres > 0")
    return float(radius)


def error_gate(obs: np.ndarray, layout: Any, radius: float) -> np.ndarray:
    """A residual's dead-zone: ``min(1, (e/radius)²)`` per observation row (R,) float32.

    ``e`` is the agent's observed position error, m: √(‖leader error‖² + Σ over the
    neighbour slots it hears of ‖relative position error‖²), the errors (13)-(14)
    the expert itself acts on (0 where the team flies the formation on the
    reference). At e >= radius the residual acts in full; below it, it fades out
    quadratically, so that in steady state, where the observed errors are the
    sensors' noise and the disturbances' ripple, the expert flies alone.
    """
    parts = layout.split(np.asarray(obs, dtype=np.float64))
    lead, slots = parts["leader_error"], parts["neighbours"]
    heard = slots[..., L.SLOT_MASK : L.SLOT_MASK + 1] > 0
    pos = np.where(heard, slots[..., L.SLOT_POSITION : L.SLOT_POSITION + 3], 0.0)
    e2 = np.einsum("ri,ri->r", lead, lead) + np.einsum("rki,rki->r", pos, pos)
    return np.minimum(1.0, e2 / (radius * radius)).astype(np.float32)


def follower_mask(obs: np.ndarray, layout: Any) -> np.ndarray:
    """1 for an observation row of an agent without a leader link (b_i = 0, the
    observation's ``leader_weight``), else 0: (R,) float32. A residual multiplied by
    it acts on the followers only, and the leader-linked agents fly the expert."""
    parts = layout.split(np.asarray(obs))
    return (parts["leader_weight"][..., 0] == 0).astype(np.float32)


def residual_gate(
    obs: np.ndarray, layout: Any, radius: float | None, followers_only: bool
) -> np.ndarray | None:
    """The factor a residual is multiplied by, per row (R,) float32, or None for 1:
    :func:`error_gate` with ``radius`` (None: no dead-zone), times
    :func:`follower_mask` with ``followers_only``."""
    gate = None if radius is None else error_gate(obs, layout, radius)
    if followers_only:
        mask = follower_mask(obs, layout)
        gate = mask if gate is None else gate * mask
    return gate


def make_analytic(name: str, env: Any) -> Any:
    """A named analytic policy for ``env`` (one of ``POLICIES``)."""
    core = _core(env)
    g = core.scenario.gains
    if name == "expert":
        return ExpertPolicy(env)
    if name == "expert-fast-attitude":  # 0.1's default: the residual-ppo's base
        return ExpertPolicy(env, PRESETS["fast_attitude"])
    if name == "expert-no-observer":
        return ExpertPolicy(env, g.replace(position_observer=False, attitude_observer=False))
    if name == "expert-observer-layer":
        return ExpertPolicy(env, g.replace(position_observer_layer=OBSERVER_LAYER))
    if name == "linear-consensus":
        return ExpertPolicy(env, g.replace(alpha1=1.0, position_observer=False))
    if name == "hover":
        return HoverPolicy(env)
    raise ValueError(f"policy={name!r} is not one of {POLICIES}")
