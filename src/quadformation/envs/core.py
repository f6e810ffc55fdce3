"""The batched task core shared by every adapter (ParallelEnv, vector envs, simulate).

:class:`FormationCore` owns a :class:`~quadformation.world.WorldState` of ``B``
envs, the generator, the observation builder and the action scaling, and
implements reset/step over arrays (B, n, ...). Adapters only pack and unpack.

Reward (per env, ``reward_mode="team"``, the same for every agent)::

    r = −(w_f·E_f + w_c·E_c) − w_u·mean_i ‖a_i‖² − crash_penalty·[crash]

``reward_mode="local"`` gives agent i
``r_i = −(w_f·e_i + w_c·b_i·‖e_L,i‖) − w_u·‖a_i‖² − crash_penalty·[crash]``,
with ``e_i = sqrt(Σ_{j ∈ N_i} ‖p_i − p_j − Δ_ij‖²)`` over its own in-edges and
``e_L,i`` its leader-relative error (13): terms agent i can observe.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import world
from .._types import Float32Array, FloatArray
from ..actions import DEFAULT_ACCELERATION_SCALE, ActionScale, check_actions
from ..observation import Observer, ObsLayout
from ..scenario import SECTIONS, Scenario, load_scenario

INNER_LOOPS = ("finite_time", "ideal")
ACTION_MODES = ("acceleration", "thrust_torque")
REWARD_MODES = ("team", "local")
CRASH_REASONS = ("", "non_finite", "tilt", "out_of_bounds", "ground", "collision")


@dataclass(frozen=True)
class RewardConfig:
    """Reward weights (see the module docstring)."""

    formation_weight: float = 1.0
    centroid_weight: float = 1.0
    effort_weight: float = 0.0
    crash_penalty: float = 10.0
    mode: str = "team"

    def __post_init__(self) -> None:
        if self.mode not in REWARD_MODES:
            raise ValueError(f"reward_mode={self.mode!r} is not one of {REWARD_MODES}")
        for name in ("formation_weight", "centroid_weight", "effort_weight", "crash_penalty"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}={v!r}: expected a finite number >= 0")


def _check_max_cycles(value: object, batch: int) -> int | np.ndarray:
    """An episode length in steps: one whole number >= 1, or one per env (B,)."""
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise ValueError(f"max_cycles={value!r}: expected a whole number >= 1")
        return value
    arr = np.asarray(value)
    if arr.shape != (batch,) or arr.dtype.kind not in "iu" or np.any(arr < 1):
        raise ValueError(
            f"max_cycles={value!r}: expected a whole number >= 1 or {batch} of them (one per env)"
        )
    return arr.astype(np.int64)


def world_mode(action_mode: str, inner_loop: str) -> str:
    """The world's command mode for an env's action mode and inner loop."""
    if action_mode not in ACTION_MODES:
        raise ValueError(f"action_mode={action_mode!r} is not one of {ACTION_MODES}")
    if inner_loop not in INNER_LOOPS:
        raise ValueError(f"inner_loop={inner_loop!r} is not one of {INNER_LOOPS}")
    if action_mode == "thrust_torque":
        return "thrust_torque"
    return "acceleration" if inner_loop == "finite_time" else "acceleration_ideal"


class FormationCore:
    """Batched formation task: B envs × n agents, arrays in and out."""

    def __init__(
        self,
        scenario: Scenario,
        batch: int = 1,
        *,
        action_mode: str = "acceleration",
        inner_loop: str = "finite_time",
        acceleration_scale: float = DEFAULT_ACCELERATION_SCALE,
        reward: RewardConfig | None = None,
        absolute_observations: bool = False,
        max_cycles: int | np.ndarray | None = None,
    ) -> None:
        if not isinstance(batch, int) or batch < 1:
            raise ValueError(f"num_envs={batch!r}: expected a whole number >= 1")
        self.scenario = scenario
        self.batch = batch
        self.n_agents = scenario.n_agents
        self.action_mode = action_mode
        self.inner_loop = inner_loop
        self.mode = world_mode(action_mode, inner_loop)
        self.actions = ActionScale.for_scenario(scenario, self.mode, acceleration_scale)
        self.reward_config = reward or RewardConfig()
        if max_cycles is None:
            max_cycles = scenario.time.max_cycles
        self.max_cycles = _check_max_cycles(max_cycles, batch)
        self.layout = ObsLayout(
            scenario.topology.max_in_degree, self.actions.dim, bool(absolute_observations)
        )
        self.observer = Observer(scenario, self.layout)
        self._gains = scenario.gains.attitude_array()
        self._limits = world.limits_array(scenario)
        self._has_gusts = bool(
            scenario.position_disturbance.gusts or scenario.attitude_disturbance.gusts
        )
        self._edges = scenario.topology.edges()
        self.rngs = world.generators(None, batch)
        self.state: world.WorldState | None = None
        self.prev_action = np.zeros((batch, self.n_agents, self.actions.dim), dtype=np.float32)

    # -- reset -------------------------------------------------------------------------------
    def seed(self, seed: int | None) -> None:
        """Re-seed: env k's generator gets ``seed + k`` (fresh entropy for None)."""
        self.rngs = world.generators(seed, self.batch)

    def reset(self, seed: int | None = None) -> Float32Array:
        """Reset every env; a given seed re-seeds the generators first."""
        if seed is not None:
            self.seed(seed)
        self.state = world.reset(self.scenario, self.rngs)
        self.prev_action[:] = 0.0
        return self.observe()

    def reset_rows(self, rows: np.ndarray) -> None:
        """Reset the envs ``rows`` in place (auto-reset of vector envs)."""
        world.reset_rows(self._require(), self.scenario, rows, self.rngs)
        self.prev_action[rows] = 0.0

    def observe(
        self, rows: np.ndarray | None = None, reference: tuple | None = None
    ) -> Float32Array:
        """Observations (B, n, obs_dim) float32, or (len(rows), n, obs_dim) for ``rows``.

        ``reference``: χ_d, χ̇_d, χ̈_d at the envs' times, if already evaluated.
        """
        s = self._require()
        if rows is None:
            obs = self.observer(s.x, s.t, s.u_real, self.prev_action, self.rngs, reference)
        else:
            rngs = [self.rngs[r] for r in rows]
            obs = self.observer(s.x[rows], s.t[rows], s.u_real[rows], self.prev_action[rows], rngs)
        return obs  # finite: the observer gives 0 for a diverged plant's entries

    def _require(self) -> world.WorldState:
        if self.state is None:
            raise RuntimeError("call reset() before step() or observe()")
        return self.state

    # -- step --------------------------------------------------------------------------------
    def step(
        self, actions: np.ndarray
    ) -> tuple[Float32Array, FloatArray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Apply normalised actions (B, n, A); returns obs, rewards (B, n), terminated (B,),
        truncated (B,) and info arrays."""
        s = self._require()
        a = np.asarray(actions)
        expected = (self.batch, self.n_agents, self.actions.dim)
        if a.shape != expected:
            raise ValueError(f"actions have shape {a.shape}; expected {expected}")
        check_actions(a)
        command = self.actions.to_physical(a)
        world.step(
            s,
            self.scenario,
            command,
            mode=self.mode,
            gains=self._gains,
            limits=self._limits,
            rngs=self.rngs if self._has_gusts else None,
        )
        self.prev_action[:] = a
        reference = self.scenario.reference(s.t)  # once per step
        e_f, e_c, reason = world.assess(s, self.scenario, reference[0], self._edges)
        if self.scenario.termination.collision_radius is not None:
            reason = np.where(reason == 0, self._collisions(), reason)
        terminated = reason > 0
        truncated = (s.steps >= self.max_cycles) & ~terminated
        rewards = self.reward(e_f, e_c, a, terminated)
        info = {
            "formation_error": e_f,
            "centroid_error": e_c,
            "crash_reason": reason,
            "saturated": s.saturated.copy(),
        }
        return self.observe(reference=reference), rewards, terminated, truncated, info

    def local_errors(self) -> tuple[FloatArray, FloatArray]:
        """Per-agent in-edge formation error e_i and leader error b_i‖e_L,i‖, (B, n) each."""
        s = self._require()
        topo = self.scenario.topology
        rel = s.x[..., 0:3] - self.scenario.offsets
        d = rel[:, :, None, :] - rel[:, topo.neighbors, :]
        sq = np.einsum("bikc,bikc->bik", d, d) * topo.mask
        e_i = np.sqrt(sq.sum(axis=-1))
        pd, _, _ = self.scenario.reference(s.t)
        e_l = rel + self.scenario.offsets.mean(axis=0) - pd[:, None, :]
        lead = (topo.leader > 0) * np.linalg.norm(e_l, axis=-1)
        return e_i, lead

    def reward(
        self, e_f: FloatArray, e_c: FloatArray, actions: np.ndarray, terminated: np.ndarray
    ) -> FloatArray:
        rc = self.reward_config
        crash = rc.crash_penalty * terminated
        effort: np.ndarray | float = 0.0
        if rc.effort_weight:
            effort = np.einsum("bia,bia->bi", actions, actions, dtype=np.float64)
        if rc.mode == "team":
            r = -(rc.formation_weight * e_f + rc.centroid_weight * e_c) - crash
            if rc.effort_weight:
                r = r - rc.effort_weight * effort.mean(axis=1)  # type: ignore[union-attr]
            return np.repeat(r[:, None], self.n_agents, axis=1)
        e_i, lead = self.local_errors()
        r = -(rc.formation_weight * e_i + rc.centroid_weight * lead) - rc.effort_weight * effort
        return r - crash[:, None]

    def crash_reason(self) -> np.ndarray:
        """Index into ``CRASH_REASONS`` per env (0: no crash)."""
        s = self._require()
        _, _, reason = world.assess(s, self.scenario, edges=self._edges)
        if self.scenario.termination.collision_radius is not None:
            reason = np.where(reason == 0, self._collisions(), reason)
        return reason

    def _collisions(self) -> np.ndarray:
        """5 where two agents are closer than the collision radius, else 0 (O(n²))."""
        s = self._require()
        radius = self.scenario.termination.collision_radius
        if radius is None or self.n_agents < 2:
            return np.zeros(self.batch, dtype=np.int64)
        p = s.x[..., 0:3]
        gap = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
        idx = np.arange(self.n_agents)
        gap[:, idx, idx] = np.inf
        return np.where(gap.min(axis=(1, 2)) < radius, 5, 0)

    def global_state(self) -> Float32Array:
        """(B, 12n + 6) float32: every agent's [p, v, Φ, Φ̇], then χ_d and χ̇_d."""
        s = self._require()
        pd, vd, _ = self.scenario.reference(s.t)
        flat = s.x.reshape(self.batch, -1)
        out = np.concatenate([flat, pd, vd], axis=1).astype(np.float32)
        np.nan_to_num(out, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        return out


def resolve_scenario(scenario: str | Path | Scenario, overrides: dict[str, Any]) -> Scenario:
    """Load ``scenario`` with keyword overrides of its sections; unknown keywords raise."""
    unknown = set(overrides) - SECTIONS
    if unknown:
        raise TypeError(
            f"unknown keyword argument(s) {sorted(unknown)}: not an env argument and not a "
            f"scenario section (sections: {sorted(SECTIONS)})"
        )
    return load_scenario(scenario, **overrides)


def build_core(
    scenario: str | Path | Scenario = "paper",
    num_envs: int = 1,
    *,
    action_mode: str = "acceleration",
    inner_loop: str = "finite_time",
    reward_mode: str = "team",
    formation_weight: float = 1.0,
    centroid_weight: float = 1.0,
    effort_weight: float = 0.0,
    crash_penalty: float = 10.0,
    absolute_observations: bool = False,
    acceleration_scale: float = DEFAULT_ACCELERATION_SCALE,
    max_cycles: int | np.ndarray | None = None,
    **scenario_overrides: Any,
) -> FormationCore:
    """A batched core from the env arguments (documented on ``FormationEnv``).

    Every adapter (ParallelEnv, Gymnasium env and vector env, SB3 VecEnv) is
    built through this one function.
    """
    return FormationCore(
        resolve_scenario(scenario, scenario_overrides),
        num_envs,
        action_mode=action_mode,
        inner_loop=inner_loop,
        acceleration_scale=acceleration_scale,
        reward=RewardConfig(
            formation_weight, centroid_weight, effort_weight, crash_penalty, reward_mode
        ),
        absolute_observations=absolute_observations,
        max_cycles=max_cycles,
    )
