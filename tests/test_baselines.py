"""SB3 baselines: PPO smoke runs, the residual wrapper, a learning test, shipped weights."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

import quadformation as qf
from quadformation.benchmark import run_benchmark, weights_path
from quadformation.envs.residual import ResidualVecEnv


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)


def test_ppo_smoke_on_the_sb3_vecenv() -> None:
    venv = VecMonitor(qf.make_sb3_vec_env("paper", num_envs=4, time={"duration": 1.0}))
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=256, n_epochs=1, seed=0, device="cpu")
    model.learn(3_000)
    obs = venv.reset()
    act, _ = model.predict(obs, deterministic=True)
    assert act.shape == (12, 3) and np.all(np.abs(act) <= 1.0)


def test_zero_residual_flies_exactly_like_the_expert() -> None:
    res = ResidualVecEnv(qf.make_sb3_vec_env("paper", num_envs=2, time={"duration": 2.0}))
    res.seed(3)
    obs_r = res.reset()
    ref = qf.make_sb3_vec_env("paper", num_envs=2, time={"duration": 2.0})
    ref.seed(3)
    obs_e = ref.reset()
    expert = qf.ExpertPolicy(ref)
    zero = np.zeros((6, 3), np.float32)
    for _ in range(150):  # inside one 200-step episode
        obs_r, *_ = res.step(zero)
        obs_e, *_ = ref.step(expert.act(obs_e))
    np.testing.assert_array_equal(obs_r, obs_e)


def test_residual_rejects_bad_scale_and_nan() -> None:
    venv = qf.make_sb3_vec_env("paper", num_envs=1)
    with pytest.raises(ValueError, match="scale"):
        ResidualVecEnv(venv, scale=0.0)
    res = ResidualVecEnv(venv)
    res.reset()
    with pytest.raises(ValueError, match="finite"):
        res.step(np.full((3, 3), np.nan, np.float32))


# One quadrotor hovering with a true mass 30 % above nominal, on top of the expert
# without its disturbance observer: the base policy sags, a constant upward
# residual removes most of the error. PPO must find it.
SAG = {
    "name": "sag",
    "n_agents": 1,
    "topology": {"kind": "chain"},
    "formation": {"offsets": [[0.0, 0.0, 0.0]]},
    "reference": {"kind": "hover"},
    "initial": {"positions": [[0.0, 0.0, 0.0]]},
    "vehicle": {"mass_error": 0.3},
    "time": {"duration": 3.0},
}


def _sag_env(n: int) -> ResidualVecEnv:
    venv = qf.make_sb3_vec_env(SAG, num_envs=n, inner_loop="ideal")
    return ResidualVecEnv(venv, scale=0.25, base="expert-no-observer")


def _sag_return(model: PPO) -> float:
    env = _sag_env(4)
    env.seed(1)
    obs, total = env.reset(), 0.0
    for _ in range(300):
        act, _ = model.predict(obs, deterministic=True)
        obs, rew, _, _ = env.step(act)
        total += float(rew.mean())
    return total


def test_residual_ppo_learns_to_remove_the_sag() -> None:
    venv = VecMonitor(_sag_env(8))
    model = PPO(
        "MlpPolicy", venv, n_steps=100, batch_size=400, n_epochs=5, gamma=0.95, seed=0,
        device="cpu", policy_kwargs={"log_std_init": -1.0},
    )  # fmt: skip
    before = _sag_return(model)
    model.learn(120_000)
    after = _sag_return(model)
    assert after > 0.5 * before  # returns are negative: at least halve the error cost


def test_shipped_weights_run_through_the_harness(tmp_path: Path) -> None:
    for name in ("residual-ppo", "ppo"):
        path = weights_path(name)
        meta = json.loads(path.with_suffix(".json").read_text(encoding="utf-8"))
        assert "command" in meta and "timesteps" in meta
    rows = run_benchmark(
        ["residual-ppo", "ppo"], "paper", episodes=2, seed=0, out=tmp_path, progress=False,
        overrides={"time": {"duration": 2.0}}, plots=False,
    )  # fmt: skip
    assert {r["policy"] for r in rows} == {"residual-ppo", "ppo"}
    assert (tmp_path / "results.json").is_file()
