"""What every adapter shares: its arguments, and the task core they build.

Every adapter (ParallelEnv, Gymnasium env and vector env, SB3 VecEnv, TorchRL
env) is built through :func:`build_core`, from the env arguments documented on
``FormationEnv`` plus keyword overrides of the scenario's sections. Unknown
keywords raise Python's own ``unexpected keyword argument`` wording
(:func:`reject_unknown_kwargs`).

The task itself, :class:`~quadformation.task.core.FormationCore` with its reward
and termination, lives in :mod:`quadformation.task`; its names are re-exported
here, where the adapters and earlier code import them.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..codes import CRASH_REASONS as CRASH_REASONS  # re-exported: names of the codes
from ..scenario import SECTIONS, Scenario, load_scenario
from ..task.actions import DEFAULT_ACCELERATION_SCALE
from ..task.core import ACTION_MODES as ACTION_MODES
from ..task.core import FAILED_DROP_OUT as FAILED_DROP_OUT
from ..task.core import FAILED_MOTOR_OUT as FAILED_MOTOR_OUT
from ..task.core import INNER_LOOPS as INNER_LOOPS
from ..task.core import OBS_DTYPES as OBS_DTYPES
from ..task.core import FormationCore as FormationCore
from ..task.core import check_seed as check_seed
from ..task.core import is_whole_number as is_whole_number
from ..task.core import world_mode as world_mode
from ..task.reward import ERROR_CAP_LIMIT as ERROR_CAP_LIMIT
from ..task.reward import REWARD_MODES as REWARD_MODES
from ..task.reward import RewardConfig
from ..task.reward import error_caps as error_caps
from ..task.reward import is_real_number as is_real_number


def check_reset_options(options: object, allowed: Iterable[str] = ()) -> None:
    """Reject reset options this env does not know (no option is known by default).

    Used by the Gymnasium adapters. The PettingZoo views accept any options, as
    PettingZoo's API requires (its ``parallel_api_test`` and ``api_test`` reset
    with ``options={"options": 1}``), and use none."""
    if options is None:
        return
    if not isinstance(options, Mapping):
        raise TypeError(
            f"options must be a dict or None, got {type(options).__name__}: {options!r}"
        )
    allowed = sorted(allowed)
    unknown = sorted(str(k) for k in options if k not in allowed)
    if unknown:
        raise ValueError(
            f"unknown reset option(s) {unknown}: allowed options are {allowed or 'none'}"
        )


def reject_unknown_kwargs(
    owner: str, kwargs: Mapping[str, Any], env_args: Iterable[str] | None = None
) -> None:
    """Raise Python's own ``TypeError: owner() got an unexpected keyword argument 'x'``
    for a keyword that is neither one of ``env_args`` (default: those of
    :func:`build_core`) nor a scenario section.

    Clients rely on that wording (TorchRL's ``GymEnv`` retries without
    ``frameskip`` when it sees it); the rest of the message lists what is accepted."""
    names = CORE_ARGUMENTS if env_args is None else frozenset(env_args)
    unknown = [k for k in kwargs if k not in names and k not in SECTIONS]
    if unknown:
        others = f" (and {unknown[1:]!r})" if len(unknown) > 1 else ""
        raise TypeError(
            f"{owner}() got an unexpected keyword argument {unknown[0]!r}{others}; "
            f"accepted: the env arguments {sorted(names)} and the scenario sections "
            f"{sorted(SECTIONS)}"
        )


def resolve_scenario(
    scenario: str | Path | Scenario, overrides: dict[str, Any], owner: str = "build_core"
) -> Scenario:
    """Load ``scenario`` with keyword overrides of its sections; unknown keywords raise."""
    reject_unknown_kwargs(owner, overrides)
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
    reward_shape: str = "linear",
    error_scale: float = 1.0,
    absolute_observations: bool = False,
    acceleration_scale: float = DEFAULT_ACCELERATION_SCALE,
    max_cycles: int | np.ndarray | None = None,
    observation_dtype: str = "float32",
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
            formation_weight,
            centroid_weight,
            effort_weight,
            crash_penalty,
            reward_mode,
            reward_shape,
            error_scale,
        ),
        absolute_observations=absolute_observations,
        max_cycles=max_cycles,
        observation_dtype=observation_dtype,
    )


CORE_ARGUMENTS = frozenset(
    name
    for name, p in inspect.signature(build_core).parameters.items()
    if p.kind is inspect.Parameter.KEYWORD_ONLY
)
