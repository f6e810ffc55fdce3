"""quadformation: multi-agent quadrotor formation flight for reinforcement learning.

Importing the package registers ``quadformation/Formation-v0`` with PettingZoo
(parallel and AEC) and Gymnasium (single-agent joint view and vector env).
"""

from __future__ import annotations

from importlib import metadata as _metadata
from typing import Any

from . import _moved
from .codes import CRASH_REASONS, CrashCode
from .control.gains import Gains
from .policies import ExpertPolicy, make_policy
from .registration import FORMATION_V0, register_envs
from .scenario import Scenario, list_scenarios, load_scenario
from .studies.rollout import Rollout, simulate

_moved.install()  # the 0.1 module paths (quadformation.world, ...) stay importable

try:  # the one release number is pyproject.toml's, read from the installed metadata
    __version__ = _metadata.version("quadformation")
except _metadata.PackageNotFoundError:  # pragma: no cover - source tree without an install
    __version__ = "0+unknown"


def make_vec_core(scenario: Any = "paper", num_envs: int = 1, **env_kwargs: Any) -> Any:
    """The batched array core (``task.core.FormationCore``) with the env's arguments."""
    from .envs.core import build_core

    return build_core(scenario, num_envs, **env_kwargs)


def make_sb3_vec_env(scenario: Any = "paper", num_envs: int = 1, **env_kwargs: Any) -> Any:
    """A stable-baselines3 VecEnv of ``num_envs`` envs, every agent one row.

    Needs the ``rl`` extra (stable-baselines3). Keyword arguments are those of
    ``formation_v0.parallel_env`` (action_mode, reward weights, scenario sections…).
    """
    try:
        from .envs.sb3 import FormationSB3VecEnv
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "make_sb3_vec_env needs stable-baselines3: pip install 'quadformation[rl]'"
        ) from exc
    return FormationSB3VecEnv(make_vec_core(scenario, num_envs, **env_kwargs))


def make_torchrl_env(
    scenario: Any = "paper", num_envs: int = 1, device: Any = "cpu", **env_kwargs: Any
) -> Any:
    """A native batched TorchRL env (``EnvBase``, batch size ``[num_envs]``, group "agents").

    Needs torchrl (``pip install torchrl``). Keyword arguments are those of
    ``formation_v0.parallel_env``; see ``docs/torchrl.md`` for the keys and shapes.
    """
    try:
        from .envs.torchrl import make_torchrl_env as _make
    except ImportError as exc:
        if exc.name not in ("torch", "torchrl", "tensordict"):
            raise
        raise ImportError(
            f"make_torchrl_env needs torchrl ({exc.name} is not importable): pip install torchrl"
        ) from exc
    return _make(scenario, num_envs, device, **env_kwargs)


register_envs()


def __getattr__(name: str) -> Any:
    if name in _moved.MOVED:  # ``quadformation.world`` and the other 0.1 module paths
        return _moved.attribute(name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "CRASH_REASONS",
    "FORMATION_V0",
    "CrashCode",
    "ExpertPolicy",
    "Gains",
    "Rollout",
    "Scenario",
    "list_scenarios",
    "load_scenario",
    "make_policy",
    "make_sb3_vec_env",
    "make_torchrl_env",
    "make_vec_core",
    "simulate",
]
