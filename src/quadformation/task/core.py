"""The batched formation task: B envs × n agents over the world, arrays in and out.

:class:`FormationCore` owns a :class:`~quadformation.sim.world.WorldState` of ``B``
envs, the generators, the observation builder, the action scaling and the
receivers' state (``[comms]``), and implements reset/step over arrays
(B, n, ...): the world's step, then the task's terms (errors and crash checks,
:mod:`~quadformation.task.termination`; rewards, :mod:`~quadformation.task.reward`).
It knows no RL library: the adapters (``envs``) translate it to PettingZoo,
Gymnasium, SB3 and TorchRL, and ``simulate`` runs on it directly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .._compile import PARALLEL_BATCH, serial_and_threaded
from .._types import Float32Array, FloatArray
from ..scenario import Scenario
from ..sim import world
from ..sim.comms import CommsModel, CommsState
from .actions import DEFAULT_ACCELERATION_SCALE, ActionScale, as_real_array, check_actions
from .observation import Observer, ObsLayout
from .reward import RewardConfig, capped, error_caps, local_errors, reward
from .termination import (
    FAILED_DROP_OUT,
    FAILED_MOTOR_OUT,
    apply_failures,
    assess_with_failures,
    collisions,
)

INNER_LOOPS = ("finite_time", "ideal")
ACTION_MODES = ("acceleration", "thrust_torque")
#: The observation dtypes the adapters offer (``observation_dtype``).
OBS_DTYPES = ("float32", "float64")


def is_whole_number(value: object) -> bool:
    """A Python or numpy int, not a bool."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def check_seed(seed: object) -> int | None:
    """A reset seed: None, or a non-negative int (numpy ints accepted), returned as int."""
    if seed is None:
        return None
    message = f"seed must be a non-negative int or None, got {seed!r} ({type(seed).__name__})"
    if not is_whole_number(seed):
        raise TypeError(message)
    if seed < 0:  # type: ignore[operator]
        raise ValueError(message)
    return int(seed)  # type: ignore[call-overload]


def _check_max_cycles(value: object, batch: int) -> int | np.ndarray:
    """An episode length in steps: one whole number >= 1, or one per env (B,)."""
    if is_whole_number(value):
        if value < 1:  # type: ignore[operator]
            raise ValueError(f"max_cycles={value!r}: expected a whole number >= 1")
        return int(value)  # type: ignore[call-overload]
    if value is None or isinstance(value, str | bytes | bool | float | np.generic):
        raise ValueError(
            f"max_cycles={value!r}: expected a whole number >= 1 or {batch} of them (one per env)"
        )
    arr = np.asarray(value)
    if arr.shape != (batch,) or arr.dtype.kind not in "iu" or np.any(arr < 1):
        raise ValueError(
            f"max_cycles={value!r}: expected a whole number >= 1 or {batch} of them (one per env)"
        )
    return arr.astype(np.int64)


def world_mode(action_mode: str, inner_loop: str) -> str:
    """The world's command mode for an env's action mode and inner loop."""
    if not isinstance(action_mode, str) or action_mode not in ACTION_MODES:
        raise ValueError(f"action_mode={action_mode!r} is not one of {ACTION_MODES}")
    if not isinstance(inner_loop, str) or inner_loop not in INNER_LOOPS:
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
        observation_dtype: str = "float32",
    ) -> None:
        if not is_whole_number(batch) or batch < 1:
            raise ValueError(f"num_envs={batch!r}: expected a whole number >= 1")
        if not isinstance(absolute_observations, bool | np.bool_):
            raise ValueError(
                f"absolute_observations={absolute_observations!r}: expected True or False"
            )
        if not isinstance(observation_dtype, str) or observation_dtype not in OBS_DTYPES:
            raise ValueError(
                f"observation_dtype={observation_dtype!r}: expected one of {list(OBS_DTYPES)}"
            )
        #: Observations' dtype: float32 (learners), or float64 (control studies: the
        #: observers integrate the values as computed).
        self.obs_dtype = np.dtype(observation_dtype)
        batch = int(batch)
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
        # Communication faults: None when [comms] is all off (observations from the
        # live state); the receivers' state is built at reset.
        self.comms_model = CommsModel(scenario) if scenario.comms.active else None
        self.comms: CommsState | None = None
        self.layout = ObsLayout(
            self.comms_model.max_in_degree
            if self.comms_model is not None
            else scenario.topology.max_in_degree,
            self.actions.dim,
            bool(absolute_observations),
            comms=self.comms_model is not None,
        )
        self.observer = Observer(scenario, self.layout, self.comms_model, self.obs_dtype)
        self._gains = scenario.gains.attitude_array()
        self._limits = world.limits_array(scenario)
        self._has_gusts = bool(
            scenario.position_disturbance.gusts or scenario.attitude_disturbance.gusts
        )
        self._edges = scenario.topology.edges()
        self.error_caps = error_caps(scenario, self._edges)
        # The ideal inner loop does not fly the attitude: a tilt there means nothing.
        self._check_tilt = inner_loop != "ideal"
        # [[failures]]: who is still in the team and who has failed (FAILED_* codes).
        self.alive = np.ones((batch, self.n_agents), dtype=bool)
        self.failed = np.zeros((batch, self.n_agents), dtype=np.int64)
        self.rngs = world.generators(None, batch)
        self.state: world.WorldState | None = None
        self.prev_action = np.zeros((batch, self.n_agents, self.actions.dim), dtype=np.float32)
        # The last step's times and χ_d, χ̇_d, χ̈_d there (global_state reuses them).
        self._reference_at: tuple[np.ndarray, tuple] | None = None

    # -- reset -------------------------------------------------------------------------------
    def seed(self, seed: int | None) -> None:
        """Re-seed: env k's generator gets ``seed + k`` (fresh entropy for None)."""
        self.rngs = world.generators(check_seed(seed), self.batch)

    def reset(self, seed: int | None = None) -> Float32Array:
        """Reset every env; a given seed re-seeds the generators first."""
        seed = check_seed(seed)
        if seed is not None:
            self.seed(seed)
        self.state = world.reset(self.scenario, self.rngs)
        self.prev_action[:] = 0.0
        self.alive[:] = True
        self.failed[:] = 0
        if self.comms_model is not None:
            self.comms = CommsState(self.comms_model, self.batch)
            self._reset_comms(np.arange(self.batch))
        return self.observe()

    def reset_rows(self, rows: np.ndarray) -> None:
        """Reset the envs ``rows`` in place (auto-reset of vector envs)."""
        world.reset_rows(self._require(), self.scenario, rows, self.rngs)
        self.prev_action[rows] = 0.0
        self.alive[rows] = True
        self.failed[rows] = 0
        if self.comms is not None:
            self._reset_comms(np.asarray(rows))

    def _reset_comms(self, rows: np.ndarray) -> None:
        s = self._require()
        assert self.comms is not None
        t = s.t[rows]
        pd, vd, _ = self.scenario.reference(t)
        leader = np.concatenate([pd, vd], axis=1)
        self.comms.reset_rows(rows, s.x[rows], leader, t, [self.rngs[r] for r in rows])

    def observe(
        self, rows: np.ndarray | None = None, reference: tuple | None = None
    ) -> Float32Array:
        """Observations (B, n, obs_dim) float32, or (len(rows), n, obs_dim) for ``rows``.

        ``reference``: χ_d, χ̇_d, χ̈_d at the envs' times, if already evaluated.
        """
        s = self._require()
        received = ages = None
        if self.comms is not None:
            received = self.comms.received()
            _, age, _, lead_age = self.comms.slot_view()
            ages = (age, lead_age)
        if rows is None:
            alive = self.alive if self.scenario.failures else None
            obs = self.observer(
                s.x, s.t, s.u_real, self.prev_action, self.rngs, reference, received, ages, alive
            )
        else:
            rngs = [self.rngs[r] for r in rows]
            if received is not None and ages is not None:
                received, ages = received.rows(rows), (ages[0][rows], ages[1][rows])
            obs = self.observer(
                s.x[rows],
                s.t[rows],
                s.u_real[rows],
                self.prev_action[rows],
                rngs,
                None,
                received,
                ages,
                self.alive[rows] if self.scenario.failures else None,
            )
        return obs  # finite: the observer gives 0 for a diverged plant's entries

    def _require(self) -> world.WorldState:
        if self.state is None:
            raise RuntimeError("reset() has not been called: call reset() first")
        return self.state

    def disturbances(self) -> tuple[FloatArray, FloatArray]:
        """True lumped position and attitude disturbances (B, n, 3) each, for infos.

        Copies; a diverged plant's non-finite entries are reported as 0, as in
        the observations."""
        s = self._require()
        return _finite_copy(s.lumped_position), _finite_copy(s.lumped_attitude)

    def check_actions_array(self, actions: object, where: str = "actions") -> np.ndarray:
        """Validate normalised actions (B, n, A) in their own indices; the array."""
        a = as_real_array(actions, where)
        expected = (self.batch, self.n_agents, self.actions.dim)
        if a.shape != expected:
            raise ValueError(f"{where} have shape {a.shape}; expected {expected}")
        check_actions(a, where)
        return a

    # -- step --------------------------------------------------------------------------------
    def step(
        self, actions: np.ndarray, *, checked: bool = False
    ) -> tuple[Float32Array, FloatArray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Apply normalised actions (B, n, A); returns obs, rewards (B, n), terminated (B,),
        truncated (B,) and info arrays.

        Infos: ``formation_error`` and ``centroid_error`` (B,) as the reward uses
        them (capped on a crash step, always finite), ``crash_code`` (B,) int64
        (:class:`~quadformation.codes.CrashCode`), ``saturated`` (B, n), and the
        uncapped ``formation_error_measured`` / ``centroid_error_measured`` (NaN
        after a non-finite crash) for analysis. ``checked=True``: the caller has
        validated ``actions`` (adapters, to name entries in their own terms).
        Nothing changes when the actions are rejected."""
        s = self._require()
        a = np.asarray(actions) if checked else self.check_actions_array(actions)
        command = self.actions.to_physical(a)
        failures = bool(self.scenario.failures)
        if failures:
            apply_failures(self.scenario, s, self.failed, self.alive)
            gone = ~self.alive
            frozen = s.x[gone]  # a departed drone stays where it left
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
        self._reference_at = (s.t.copy(), reference)
        if self.comms is not None:
            leader = np.concatenate([reference[0], reference[1]], axis=1)
            alive = self.alive if failures else None
            self.comms.advance(s.steps, s.x, leader, s.t, self.rngs, alive)
        if failures:
            s.x[gone] = frozen
            e_f, e_c, code = assess_with_failures(
                s, self.scenario, reference[0], self._edges, self.alive, self.failed,
                check_tilt=self._check_tilt,
            )  # fmt: skip
        else:
            e_f, e_c, code = world.assess(
                s, self.scenario, reference[0], self._edges, check_tilt=self._check_tilt
            )
        if self.scenario.termination.collision_radius is not None:
            code = np.where(code == 0, self._collisions(), code)
        terminated = code > 0
        truncated = (s.steps >= self.max_cycles) & ~terminated
        if failures:  # no drone left: the episode cannot go on
            truncated |= ~self.alive.any(axis=1) & ~terminated
        cap_f, cap_c = self.error_caps
        r_f, r_c = capped(e_f, cap_f, terminated), capped(e_c, cap_c, terminated)
        rewards = self.reward(r_f, r_c, a, terminated)
        if failures:
            rewards = np.where(self.alive, rewards, 0.0)  # a departed drone earns nothing
        info = {
            "formation_error": r_f,
            "centroid_error": r_c,
            "crash_code": code,
            "saturated": s.saturated.copy(),
            "formation_error_measured": e_f,
            "centroid_error_measured": e_c,
        }
        if self.comms is not None:
            info.update(self.comms_info())
        if failures:
            info.update(self.failure_info())
        return self.observe(reference=reference), rewards, terminated, truncated, info

    # -- infos -------------------------------------------------------------------------------
    def failure_info(self) -> dict[str, np.ndarray]:
        """With ``[[failures]]``: ``alive`` (B, n) bool (still in the team) and
        ``failed`` (B, n) int64 (0 none, 1 motor_out, 2 drop_out)."""
        return {"alive": self.alive.copy(), "failed": self.failed.copy()}

    def comms_info(self) -> dict[str, np.ndarray]:
        """With comms faults: ``link_up`` (B, n, K) bool (slot k delivered in the last
        period), ``data_age`` (B, n, K) s, ``leader_up`` (B, n), ``leader_data_age``
        (B, n) s, ``graph`` (B,) int64 (the graph in force); padded slots read False, 0."""
        assert self.comms is not None
        up, age, lead_up, lead_age = self.comms.slot_view()
        return {
            "link_up": up,
            "data_age": age,
            "leader_up": lead_up,
            "leader_data_age": lead_age,
            "graph": self.comms.graph.copy(),
        }

    def local_errors(self) -> tuple[FloatArray, FloatArray]:
        """Per-agent in-edge formation error e_i and leader error b_i‖e_L,i‖, (B, n) each
        (:func:`~quadformation.task.reward.local_errors`)."""
        s = self._require()
        return local_errors(self.scenario, s.x, s.t, self.alive if self.scenario.failures else None)

    def reward(
        self, e_f: FloatArray, e_c: FloatArray, actions: np.ndarray, terminated: np.ndarray
    ) -> FloatArray:
        """Rewards (B, n) (:func:`~quadformation.task.reward.reward`)."""
        local = self.local_errors() if self.reward_config.mode == "local" else None
        return reward(self.reward_config, e_f, e_c, actions, terminated, self.error_caps, local)

    def crash_code(self) -> np.ndarray:
        """The :class:`~quadformation.codes.CrashCode` per env (B,) int64 (0: no crash)."""
        s = self._require()
        _, _, reason = world.assess(
            s, self.scenario, edges=self._edges, check_tilt=self._check_tilt
        )
        if self.scenario.termination.collision_radius is not None:
            reason = np.where(reason == 0, self._collisions(), reason)
        return reason

    def _collisions(self) -> np.ndarray:
        s = self._require()
        return collisions(self.scenario, s.x, self.alive if self.scenario.failures else None)

    def global_state(self) -> Float32Array:
        """(B, 12n + 6) float32: every agent's [p, v, Φ, Φ̇], then χ_d and χ̇_d; an entry
        that is not finite in float32 (a diverged plant) is 0."""
        s = self._require()
        cached = self._reference_at
        if cached is not None and np.array_equal(cached[0], s.t):
            pd, vd = cached[1][0], cached[1][1]  # the step's own evaluation
        else:
            pd, vd, _ = self.scenario.reference(s.t)
        out = np.empty((self.batch, s.x.shape[1] * s.x.shape[2] + 6), np.float32)
        _GLOBAL_STATE[self.batch >= PARALLEL_BATCH](s.x, pd, vd, out)
        return out


def _global_state(x, pd, vd, out):  # pragma: no cover - compiled
    """``out[b]`` = env b's agents' states, then pd[b], vd[b], each cast to float32 and
    0 where the float32 value is not finite (NaN, inf, or past float32's range)."""
    nb = x.shape[0]
    flat = x.reshape(nb, -1)  # a view: x is C-contiguous
    cols = flat.shape[1]
    inf = np.float32(np.inf)
    for b in prange(nb):
        for j in range(cols):  # one flat loop, so that LLVM packs it
            f = np.float32(flat[b, j])
            out[b, j] = f if abs(f) < inf else np.float32(0.0)  # NaN compares False
        for k in range(3):
            f, g = np.float32(pd[b, k]), np.float32(vd[b, k])
            out[b, cols + k] = f if abs(f) < inf else np.float32(0.0)
            out[b, cols + 3 + k] = g if abs(g) < inf else np.float32(0.0)


# Serial and threaded builds, the threaded one for batches of PARALLEL_BATCH envs or
# more (as the step kernel's).
_GLOBAL_STATE = serial_and_threaded(_global_state)


def _finite_copy(a: FloatArray) -> FloatArray:
    """A copy of a float64 array with its non-finite entries set to 0."""
    out = np.array(a, dtype=np.float64, order="C")
    _zero_non_finite(out.reshape(-1))
    return out


@njit(cache=True)
def _zero_non_finite(flat: FloatArray) -> None:  # pragma: no cover - compiled
    """In place; one compiled pass (numpy's isfinite/any/where cost ~1.5 µs an array,
    for every ParallelEnv step's infos)."""
    for i in range(flat.shape[0]):
        if not math.isfinite(flat[i]):
            flat[i] = 0.0


__all__ = [
    "ACTION_MODES",
    "FAILED_DROP_OUT",
    "FAILED_MOTOR_OUT",
    "INNER_LOOPS",
    "OBS_DTYPES",
    "FormationCore",
    "check_seed",
    "is_whole_number",
    "world_mode",
]
