"""baselines/rllib_ppo.py: the RLlib multi-agent PPO smoke run, its checkpoint, its CLI checks.

Needs ray[rllib] (the ``rllib`` extra, in a venv of its own): skipped without it.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

pytest.importorskip("ray.rllib")

from quadformation import formation_v0

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "baselines" / "rllib_ppo.py"
FRAMES = re.compile(r"frames/s: (\d+(?:\.\d+)?)")
ITERATION = re.compile(r"iteration 1: (\d+) env steps, (\d+) agent steps in ")


def _script() -> ModuleType:
    """The script as a module (its top level imports numpy only; Ray waits for main)."""
    spec = importlib.util.spec_from_file_location("rllib_ppo_under_test", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> tuple[subprocess.CompletedProcess, Path]:
    """One ``--smoke`` run of the script in a subprocess: (the finished process, --out)."""
    out = tmp_path_factory.mktemp("rllib") / "checkpoint"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--smoke", "--seed", "0", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,  # a hang guard only: a cold run takes well under a minute
    )
    return proc, out


def test_smoke_run_exits_0_and_ends_on_frames_per_second(smoke) -> None:
    proc, _ = smoke
    assert proc.returncode == 0, proc.stderr[-4000:]
    last = proc.stdout.rstrip("\n").splitlines()[-1]
    match = FRAMES.fullmatch(last)
    assert match is not None, proc.stdout
    assert float(match.group(1)) > 0


def test_frames_are_agent_steps_one_per_agent_per_env_step(smoke) -> None:
    proc, _ = smoke
    match = ITERATION.search(proc.stdout)
    assert match is not None, proc.stdout
    env_steps, agent_steps = int(match.group(1)), int(match.group(2))
    n_agents = len(formation_v0.parallel_env(scenario="paper").possible_agents)
    assert env_steps > 0 and agent_steps == n_agents * env_steps


def test_checkpoint_holds_one_policy_that_acts_for_every_agent(smoke) -> None:
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    proc, out = smoke
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert (out / "rllib_checkpoint.json").is_file()
    modules = out / "learner_group" / "learner" / "rl_module"
    assert sorted(p.name for p in modules.iterdir() if p.is_dir()) == ["shared"]

    module = RLModule.from_checkpoint(modules / "shared")
    env = formation_v0.parallel_env(scenario="paper")
    obs, _ = env.reset(seed=0)
    agent = env.agents[0]
    assert module.observation_space.shape == env.observation_space(agent).shape
    assert module.action_space == env.action_space(agent)
    batch = {Columns.OBS: torch.from_numpy(np.stack([obs[a] for a in env.agents]))}
    with torch.no_grad():
        dist_inputs = module.forward_inference(batch)[Columns.ACTION_DIST_INPUTS]
    action_dim = env.action_space(agent).shape[0]
    assert dist_inputs.shape == (len(env.agents), 2 * action_dim)  # Gaussian mean, log std
    assert torch.isfinite(dist_inputs).all()


def test_docs_example_trains_one_iteration() -> None:
    page = (ROOT / "docs" / "rllib.md").read_text(encoding="utf-8")
    code = re.findall(r"```python\n(.*?)```", page, re.S)[0]
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    episode_return = float(proc.stdout.split()[-1])
    # Every reward is minus non-negative errors (and penalties): a mean return is below 0.
    assert np.isfinite(episode_return) and episode_return < 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--num-env-runners", "0"], "--num-env-runners=0; allowed: an int >= 1"),
        (["--iterations", "0"], "--iterations=0; allowed: an int >= 1"),
        (["--smoke", "--train-batch-size", "-5"], "--train-batch-size=-5; allowed: an int >= 1"),
        (["--max-cycles", "0"], "--max-cycles=0; allowed: an int >= 1 (or unset)"),
        (["--lr", "nan"], "--lr=nan; allowed: a finite number > 0"),
    ],
)
def test_bad_option_values_are_refused_with_the_option_named(argv, message) -> None:
    with pytest.raises(SystemExit, match=re.escape(message)):
        _script().parse(argv)


def test_smoke_sets_one_small_iteration_unless_told_otherwise() -> None:
    script = _script()
    smoke = script.parse(["--smoke"])
    assert (smoke.iterations, smoke.epochs) == (1, 1)
    assert smoke.train_batch_size == script.SMOKE["train_batch_size"]
    assert smoke.max_cycles == script.SMOKE["max_cycles"]
    assert script.parse(["--smoke", "--iterations", "3"]).iterations == 3
    full = script.parse([])
    assert full.iterations > 1 and full.max_cycles is None  # the scenario's episode length
    assert script.env_config(full) == {"scenario": "paper"}
