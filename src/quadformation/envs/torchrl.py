"""A native batched TorchRL env over :class:`~quadformation.envs.core.FormationCore`.

``quadformation.make_torchrl_env(scenario, num_envs=B)`` gives an ``EnvBase`` of
batch size ``[B]`` with the n agents in one group, ``"agents"`` (TorchRL's
multi-agent layout: per-agent entries carry the agent dimension after the
batch, env-level entries do not):

* ``("agents", "observation")`` (B, n, obs_dim) float32, bounded ±1e9 as the
  PettingZoo observation Box; ``("agents", "action")`` (B, n, A) float32 in
  [-1, 1]; ``("agents", "reward")`` (B, n, 1) float32 (the core's rewards,
  team or local);
* ``done`` / ``terminated`` / ``truncated`` (B, 1) bool, and the same per agent
  under ``"agents"`` (B, n, 1): every agent of an env ends with its env;
* ``"state"`` (B, 12n + 6) float32: the core's ``global_state()`` (the
  PettingZoo ``state()``), for centralised critics;
* ``("agents", "info", key)`` (B, n), on every step and at reset:
  ``crash_code`` int64 (:class:`~quadformation.codes.CrashCode`, the env's),
  ``formation_error`` and ``centroid_error`` float32 (m, the env's, capped on a
  crash step), ``saturated`` bool (the agent's).

An env that ends stays as it is until it is reset: TorchRL's rollouts and
collectors reset the done envs by calling ``reset`` with a ``"_reset"`` mask,
which resets only those envs (their generators go on from where their episode
ended, as the vector envs' auto-reset). ``set_seed(s)`` gives env k the stream
``s + k``, as ``FormationCore.reset(seed=s)``.

The step moves whole batches: the action tensor is read as a numpy array
without a copy (CPU), the core's arrays become tensors through
``torch.from_numpy``; nothing loops over envs in Python. On another device the
outputs are moved there at the end and the actions brought to the CPU.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from numba import prange
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .._compile import PARALLEL_BATCH, serial_and_threaded
from ..codes import CRASH_REASONS
from ..sim.world import team_errors
from .core import FormationCore, build_core, reject_unknown_kwargs
from .formation import OBS_BOUND

GROUP = "agents"
DONE_KEYS = ("done", "terminated", "truncated")


class FormationTorchRLEnv(EnvBase):
    """B formation envs × n agents as one TorchRL env (see the module docstring)."""

    def __init__(self, core: FormationCore, device: Any = "cpu") -> None:
        super().__init__(device=device, batch_size=torch.Size([core.batch]))
        self.core = core
        self.n_agents = core.n_agents
        self.agent_names = list(core.scenario.agents)
        self.group_map = {GROUP: self.agent_names}
        self._on_cpu = self.device is None or self.device.type == "cpu"
        self._make_specs()
        # The last step's per-env outputs: a partial reset returns them for the
        # envs it leaves alone (only its reset rows are new).
        self._last: dict[str, np.ndarray] | None = None

    # -- specs -------------------------------------------------------------------------------
    def _make_specs(self) -> None:
        core, dev = self.core, self.device
        B, n = core.batch, self.n_agents
        d, a = core.layout.size, core.actions.dim
        bound = float(OBS_BOUND)

        def flags(*shape: int) -> Categorical:
            return Categorical(n=2, shape=shape, dtype=torch.bool, device=dev)

        def box(limit: float, *shape: int) -> Bounded:
            return Bounded(low=-limit, high=limit, shape=shape, dtype=torch.float32, device=dev)

        entries: dict[str, Any] = dict(
            crash_code=Categorical(
                n=len(CRASH_REASONS), shape=(B, n), dtype=torch.int64, device=dev
            ),
            formation_error=Unbounded(shape=(B, n), dtype=torch.float32, device=dev),
            centroid_error=Unbounded(shape=(B, n), dtype=torch.float32, device=dev),
            saturated=flags(B, n),
        )
        model = core.comms_model
        if model is not None:
            K = core.layout.max_in_degree
            entries.update(
                link_up=flags(B, n, K),
                data_age=Unbounded(shape=(B, n, K), dtype=torch.float32, device=dev),
                leader_up=flags(B, n),
                leader_data_age=Unbounded(shape=(B, n), dtype=torch.float32, device=dev),
                graph=Categorical(n=model.n_graphs, shape=(B, n), dtype=torch.int64, device=dev),
            )
        if core.scenario.failures:
            entries.update(
                alive=flags(B, n),
                failed=Categorical(n=3, shape=(B, n), dtype=torch.int64, device=dev),
            )
        info = Composite(entries, shape=(B, n), device=dev)
        self.observation_spec = Composite(
            {
                GROUP: Composite(
                    observation=Bounded(
                        low=-bound,
                        high=bound,
                        shape=(B, n, d),
                        dtype=getattr(torch, core.obs_dtype.name),
                        device=dev,
                    ),
                    info=info,
                    shape=(B, n),
                    device=dev,
                ),
                "state": box(bound, B, 12 * n + 6),
            },
            shape=(B,),
            device=dev,
        )
        self.action_spec = Composite(
            {
                GROUP: Composite(
                    action=box(1.0, B, n, a),
                    shape=(B, n),
                    device=dev,
                )
            },
            shape=(B,),
            device=dev,
        )
        self.reward_spec = Composite(
            {
                GROUP: Composite(
                    reward=Unbounded(shape=(B, n, 1), dtype=torch.float32, device=dev),
                    shape=(B, n),
                    device=dev,
                )
            },
            shape=(B,),
            device=dev,
        )
        self.done_spec = Composite(
            {
                **{key: flags(B, 1) for key in DONE_KEYS},
                GROUP: Composite(
                    {key: flags(B, n, 1) for key in DONE_KEYS}, shape=(B, n), device=dev
                ),
            },
            shape=(B,),
            device=dev,
        )

    # -- seeding -----------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        """Env k's generator gets ``seed + k`` (fresh entropy for None); the next reset
        draws from them."""
        self.core.seed(seed)

    # -- reset -------------------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        core = self.core
        B = core.batch
        rows = self._rows_to_reset(tensordict)
        if rows is None or self._last is None or core.state is None:
            obs = core.reset()
            s = core.state
            assert s is not None
            e_f, e_c = team_errors(s, core.scenario)
            last = {
                "obs": obs,
                "terminated": np.zeros(B, dtype=bool),
                "truncated": np.zeros(B, dtype=bool),
                "crash_code": np.zeros(B, dtype=np.int64),
                "formation_error": e_f,
                "centroid_error": e_c,
                "saturated": np.zeros((B, self.n_agents), dtype=bool),
            }
        else:
            # Fresh arrays: the tensors handed out after the last step share
            # memory with the old ones and must not change.
            last = {key: value.copy() for key, value in self._last.items()}
            if rows.size:
                core.reset_rows(rows)
                s = core.state
                assert s is not None
                last["obs"][rows] = core.observe(rows)
                e_f, e_c = team_errors(s, core.scenario)
                last["formation_error"][rows] = e_f[rows]
                last["centroid_error"][rows] = e_c[rows]
                for key in ("terminated", "truncated", "crash_code", "saturated"):
                    last[key][rows] = 0
        self._last = last
        return self._pack(last)

    def _rows_to_reset(self, tensordict: TensorDictBase | None) -> np.ndarray | None:
        """The envs a ``"_reset"`` mask (env-level (B, 1) or per agent (B, n, 1)) names;
        None for a full reset (no mask)."""
        if tensordict is None:
            return None
        B = self.core.batch
        masks = [tensordict.get(key, None) for key in ("_reset", (GROUP, "_reset"))]
        masks = [m for m in masks if m is not None]
        if not masks:
            return None
        hit = torch.zeros(B, dtype=torch.bool, device=masks[0].device)
        for m in masks:
            hit |= m.reshape(B, -1).any(dim=-1)
        return np.flatnonzero(hit.cpu().numpy())

    # -- step --------------------------------------------------------------------------------
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get((GROUP, "action"))
        if action.device.type != "cpu":
            action = action.cpu()
        obs, rewards, terminated, truncated, info = self.core.step(action.detach().numpy())
        last = {
            "obs": obs,
            "terminated": terminated,
            "truncated": truncated,
            "crash_code": info["crash_code"],
            "formation_error": info["formation_error"],
            "centroid_error": info["centroid_error"],
            "saturated": info["saturated"],
        }
        self._last = last
        return self._pack(last, rewards)

    # -- numpy -> tensordict -----------------------------------------------------------------
    def _fault_tensors(self) -> dict[str, torch.Tensor]:
        """The comms and failure infos of the core's current state (none without
        [comms] and [[failures]])."""
        core = self.core
        out: dict[str, torch.Tensor] = {}
        if core.scenario.failures:
            out.update({k: torch.from_numpy(v) for k, v in core.failure_info().items()})
        if core.comms is None:
            return out
        c = core.comms_info()
        n = self.n_agents
        return {
            **out,
            "link_up": torch.from_numpy(c["link_up"]),
            "data_age": torch.from_numpy(c["data_age"].astype(np.float32)),
            "leader_up": torch.from_numpy(c["leader_up"]),
            "leader_data_age": torch.from_numpy(c["leader_data_age"].astype(np.float32)),
            "graph": torch.from_numpy(np.repeat(c["graph"][:, None], n, axis=1)),
        }

    def _pack(self, last: dict[str, np.ndarray], rewards: np.ndarray | None = None) -> TensorDict:
        """The step's (or reset's) tensordict from the core's arrays, on the env's device."""
        B, n = self.core.batch, self.n_agents
        as_tensor = torch.from_numpy
        # Every per-agent copy of the env-level entries in one compiled pass (numpy's
        # repeat and casts, one array at a time, were most of the step's overhead).
        flags, per_agent, codes, errors, reward = _PER_AGENT_OUTPUTS[B >= PARALLEL_BATCH](
            last["terminated"],
            last["truncated"],
            last["crash_code"],
            last["formation_error"],
            last["centroid_error"],
            np.zeros((B, n)) if rewards is None else rewards,
            n,
        )
        flags_t, per_agent_t = as_tensor(flags), as_tensor(per_agent)
        agents = {
            "observation": as_tensor(last["obs"]),
            "done": per_agent_t[0],
            "terminated": per_agent_t[1],
            "truncated": per_agent_t[2],
            "info": _tensordict(
                {
                    "crash_code": as_tensor(codes),
                    "formation_error": as_tensor(errors[0]),
                    "centroid_error": as_tensor(errors[1]),
                    "saturated": as_tensor(np.asarray(last["saturated"], dtype=bool)),
                    **self._fault_tensors(),
                },
                batch_size=(B, n),
            ),
        }
        if rewards is not None:
            agents["reward"] = as_tensor(reward)
        out = _tensordict(
            {
                GROUP: _tensordict(agents, batch_size=(B, n)),
                "state": as_tensor(self.core.global_state()),
                "done": flags_t[0],
                "terminated": flags_t[1],
                "truncated": flags_t[2],
            },
            batch_size=(B,),
        )
        return out if self._on_cpu else out.to(self.device)


def _tensordict(source: dict[str, Any], batch_size: tuple[int, ...]) -> TensorDict:
    """A TensorDict of tensors this module built with the right shapes: without the
    per-entry shape checks of TensorDict's constructor (tensordict's own
    ``_new_unsafe``, in 0.11 and 0.15 alike), which were a tenth of the env's own
    work per step."""
    return TensorDict._new_unsafe(source, batch_size=torch.Size(batch_size))


def _per_agent_outputs(term, trunc, code, e_f, e_c, rewards, n):  # pragma: no cover
    """Fresh arrays of the env-level flags (3, B, 1) [done, terminated, truncated],
    their per-agent copies (3, B, n, 1), the crash codes (B, n), the errors
    (2, B, n) float32 and the rewards (B, n, 1) float32."""
    nb = term.shape[0]
    flags = np.empty((3, nb, 1), np.bool_)
    per_agent = np.empty((3, nb, n, 1), np.bool_)
    codes = np.empty((nb, n), np.int64)
    errors = np.empty((2, nb, n), np.float32)
    reward = np.empty((nb, n, 1), np.float32)
    for b in prange(nb):
        t, u = term[b], trunc[b]
        flags[0, b, 0], flags[1, b, 0], flags[2, b, 0] = t or u, t, u
        f, c = np.float32(e_f[b]), np.float32(e_c[b])
        for i in range(n):
            per_agent[0, b, i, 0], per_agent[1, b, i, 0], per_agent[2, b, i, 0] = t or u, t, u
            codes[b, i] = code[b]
            errors[0, b, i], errors[1, b, i] = f, c
            reward[b, i, 0] = np.float32(rewards[b, i])
    return flags, per_agent, codes, errors, reward


# Serial and threaded builds, the threaded one for batches of PARALLEL_BATCH envs or
# more (as the step kernel's).
_PER_AGENT_OUTPUTS = serial_and_threaded(_per_agent_outputs)


def make_torchrl_env(
    scenario: Any = "paper", num_envs: int = 1, device: Any = "cpu", **env_kwargs: Any
) -> FormationTorchRLEnv:
    """A native batched TorchRL env of ``num_envs`` formation envs (see the module docstring).

    Keyword arguments are those of ``formation_v0.parallel_env`` (action_mode,
    reward weights, max_cycles, scenario sections…); an unknown one raises
    Python's ``TypeError: make_torchrl_env() got an unexpected keyword argument``.
    """
    reject_unknown_kwargs("make_torchrl_env", env_kwargs)
    return FormationTorchRLEnv(build_core(scenario, num_envs, **env_kwargs), device=device)


__all__ = ["FormationTorchRLEnv", "make_torchrl_env"]
