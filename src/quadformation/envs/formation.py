"""``formation_v0``: the PettingZoo ParallelEnv over the batched formation core."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..scenario import Scenario
from ..sim.world import team_errors
from ..task.actions import DEFAULT_ACCELERATION_SCALE, as_real_array, check_actions
from .core import (
    CORE_ARGUMENTS,
    build_core,
    check_seed,
    is_whole_number,
    reject_unknown_kwargs,
)

# The keywords of FormationEnv and the Gymnasium view: build_core's and theirs.
ENV_ARGUMENTS = CORE_ARGUMENTS | {"scenario", "render_mode"}

# Finite observation bounds (PettingZoo and Gymnasium checkers reject infinite ones);
# far beyond anything a non-crashed episode produces (the bound radius is 100 m).
OBS_BOUND = np.float32(1e9)


class RenderingMixin:
    """Renderer bookkeeping shared by the ParallelEnv and the Gymnasium view."""

    render_mode: str | None
    scenario: Scenario
    core: Any
    _renderer: Any = None

    def _render_update(self) -> None:
        if self.render_mode is None:
            return
        from ..studies.render import follow

        self._renderer = follow(self._renderer, self.scenario, self.render_mode, self.core.state)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class FormationEnv(RenderingMixin, ParallelEnv):
    """Distributed formation flight of n quadrotors tracking a leader's reference.

    ## Description
    n quadrotors with the paper's dynamics (position driven by thrust along the
    body axis, Euler-angle attitude dynamics, parameter uncertainty and external
    disturbances) must hold a geometric formation Δ while the formation's centroid
    tracks the leader's reference χ_d(t). Agent i hears only its in-neighbours in
    the communication graph (``A[i, j] > 0``) and, if ``b_i > 0``, the leader.

    ## Agents
    ``drone_0 … drone_{n-1}``; all act simultaneously.

    ## Action space
    | action_mode     | Box      | physical meaning                                     |
    |-----------------|----------|------------------------------------------------------|
    | "acceleration"  | [-1, 1]³ | virtual control u_i of (10) = acceleration_scale·a   |
    |                 |          | (m/s²), realised through (26) and the inner loop     |
    | "thrust_torque" | [-1, 1]⁴ | T = T_min + (a0+1)/2·(T_max − T_min) (N),            |
    |                 |          | τ = τ_max·a[1:]                                      |

    ``inner_loop="finite_time"`` runs the project's attitude law (32) with the
    observer (30) at the physics rate; ``"ideal"`` realises the thrust vector
    exactly. Actions outside the box or non-finite raise ``ValueError``.

    ## Observation space
    A flat float32 Box per agent: own velocity, attitude and rates, the realised
    control of the last period, the reference acceleration, the leader link
    (weight, error, velocity error), the previous action, and per in-neighbour slot
    (padded to the max in-degree) [mask, a_ij, p_i − p_j − Δ_ij, v_i − v_j];
    optionally absolute positions. ``env.obs_layout.split(obs)`` names the parts;
    see ``quadformation.task.observation`` and docs/env.md for the table.

    ## Rewards
    ``reward_mode="team"``: every agent gets
    ``−(w_f·E_f + w_c·E_c) − w_u·mean‖a‖² − crash_penalty·[crash]`` with
    ``E_f = sqrt(Σ_{edges i<j} ‖p_i − p_j − Δ_ij‖²)`` and ``E_c = ‖mean p − χ_d‖`` (m).
    ``reward_mode="local"``: each agent's own in-edges and leader term.
    ``reward_shape="bounded"``: each ``−w·e`` term becomes ``w·s/(s + e)``
    (``s = error_scale``), so that flying on always pays more than crashing.

    ## Starting state
    The scenario's initial positions (fixed, or uniform in a region), attitudes,
    zero velocities and rates; parameters and disturbances drawn from the
    scenario's randomisation with the reset seed.

    ## Episode end
    Termination on a crash (non-finite state, tilt beyond the limit, leaving the
    bound radius around the reference, ground or collision if enabled), with
    ``infos[agent]["crash_code"]`` (``quadformation.CrashCode``; 0 on every other
    step). Truncation after ``max_cycles`` steps (default: the scenario's
    duration / control period).

    ## Infos
    The same keys on every step from ``reset``, numeric values only:
    ``formation_error``, ``centroid_error`` (float64, m; capped on a crash step,
    see ``envs.core``), ``position_disturbance``, ``attitude_disturbance``
    ((3,) float64), ``saturated`` (bool), ``crash_code`` (int64). With a
    ``[comms]`` section, also ``link_up`` ((K,) bool: the slot's link delivered in
    the last period), ``data_age`` ((K,) float64, s), ``leader_up`` (bool),
    ``leader_data_age`` (float64, s) and ``graph`` (int64, the graph in force).
    With ``[[failures]]``, also ``alive`` (bool) and ``failed`` (int64: 0 none, 1
    motor_out, 2 drop_out); a drone that leaves the team is terminated alone and
    leaves ``agents``, the others fly on.

    ## Arguments
    scenario: preset or file name, path, or ``Scenario`` (default ``"paper"``).
    action_mode: "acceleration" (default) or "thrust_torque".
    inner_loop: "finite_time" (default) or "ideal" (acceleration mode only).
    reward_mode: "team" (default) or "local".
    formation_weight, centroid_weight, effort_weight, crash_penalty: reward weights.
    reward_shape: "linear" (default: −w·e per error term) or "bounded" (w·s/(s + e)).
    error_scale: s of the bounded shape, m (default 1).
    absolute_observations: append p_i, χ_d, χ̇_d to observations (default False).
    acceleration_scale: m/s² per unit action in acceleration mode (default 40).
    max_cycles: episode length in steps (default from the scenario).
    observation_dtype: "float32" (default) or "float64" (control studies: the
    observations as computed, and the expert's observers integrate them so).
    render_mode: None, "rgb_array" or "human".
    Any scenario section (``time=…``, ``disturbance=…``, …): merged into the scenario.

    ## Version History
    * v0: initial release.
    """

    metadata = {
        "name": "formation_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 25,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper",
        *,
        action_mode: str = "acceleration",
        inner_loop: str = "finite_time",
        reward_mode: str = "team",
        formation_weight: float = 1.0,
        centroid_weight: float = 1.0,
        effort_weight: float = 0.0,
        crash_penalty: float = 10.0,
        reward_shape: str = "linear",
        error_scale: float = 1.0,
        absolute_observations: bool = False,
        acceleration_scale: float = DEFAULT_ACCELERATION_SCALE,
        max_cycles: int | None = None,
        observation_dtype: str = "float32",
        render_mode: str | None = None,
        **scenario_overrides: Any,
    ) -> None:
        reject_unknown_kwargs("FormationEnv.__init__", scenario_overrides, ENV_ARGUMENTS)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r} is not one of {self.metadata['render_modes']}"
            )
        self.core = build_core(
            scenario,
            1,
            action_mode=action_mode,
            inner_loop=inner_loop,
            reward_mode=reward_mode,
            formation_weight=formation_weight,
            centroid_weight=centroid_weight,
            effort_weight=effort_weight,
            crash_penalty=crash_penalty,
            reward_shape=reward_shape,
            error_scale=error_scale,
            absolute_observations=absolute_observations,
            acceleration_scale=acceleration_scale,
            max_cycles=max_cycles,
            observation_dtype=observation_dtype,
            **scenario_overrides,
        )
        self.scenario = self.core.scenario
        self.render_mode = render_mode
        self.possible_agents = self.scenario.agents
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        layout = self.core.layout
        obs_space = spaces.Box(
            -self.core.obs_dtype.type(OBS_BOUND),
            self.core.obs_dtype.type(OBS_BOUND),
            shape=(layout.size,),
            dtype=self.core.obs_dtype,
        )
        act_space = spaces.Box(-1.0, 1.0, shape=(self.core.actions.dim,), dtype=np.float32)
        # One object per agent, returned by identity every call (PettingZoo's contract).
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
        n = self.scenario.n_agents
        self.state_space = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(12 * n + 6,), dtype=np.float32)
        self._renderer: Any = None

    # -- spaces ------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    @property
    def obs_layout(self) -> Any:
        """The observation layout (``observation.ObsLayout``) with ``split()``."""
        return self.core.layout

    @property
    def max_cycles(self) -> int:
        return self.core.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        if not is_whole_number(value) or value < 1:
            raise ValueError(f"max_cycles={value!r}: expected a whole number >= 1")
        self.core.max_cycles = int(value)

    # -- API ---------------------------------------------------------------------------------
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        seed = check_seed(seed)
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
        # Any options are accepted and none is used: PettingZoo's API tests reset
        # with options={"options": 1} and expect no error or warning.
        obs = self.core.reset(seed=seed)
        self.agents = list(self.possible_agents)
        self._render_update()
        infos = self._infos(None)
        return self._pack(obs), infos

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if self.core.state is None:
            raise RuntimeError("step() called before reset(): reset() has not been called yet")
        if not self.agents:
            raise RuntimeError(
                "step() called on a finished episode (terminated or truncated); call reset()"
            )
        batch = self._action_batch(actions)
        obs, rew, term, trunc, info = self.core.step(batch, checked=True)
        done_t, done_tr = bool(term[0]), bool(trunc[0])
        observations = self._pack(obs)
        rewards = {a: float(rew[0, self._index[a]]) for a in self.agents}
        # A drone that leaves the team ([[failures]]) terminates alone; the rest fly on.
        alive = self.core.alive[0]
        terminations = {a: done_t or not alive[self._index[a]] for a in self.agents}
        truncations = {a: done_tr for a in self.agents}
        infos = self._infos(info)
        if done_t or done_tr:
            self.agents = []
        else:
            self.agents = [a for a in self.agents if alive[self._index[a]]]
        self._render_update()
        return observations, rewards, terminations, truncations, infos

    def _action_batch(self, actions: object) -> np.ndarray:
        """The (1, n, A) float64 batch of a dict of actions, each validated by agent."""
        if not isinstance(actions, Mapping):
            raise TypeError(
                f"actions must be a dict keyed by agent ({self.agents}) with one array of "
                f"{self.core.actions.dim} numbers each, got {type(actions).__name__}"
            )
        missing = [a for a in self.agents if a not in actions]
        extra = [a for a in actions if a not in self.agents]
        if missing or extra:
            raise ValueError(
                f"actions must have exactly the live agents {self.agents}; "
                f"missing {missing}, unknown or departed {extra}"
            )
        dim = self.core.actions.dim
        # A departed drone's row (frozen, its action unused) holds zeros.
        batch = np.zeros((1, len(self.possible_agents), dim), dtype=np.float64)
        for a in self.agents:
            v = actions[a]
            if type(v) is not np.ndarray or v.dtype.kind not in "fiu":
                v = as_real_array(v, f"actions[{a!r}]")
            if v.shape != (dim,):
                raise ValueError(f"actions[{a!r}] has shape {v.shape}; expected ({dim},)")
            batch[0, self._index[a]] = v
        # One pass over the batch for the values (a pass per agent would double the
        # cost of a step at n = 1000); the entry is named by agent and component.
        agents = self.possible_agents
        check_actions(batch, "actions", lambda idx: f"actions[{agents[idx[1]]!r}][{idx[2]}]")
        return batch

    def _pack(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {a: obs[0, self._index[a]] for a in self.agents}

    def _infos(self, info: dict[str, np.ndarray] | None) -> dict[str, dict[str, Any]]:
        """Per-agent infos: the same keys and numpy dtypes on every step from reset."""
        s = self.core.state
        assert s is not None
        if info is None:
            e_f_b, e_c_b = team_errors(s, self.scenario)
            e_f, e_c = np.float64(e_f_b[0]), np.float64(e_c_b[0])
            code, saturated = np.int64(0), np.zeros(len(self.possible_agents), dtype=bool)
        else:
            e_f = np.float64(info["formation_error"][0])
            e_c = np.float64(info["centroid_error"][0])
            code, saturated = np.int64(info["crash_code"][0]), info["saturated"][0]
        pos, att = self.core.disturbances()
        comms = self.core.comms_info() if self.core.comms is not None else None
        out = {}
        for a in self.agents:
            i = self._index[a]
            out[a] = {
                "formation_error": e_f,  # numpy scalars are immutable: one for all agents
                "centroid_error": e_c,
                "position_disturbance": pos[0, i],
                "attitude_disturbance": att[0, i],
                "saturated": saturated[i],  # np.bool_
                "crash_code": code,
            }
            if self.scenario.failures:
                out[a].update(
                    alive=self.core.alive[0, i].copy(), failed=self.core.failed[0, i].copy()
                )
            if comms is not None:
                out[a].update(
                    link_up=comms["link_up"][0, i],
                    data_age=comms["data_age"][0, i],
                    leader_up=comms["leader_up"][0, i],
                    leader_data_age=comms["leader_data_age"][0, i],
                    graph=comms["graph"][0],
                )
        return out

    def state(self) -> np.ndarray:
        return self.core.global_state()[0]

    # -- rendering ---------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            raise ValueError(
                "render() needs a render_mode: create the env with render_mode='rgb_array' "
                "or 'human'"
            )
        if self._renderer is None:
            raise RuntimeError("call reset() before render()")
        return self._renderer.render()
