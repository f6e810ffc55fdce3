"""baselines/torchrl_mappo.py: the smoke run, its saved actor, seeding and argument checks."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

pytest.importorskip("torchrl")

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

import quadformation as qf

SCRIPT = Path(__file__).resolve().parents[1] / "baselines" / "torchrl_mappo.py"
RATE = re.compile(r"frames/s: (\d+(?:\.\d*)?(?:[eE][+-]?\d+)?)")


def load_script():
    """The script as a module (``baselines/`` is not a package)."""
    spec = importlib.util.spec_from_file_location("torchrl_mappo", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    with warnings.catch_warnings():  # torchrl's own import-time deprecation notices
        warnings.simplefilter("ignore", DeprecationWarning)
        spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """One ``--smoke`` run in a subprocess: (completed process, output directory)."""
    out = tmp_path_factory.mktemp("mappo_smoke")
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--smoke", "--threads", "1", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    return proc, out


def test_smoke_exits_zero_and_ends_with_the_rate(smoke):
    proc, out = smoke
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    match = RATE.fullmatch(lines[-1])
    assert match, f"last line {lines[-1]!r} is not 'frames/s: <number>'"
    assert float(match.group(1)) > 0
    iterations = [line for line in lines if line.startswith("iter ")]
    assert len(iterations) == 1, proc.stdout
    for field in ("reward", "formation_error", "centroid_error", "frames/s"):
        assert field in iterations[0]
    record = json.loads((out / "run.json").read_text(encoding="utf-8"))
    assert set(record["versions"]) >= {"quadformation", "torch", "torchrl", "tensordict"}
    assert record["config"]["smoke"] is True
    final = record["final_metrics"]
    assert final["total_frames"] == record["config"]["frames_per_batch"]
    assert final["frames_per_s"] > 0


def test_saved_actor_acts_on_a_reset_observation(smoke):
    proc, out = smoke
    assert proc.returncode == 0, proc.stderr[-3000:]
    module = load_script()
    actor, record = module.load_actor(out)
    saved = torch.load(out / "actor.pt", weights_only=True)
    loaded = actor.state_dict()
    for key, value in saved.items():
        assert torch.equal(loaded[key], value), key
    # The observation statistics were saved with the weights: they have counted
    # every agent-step the smoke collected.
    (norm,) = module.running_norms(actor)
    assert int(norm.count) == record["final_metrics"]["total_frames"]

    env = qf.make_torchrl_env(record["config"]["scenario"], num_envs=5)
    env.set_seed(123)
    td = env.reset()
    for mode in (ExplorationType.DETERMINISTIC, ExplorationType.RANDOM):
        with torch.no_grad(), set_exploration_type(mode):
            action = actor(td.clone()).get(("agents", "action"))
        assert action.shape == env.full_action_spec[("agents", "action")].shape
        assert action.dtype == torch.float32
        assert torch.isfinite(action).all()
        assert (action.abs() <= 1).all()
    # The env accepts it (its step rejects anything outside the box or not finite).
    td.set(("agents", "action"), action)
    env.step(td)


def _tiny_run(module, out: Path, seed: int) -> dict[str, torch.Tensor]:
    """A one-iteration run in this process; its saved actor state."""
    frames = str(64 * 3 * 4)  # 4 steps of 64 envs of 3 agents: one batch
    argv = ["--num-envs", "64", "--frames-per-batch", frames, "--frames", frames]
    args = module.parse([*argv, "--seed", str(seed), "--threads", "1", "--out", str(out)])
    module.train(args)
    return torch.load(out / "actor.pt", weights_only=True)


def test_same_seed_same_weights_other_seed_other_weights(tmp_path):
    module = load_script()
    threads = torch.get_num_threads()
    try:
        first = _tiny_run(module, tmp_path / "a", seed=3)
        again = _tiny_run(module, tmp_path / "b", seed=3)
        other = _tiny_run(module, tmp_path / "c", seed=4)
    finally:
        torch.set_num_threads(threads)
    assert first.keys() == again.keys() == other.keys()
    assert all(torch.equal(first[k], again[k]) for k in first)
    assert not all(torch.equal(first[k], other[k]) for k in first)


@pytest.mark.parametrize(
    ("argv", "name"),
    [
        (["--num-envs", "0"], "--num-envs"),
        (["--num-envs", "4", "--frames-per-batch", "13"], "--frames-per-batch"),
        (["--frames", "0"], "--frames"),
        (["--minibatches", "0"], "--minibatches"),
        (["--gamma", "1.0"], "--gamma"),
        (["--init-std", "0"], "--init-std"),
    ],
)
def test_bad_arguments_name_the_argument_and_the_allowed_values(argv, name):
    module = load_script()
    with pytest.raises(ValueError, match=re.escape(name) + r"=.*allowed"):
        module.resolve(module.parse(argv), n_agents=3)
