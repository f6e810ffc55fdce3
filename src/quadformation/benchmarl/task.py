"""BenchMARL tasks over the native batched TorchRL env (:func:`quadformation.make_torchrl_env`).

BenchMARL describes an environment by two classes: an enum of its tasks
(:class:`QuadformationTask`, one member per benchmark scenario) and a
``TaskClass`` that builds a task's TorchRL env and tells the experiment its
specs (:class:`QuadformationClass`). A task's configuration is the env's
keyword arguments, read from ``conf/<task>.yaml`` beside this module (shipped in
the wheel) and checked against :class:`TaskConfig`.

The env is built as it is for any TorchRL user: one batched ``EnvBase`` of
``num_envs`` envs × n agents, group ``"agents"``, a ``"state"`` entry for
centralised critics; BenchMARL sees it as a vectorised env (batch size
``[num_envs]``) and wraps nothing around it but its reward sum. Only continuous
actions exist (the [-1, 1] action box).
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path
from typing import Any

import numpy as np

try:
    import yaml
    from benchmarl.environments.common import Task, TaskClass
    from tensordict import TensorDictBase
    from torchrl.data import Composite
    from torchrl.envs import EnvBase
except ImportError as exc:  # pragma: no cover - depends on the install
    if exc.name not in ("benchmarl", "torch", "torchrl", "tensordict", "yaml"):
        raise
    raise ImportError(
        f"quadformation.benchmarl needs BenchMARL ({exc.name} is not importable): "
        "pip install 'quadformation[benchmarl]'"
    ) from exc

from ..envs.torchrl import FormationTorchRLEnv, make_torchrl_env
from ..scenario import SECTIONS

#: BenchMARL's name for the environment (``Task.env_name()``, the prefix of its task names).
ENV_NAME = "quadformation"
#: Where the task configs live: one ``<task>.yaml`` per member of :class:`QuadformationTask`.
CONF_DIR = Path(__file__).resolve().parent / "conf"


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """The keys of a task config: the keyword arguments of ``make_torchrl_env``.

    Every field is required in a task's YAML (as BenchMARL's own task configs
    state every value); the meaning and allowed values of each are those of
    ``formation_v0.parallel_env`` (docs/env.md). A config may also hold scenario
    sections (``termination: {...}``, ``disturbance: {...}``), which override the
    scenario's as the env's keyword arguments do.

    Attributes:
        scenario: a preset name (``quadformation scenarios`` lists them) or a path to a TOML file.
        max_cycles: episode length in control steps (null: the scenario's duration / control
            period); also BenchMARL's evaluation horizon.
        action_mode: ``"acceleration"`` or ``"thrust_torque"``.
        inner_loop: ``"finite_time"`` or ``"ideal"`` (acceleration mode).
        reward_mode: ``"team"`` or ``"local"``.
        formation_weight: w_f, per metre of formation error.
        centroid_weight: w_c, per metre of centroid error.
        effort_weight: w_u, per unit of mean squared normalised action.
        crash_penalty: subtracted on the step that crashes.
        reward_shape: ``"linear"`` (−w·e per error term) or ``"bounded"`` (w·s/(s + e)).
        error_scale: s of the ``"bounded"`` shape, m.
        absolute_observations: observe absolute positions instead of relative ones.
        acceleration_scale: m/s² of a unit action in acceleration mode.
    """

    scenario: str
    max_cycles: int | None
    action_mode: str
    inner_loop: str
    reward_mode: str
    formation_weight: float
    centroid_weight: float
    effort_weight: float
    crash_penalty: float
    reward_shape: str
    error_scale: float
    absolute_observations: bool
    acceleration_scale: float


TASK_CONFIG_KEYS = tuple(f.name for f in dataclasses.fields(TaskConfig))


def check_task_config(config: Any, source: str) -> dict[str, Any]:
    """A copy of ``config`` after checking its keys against :class:`TaskConfig`.

    ``source`` (a file name) goes into the error messages. The values are
    checked by the env when it is built, with its own messages.
    """
    if not isinstance(config, dict):
        raise ValueError(
            f"task config {source}: expected a mapping of keys to values, got {config!r}"
        )
    config = {k: v for k, v in config.items() if k != "defaults"}  # Hydra's list, not an env key
    missing = [k for k in TASK_CONFIG_KEYS if k not in config]
    if missing:
        raise ValueError(
            f"task config {source}: missing keys {missing}; a task config holds "
            f"{list(TASK_CONFIG_KEYS)} (and optional scenario sections)"
        )
    unknown = [k for k in config if k not in TASK_CONFIG_KEYS and k not in SECTIONS]
    if unknown:
        raise ValueError(
            f"task config {source}: unknown keys {unknown}; allowed: {list(TASK_CONFIG_KEYS)} "
            f"and the scenario sections {sorted(SECTIONS)}"
        )
    return config


def _base_env(env: EnvBase) -> FormationTorchRLEnv:
    """The formation env under BenchMARL's transforms (``TransformedEnv.base_env`` chains)."""
    inner: Any = env
    while not isinstance(inner, FormationTorchRLEnv):
        if not hasattr(inner, "base_env"):
            raise TypeError(f"env={env!r} is not built on quadformation's TorchRL env")
        inner = inner.base_env
    return inner


def _build_env(config: dict[str, Any], num_envs: int, seed: int | None, device: Any) -> EnvBase:
    """The task's batched env, seeded (env k of the batch draws from ``seed + k``)."""
    env = make_torchrl_env(num_envs=num_envs, device=device, **config)
    if seed is not None:
        env.set_seed(seed)
    return env


class QuadformationClass(TaskClass):
    """A quadformation task as BenchMARL builds it: ``name`` (the enum member's) and ``config``
    (the env's keyword arguments, see :class:`TaskConfig`)."""

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> functools.partial[EnvBase]:
        """A picklable zero-argument function building ``num_envs`` envs as one batch."""
        if not continuous_actions:
            raise ValueError(
                f"continuous_actions={continuous_actions!r}: quadformation's actions are "
                "continuous only (a [-1, 1] box); use an algorithm with continuous actions"
            )
        return functools.partial(_build_env, dict(self.config), num_envs, seed, device)

    def supports_continuous_actions(self) -> bool:
        """Yes: the action is a box in [-1, 1] (docs/env.md, Actions)."""
        return True

    def supports_discrete_actions(self) -> bool:
        """No: there is no discrete action mode."""
        return False

    def has_render(self, env: EnvBase) -> bool:
        """No: the TorchRL env has no ``render()`` (``quadformation.studies.render`` draws logged
        rollouts instead)."""
        return False

    def max_steps(self, env: EnvBase) -> int:
        """The evaluation horizon: the env's longest episode (``max_cycles``), in steps."""
        return int(np.max(_base_env(env).core.max_cycles))

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        """One group, ``"agents"``: ``drone_0 … drone_{n-1}``."""
        return {group: list(names) for group, names in _base_env(env).group_map.items()}

    def observation_spec(self, env: EnvBase) -> Composite:
        """``("agents", "observation")`` (n, obs_dim) only: the infos and the state have
        specs of their own."""
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        for group in self.group_map(env):
            del spec[(group, "info")]
        return spec

    def info_spec(self, env: EnvBase) -> Composite | None:
        """``("agents", "info")``: crash code, formation and centroid errors, saturation (n,)."""
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        for group in self.group_map(env):
            del spec[(group, "observation")]
        return spec

    def state_spec(self, env: EnvBase) -> Composite | None:
        """``"state"`` (12n + 6,): every agent's [p, v, Φ, Φ̇] and the reference, for the
        centralised critics of MAPPO, MASAC, MADDPG."""
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        """``("agents", "action")`` (n, A) in [-1, 1]."""
        return env.full_action_spec_unbatched.clone()

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        """None: every action of the box is allowed."""
        return None

    @staticmethod
    def env_name() -> str:
        """``"quadformation"``: the prefix of the task names in BenchMARL's logs and folders."""
        return ENV_NAME

    @staticmethod
    def log_info(batch: TensorDictBase) -> dict[str, float]:
        """The share of the batch's ended episodes that ended in a crash (terminated rather
        than truncated); nothing when no episode ended."""
        done = batch.get(("next", "done"))
        ended = int(done.sum())
        if ended == 0:
            return {}
        crashed = int(batch.get(("next", "terminated")).sum())
        return {"collection/crash_fraction": crashed / ended}


class QuadformationTask(Task):
    """The quadformation tasks: one per scenario of ``quadformation.studies.benchmark.SUITES``
    (``paper``, ``stress`` and ``faults``), configured by ``conf/<task>.yaml``."""

    PAPER = None
    SATURATION = None
    SENSOR_NOISE = None
    PAPER_GUSTS = None
    MASS_ERROR = None
    HEXAGON_RING = None
    FAULTS_LOSS = None
    FAULTS_HEAVY_LOSS = None
    FAULTS_DELAY = None
    FAULTS_JITTER = None
    FAULTS_SWITCHING = None
    FAULTS_SCHEDULE = None
    FAULTS_MOTOR_OUT = None
    FAULTS_DROP_OUT = None
    FAULTS_LOST_LEADER = None

    @staticmethod
    def associated_class() -> type[QuadformationClass]:
        """The class that builds the tasks' envs."""
        return QuadformationClass

    def config_path(self) -> Path:
        """The task's shipped YAML config, ``conf/<task>.yaml`` beside this module."""
        return CONF_DIR / f"{self.name.lower()}.yaml"

    def get_from_yaml(self, path: str | Path | None = None) -> QuadformationClass:
        """The task with its config read from ``path`` (default: :meth:`config_path`).

        BenchMARL's own loader looks in its package's ``conf/task``; a task family
        shipped elsewhere reads its own files, checked against :class:`TaskConfig`.
        """
        file = Path(path) if path is not None else self.config_path()
        with open(file, encoding="utf-8") as f:
            loaded = yaml.safe_load(f)
        config = check_task_config({} if loaded is None else loaded, str(file))
        return self.get_task(config=config)
