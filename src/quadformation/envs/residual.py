"""Residual RL on top of an analytic policy: action = clip(base + scale · π(o), −1, 1).

Also the action repeat both wrappers share: :class:`HoldVecEnv` holds each
learner action for ``hold`` control periods (the learned-only baseline trains
through it; ``hold`` below says what one learner step is).

:class:`ResidualVecEnv` wraps an agents-as-envs SB3 VecEnv: the learner's action
is a residual in [-1, 1]^A; the wrapper computes the base policy's action (the
paper's expert by default, or any name of ``policies.POLICIES``) from the same
observation, adds ``scale`` times the residual, and clips the sum to the action
box (``policies.combine_residual``, the one deliberate clipping in the project).
The base policy's observer state is reset for the rows of an env that
auto-resets.

``hold`` (default 1) holds each residual for ``hold`` control periods while the
base policy keeps running at every period: one learner step is ``hold`` env
steps, its reward the sum of theirs. A residual held for 100 ms moves the team
measurably, where a 10 ms one is lost in the return's variance (see
docs/benchmark.md). If a row's episode ends inside the hold, the learner sees
``done`` with that episode's terminal observation, info and summed reward; the
remaining periods of the hold are already the new episode (their reward is
not counted), so the next observation is that of the new episode.

``gate_radius`` (m, default None: no gate) fades the residual out near the
formation: it is multiplied by ``policies.error_gate`` of the current
observation, ``min(1, (e/gate_radius)²)`` with e the agent's observed position
error, at every env step (inside a hold too). In steady state the expert then
flies alone, and the residual cannot feed the sensors' noise back into the team.

``followers_only`` (default False) multiplies it also by
``policies.follower_mask``: the residual then acts only on agents without a
leader link (b_i = 0, read from each agent's own observation), and the
leader-linked agents, through which alone the team follows the reference,
fly the expert.

``penalty`` (default 0) subtracts ``penalty · ‖π(o)‖²`` from each env step's
reward: a training-time regulariser that keeps the residual at zero wherever it
does not pay for itself (the steady state, where the expert is already accurate).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from ..policies import combine_residual, make_policy
from ..policies.analytic import _core, check_gate_radius, residual_gate
from ..task.actions import as_real_array


def _check_hold(hold: Any, what: str) -> int:
    """``hold`` as an int >= 1, or a ValueError naming ``what``."""
    if isinstance(hold, bool) or not isinstance(hold, int | np.integer) or hold < 1:
        raise ValueError(f"{what}={hold!r}: must be an int >= 1 (control periods)")
    return int(hold)


def _finite_float32(actions: Any, what: str, shape: tuple[int, ...]) -> np.ndarray:
    """``actions`` as float32 of ``shape``; non-finite entries or another shape raise."""
    with np.errstate(over="ignore"):  # float64 beyond float32's range: inf, named below
        a = as_real_array(actions, what).astype(np.float32)
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(v) for v in np.argwhere(bad)[0])
        raise ValueError(
            f"{what}{list(idx)} = {np.asarray(actions)[idx].item()!r}: "
            f"{what} must be finite (and within float32's range)"
        )
    if a.shape != shape:
        raise ValueError(f"{what} have shape {a.shape}; expected {shape}")
    return a


class HoldVecEnv(VecEnvWrapper):
    """Each learner action held for ``hold`` control periods (an action repeat).

    One learner step is ``hold`` env steps and its reward the sum of theirs; an
    episode that ends inside the hold ends the learner step as the module
    docstring says. Subclasses change what one env step sends (``_env_step``).
    """

    # How the error messages name the learner's actions and the hold.
    _what, _hold_name = "actions", "hold"

    def __init__(self, venv: Any, hold: int = 1) -> None:
        self.hold = _check_hold(hold, self._hold_name)
        self._held: np.ndarray | None = None
        super().__init__(venv)
        self._obs: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        if self._obs is None:
            raise RuntimeError("step() called before reset(): reset() has not been called yet")
        shape = self._obs.shape[:1] + self.action_space.shape
        self._held = _finite_float32(actions, self._what, shape)

    def _env_step(self, action: np.ndarray) -> tuple[Any, ...]:
        self.venv.step_async(action)
        obs, rew, dones, infos = self.venv.step_wait()
        self._obs = obs
        return obs, rew, dones, infos

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        if self._held is None:
            raise RuntimeError("step_wait() called before step_async()")
        held, self._held = self._held, None
        obs, rew, dones, infos = self._env_step(held)
        total = rew.astype(np.float64)
        ended = dones.copy()
        for _ in range(self.hold - 1):
            obs, rew, dones, step_infos = self._env_step(held)
            live = ~ended
            total[live] += rew[live]
            for r in np.flatnonzero(live):  # an ended row keeps its terminal info
                infos[r] = step_infos[r]
            ended |= dones
        return obs, total.astype(np.float32), ended, infos


class ResidualVecEnv(HoldVecEnv):
    """Residual-action wrapper over :class:`~quadformation.envs.sb3.FormationSB3VecEnv`."""

    _what, _hold_name = "residual actions", "residual hold"

    def __init__(
        self,
        venv: Any,
        scale: float = 0.2,
        base: str = "expert",
        penalty: float = 0.0,
        hold: int = 1,
        gate_radius: float | None = None,
        followers_only: bool = False,
    ) -> None:
        self.gate_radius = check_gate_radius(gate_radius, "residual gate_radius")
        if not isinstance(followers_only, bool):
            raise ValueError(f"residual followers_only={followers_only!r}: expected True or False")
        self.followers_only = followers_only
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"residual scale={scale!r}: must be finite and > 0")
        if not (np.isfinite(penalty) and penalty >= 0):
            raise ValueError(f"residual penalty={penalty!r}: must be finite and >= 0")
        self.penalty = float(penalty)
        super().__init__(venv, hold)
        self.scale = float(scale)
        self.base = base
        self.expert = make_policy(base, venv)

    def reset(self) -> np.ndarray:
        obs = super().reset()
        self.expert.reset()
        return obs

    def expert_action(self) -> np.ndarray:
        if self._obs is None:
            raise RuntimeError("call reset() first")
        return self.expert.act(self._obs)

    def _env_step(self, residual: np.ndarray) -> tuple[Any, ...]:
        assert self._obs is not None
        layout = _core(self.venv).layout
        gate = residual_gate(self._obs, layout, self.gate_radius, self.followers_only)
        action = combine_residual(self.expert_action(), residual, self.scale, gate)
        obs, rew, dones, infos = super()._env_step(action)
        if self.penalty:
            rew = rew - self.penalty * np.einsum("ra,ra->r", residual, residual)
        if dones.any():
            self.expert.reset(np.flatnonzero(dones))
        return obs, rew, dones, infos
