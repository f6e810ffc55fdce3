"""The BenchMARL task family (``quadformation.benchmarl``, issue 19).

Skipped unless BenchMARL is importable (it is not in the main environment; see
docs/benchmarl.md for the venv these ran in).
"""

from __future__ import annotations

import inspect
import math
import pickle
import re
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("benchmarl")

with warnings.catch_warnings():  # torchrl's and BenchMARL's own import-time deprecation notices
    warnings.simplefilter("ignore", DeprecationWarning)
    import torch
    import yaml
    from benchmarl.algorithms import IppoConfig, MaddpgConfig, MappoConfig, MasacConfig
    from benchmarl.experiment import Callback, Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig
    from torchrl.envs.utils import check_env_specs

    import quadformation as qf
    from quadformation.benchmarl import (
        TASK_CONFIG_KEYS,
        QuadformationClass,
        QuadformationTask,
        check_task_config,
    )
    from quadformation.envs.core import build_core
    from quadformation.studies.benchmark import SUITES

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "baselines" / "benchmarl_mappo.py"
TASKS = list(QuadformationTask)
ALGORITHMS = {
    "mappo": MappoConfig,
    "ippo": IppoConfig,
    "masac": MasacConfig,
    "maddpg": MaddpgConfig,
}

pytestmark = [
    # torchrl 0.11 deprecates the collector and weight-updater classes BenchMARL 1.5 uses.
    pytest.mark.filterwarnings("ignore:SyncDataCollector has been deprecated:DeprecationWarning"),
    pytest.mark.filterwarnings("ignore:Creating .*WeightUpdater:DeprecationWarning"),
]


@pytest.fixture
def one_torch_thread() -> Any:
    """One intra-op thread for the experiments (see the smoke script's --threads), restored."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _env(task: QuadformationClass, num_envs: int = 2, seed: int | None = 0) -> Any:
    return task.get_env_fun(num_envs=num_envs, continuous_actions=True, seed=seed, device="cpu")()


# -- the family and its configs --------------------------------------------------------------
def test_import_quadformation_leaves_benchmarl_and_torch_out() -> None:
    code = (
        "import sys, quadformation\n"
        "heavy = ('benchmarl', 'torch', 'torchrl', 'tensordict')\n"
        "print(sorted(m for m in heavy if m in sys.modules))\n"
        "import quadformation.benchmarl\n"
        "print(sorted(m for m in heavy if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    before, after = out.stdout.splitlines()[-2:]
    assert before == "[]"
    assert after == "['benchmarl', 'tensordict', 'torch', 'torchrl']"


def test_one_task_per_benchmark_scenario() -> None:
    scenarios = list(dict.fromkeys(SUITES["paper"] + SUITES["stress"] + SUITES["faults"]))
    assert [task.name.lower() for task in QuadformationTask] == scenarios
    assert QuadformationTask.env_name() == "quadformation"
    for task in QuadformationTask:
        assert task.config_path().is_file(), task


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.name.lower())
def test_shipped_config_is_the_envs_defaults(task: QuadformationTask) -> None:
    """Each YAML names its scenario, its scenario's episode length and every other env
    argument at build_core's default."""
    raw = yaml.safe_load(task.config_path().read_text(encoding="utf-8"))
    assert list(raw) == list(TASK_CONFIG_KEYS)
    defaults = {
        name: p.default
        for name, p in inspect.signature(build_core).parameters.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    }
    name = task.name.lower()
    expected = {**defaults, "scenario": name, "max_cycles": qf.load_scenario(name).time.max_cycles}
    assert raw == {key: expected[key] for key in TASK_CONFIG_KEYS}
    loaded = task.get_from_yaml()
    assert isinstance(loaded, QuadformationClass)
    assert loaded.name == task.name and loaded.config == raw


def test_config_keys_are_checked(tmp_path: Path) -> None:
    config = QuadformationTask.PAPER.get_from_yaml().config
    with pytest.raises(ValueError, match=r"x\.yaml: missing keys \['crash_penalty'\]"):
        check_task_config({k: v for k, v in config.items() if k != "crash_penalty"}, "x.yaml")
    with pytest.raises(ValueError, match=r"x\.yaml: unknown keys \['max_steps'\]"):
        check_task_config({**config, "max_steps": 100}, "x.yaml")
    with pytest.raises(ValueError, match=r"x\.yaml: expected a mapping"):
        check_task_config(["scenario"], "x.yaml")
    # A scenario section overrides the scenario's, as the env's keyword arguments do.
    override = {"termination": {"bound_radius": 50.0}}
    assert (
        check_task_config({**config, **override}, "x.yaml")["termination"]
        == override["termination"]
    )
    typo = tmp_path / "typo.yaml"
    typo.write_text(yaml.safe_dump({**config, "crash_penalt": 1.0}), encoding="utf-8")
    with pytest.raises(ValueError, match=r"typo\.yaml: unknown keys \['crash_penalt'\]"):
        QuadformationTask.PAPER.get_from_yaml(typo)


def test_discrete_actions_are_refused() -> None:
    task = QuadformationTask.PAPER.get_from_yaml()
    assert task.supports_continuous_actions() and not task.supports_discrete_actions()
    with pytest.raises(ValueError, match=r"continuous_actions=False"):
        task.get_env_fun(num_envs=1, continuous_actions=False, seed=0, device="cpu")


def test_task_and_env_function_pickle() -> None:
    """BenchMARL pickles the task into every experiment folder (config.pkl)."""
    task = QuadformationTask.SENSOR_NOISE.get_from_yaml()
    assert pickle.loads(pickle.dumps(task)) == task
    fun = pickle.loads(pickle.dumps(task.get_env_fun(2, True, 0, "cpu")))
    assert fun().batch_size == torch.Size([2])


# -- the envs -------------------------------------------------------------------------------
@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.name.lower())
def test_env_specs(task: QuadformationTask) -> None:
    loaded = task.get_from_yaml()
    env = _env(loaded)
    check_env_specs(env, seed=None)
    check_env_specs(env, seed=None, break_when_any_done=False)

    scenario = qf.load_scenario(task.name.lower())
    n = scenario.n_agents
    assert loaded.group_map(env) == {"agents": [f"drone_{i}" for i in range(n)]}
    assert loaded.max_steps(env) == loaded.config["max_cycles"]
    td = env.rollout(3)

    def leaves(spec: Any) -> dict[Any, torch.Size]:
        return {key: spec[key].shape for key in spec.keys(True, True)}

    # BenchMARL's specs are per env (unbatched), one group's entries each.
    d, a = td["agents", "observation"].shape[-1], td["agents", "action"].shape[-1]
    assert leaves(loaded.observation_spec(env)) == {("agents", "observation"): (n, d)}
    assert leaves(loaded.state_spec(env)) == {"state": (12 * n + 6,)}
    assert leaves(loaded.action_spec(env)) == {("agents", "action"): (n, a)}
    # (n,) per agent, (n, K) for the per-slot comms entries: the rollout's shapes per env.
    info = {("agents", "info", k): v.shape[td.ndim :] for k, v in td["agents", "info"].items()}
    assert all(shape[0] == n for shape in info.values())
    assert leaves(loaded.info_spec(env)) == info
    assert loaded.action_mask_spec(env) is None
    assert not loaded.has_render(env)


def test_the_seed_reaches_the_env() -> None:
    """Env k of a task built with seed s starts as ``make_torchrl_env`` seeded s does
    (hexagon_ring draws its start at random)."""
    task = QuadformationTask.HEXAGON_RING.get_from_yaml()
    direct = qf.make_torchrl_env("hexagon_ring", num_envs=2)
    direct.set_seed(3)
    expected = direct.reset()["agents", "observation"]
    assert torch.equal(_env(task, seed=3).reset()["agents", "observation"], expected)
    assert not torch.equal(_env(task, seed=4).reset()["agents", "observation"], expected)


def test_log_info_is_the_crash_share_of_ended_episodes() -> None:
    """Full thrust and roll torque tilt env 0's team past the limit in a few steps; env 1
    hovers until its short episode is truncated."""
    config = {**QuadformationTask.PAPER.get_from_yaml().config, "action_mode": "thrust_torque"}
    task = QuadformationTask.PAPER.get_task(config={**config, "max_cycles": 12})
    env = _env(task)
    action = torch.zeros(2, 3, 4)
    action[0, :, :2] = 1.0

    def policy(td: Any) -> Any:
        return td.set(("agents", "action"), action.clone())

    batch = env.rollout(30, policy=policy, break_when_any_done=False)
    done = batch["next", "done"].squeeze(-1)
    code = batch["next", "agents", "info", "crash_code"][..., 0]
    assert done[0].any() and done[1].any() and (code[0] != 0).any() and (code[1] == 0).all()
    expected = float((code[done] != 0).float().mean())
    assert task.log_info(batch) == {"collection/crash_fraction": pytest.approx(expected)}
    assert task.log_info(batch[:, :2]) == {}  # no episode ended yet


# -- BenchMARL experiments --------------------------------------------------------------------
class KeepBatches(Callback):
    """Keeps every collected batch."""

    def __init__(self) -> None:
        super().__init__()
        self.batches: list[Any] = []

    def on_batch_collected(self, batch: Any) -> None:
        self.batches.append(batch.clone())


def _tiny_config(save_folder: Path) -> ExperimentConfig:
    """One iteration of 4 envs × 30 steps, tiny buffers and updates, nothing logged."""
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.max_n_frames, cfg.max_n_iters = None, 1
    for prefix in ("on_policy", "off_policy"):
        setattr(cfg, f"{prefix}_collected_frames_per_batch", 120)
        setattr(cfg, f"{prefix}_n_envs_per_worker", 4)
    cfg.on_policy_minibatch_size, cfg.on_policy_n_minibatch_iters = 60, 1
    cfg.off_policy_train_batch_size, cfg.off_policy_n_optimizer_steps = 32, 2
    cfg.off_policy_memory_size, cfg.off_policy_init_random_frames = 240, 0
    cfg.evaluation, cfg.render, cfg.loggers, cfg.create_json = False, False, [], False
    cfg.evaluation_episodes = 1
    cfg.checkpoint_at_end = False
    cfg.save_folder = str(save_folder)
    return cfg


@pytest.mark.parametrize("algorithm", list(ALGORITHMS))
def test_one_iteration_of_each_algorithm(
    algorithm: str, tmp_path: Path, one_torch_thread: None
) -> None:
    """Episodes of 10 steps in an iteration of 30: the returns BenchMARL reports are the
    rewards summed over each ended episode, and the networks were trained."""
    task = QuadformationTask.PAPER.get_from_yaml()
    task.config["max_cycles"] = 10
    keep = KeepBatches()
    experiment = Experiment(
        task=task,
        algorithm_config=ALGORITHMS[algorithm].get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=_tiny_config(tmp_path),
        callbacks=[keep],
    )
    before = [p.detach().clone() for p in experiment.losses["agents"].parameters()]
    experiment.run()
    after = list(experiment.losses["agents"].parameters())

    assert experiment.n_iters_performed == 1 and experiment.total_frames == 120
    assert any(not torch.equal(b, a) for b, a in zip(before, after, strict=True))
    (batch,) = keep.batches
    assert batch.batch_size == torch.Size([4, 30])
    for key in ("formation_error", "centroid_error"):
        assert batch["next", "agents", "info", key].isfinite().all()

    reward = batch["next", "agents", "reward"].squeeze(-1).numpy().astype(np.float64)
    done = batch["next", "done"].squeeze(-1).numpy()
    assert (done.sum(axis=1) >= 2).all()  # each env ends two episodes or more
    returns, running = [], np.zeros((reward.shape[0], reward.shape[2]))
    for t in range(reward.shape[1]):
        running = running + reward[:, t]
        returns.extend(running[done[:, t]].mean(axis=-1))
        running[done[:, t]] = 0.0
    assert math.isclose(experiment.mean_return, float(np.mean(returns)), rel_tol=1e-5)


# -- the training script ------------------------------------------------------------------------
def test_smoke_script(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--smoke", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    last = out.stdout.splitlines()[-1]
    match = re.fullmatch(r"frames/s: (\d+(?:\.\d+)?)", last)
    assert match, last
    assert float(match.group(1)) > 0
    (folder,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert folder.name.startswith("mappo_paper_mlp_")
