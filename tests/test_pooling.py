"""The pooled observation (``task.pooling``): the slots summed into the consensus
errors, the same for every neighbour order and in-degree; its SB3 wrapper and a
loaded policy that reads it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import quadformation as qf
from quadformation import _obs_layout as L
from quadformation.envs.memory import MemoryVecEnv
from quadformation.envs.residual import HoldVecEnv
from quadformation.policies.sb3 import load_sb3
from quadformation.task.memory import ErrorIntegral
from quadformation.task.pooling import pool_slots, pooled_layout
from test_memory import _consensus_error, _evaluate, _Recorder


def _stepped(
    scenario: str, num_envs: int = 2, steps: int = 3
) -> tuple[qf.FormationCore, np.ndarray]:
    core = qf.make_vec_core(scenario, num_envs=num_envs)
    core.reset(seed=3)
    zero = np.zeros((num_envs, core.n_agents, core.actions.dim), np.float32)
    for _ in range(steps):
        obs = core.step(zero)[0]
    return core, obs.reshape(num_envs * core.n_agents, -1)


def test_the_pooled_slot_is_the_consensus_error_and_the_rest_is_kept() -> None:
    core, obs = _stepped("paper")
    lay = core.layout
    pooled = pool_slots(obs, lay)
    small = pooled_layout(lay)
    assert pooled.shape == (6, small.size) and pooled.dtype == obs.dtype
    parts = small.split(pooled)
    leader = obs[:, lay.parts()["leader_error"]] * obs[:, lay.parts()["leader_weight"]]
    np.testing.assert_allclose(
        parts["neighbours"][:, 0, L.SLOT_POSITION : L.SLOT_POSITION + 3] + leader,
        _consensus_error(core),
        rtol=1e-5,
        atol=1e-5,
    )
    assert np.all(parts["neighbours"][:, 0, L.SLOT_MASK] == 1)
    assert np.all(parts["neighbours"][:, 0, L.SLOT_WEIGHT] == 1)
    vel = obs[:, lay.neighbours :].reshape(6, lay.max_in_degree, L.SLOT)
    w = vel[..., L.SLOT_MASK] * vel[..., L.SLOT_WEIGHT]
    want = (w[..., None] * vel[..., L.SLOT_VELOCITY : L.SLOT_VELOCITY + 3]).sum(axis=1)
    np.testing.assert_allclose(parts["neighbours"][:, 0, L.SLOT_VELOCITY :], want, rtol=1e-6)
    np.testing.assert_array_equal(pooled[:, : lay.neighbours], obs[:, : lay.neighbours])
    # The error integral reads the same consensus error from either view.
    dt = core.scenario.time.control_period
    np.testing.assert_allclose(
        ErrorIntegral(small, 6, dt, 5.0).error(pooled),
        ErrorIntegral(lay, 6, dt, 5.0).error(obs),
        rtol=1e-5,
        atol=1e-6,
    )


def test_the_pooled_view_ignores_the_neighbour_order_and_the_in_degree() -> None:
    core, obs = _stepped("star_10", num_envs=1)
    lay = core.layout
    assert lay.max_in_degree > 2
    slots = obs[:, lay.neighbours : lay.absolute_start].reshape(len(obs), lay.max_in_degree, -1)
    shuffled = obs.copy()
    order = np.random.default_rng(0).permutation(lay.max_in_degree)
    shuffled[:, lay.neighbours : lay.absolute_start] = slots[:, order].reshape(len(obs), -1)
    assert not np.array_equal(shuffled, obs)
    np.testing.assert_allclose(
        pool_slots(shuffled, lay), pool_slots(obs, lay), rtol=1e-6, atol=1e-6
    )
    paper = qf.make_vec_core("paper", num_envs=1).layout
    assert pooled_layout(lay).size == pooled_layout(paper).size < lay.size
    # Entries after the observation (memory features) are carried over.
    extra = np.arange(12, dtype=obs.dtype).reshape(2, 6)
    with_memory = np.concatenate([obs[:2], extra], axis=1)
    np.testing.assert_array_equal(pool_slots(with_memory, lay)[:, -6:], extra)
    with pytest.raises(ValueError, match=f"observation has 5 entries; this layout has {lay.size}"):
        pool_slots(obs[:, :5], lay)


def test_each_slot_counts_with_its_weight_and_a_deaf_agent_gets_a_zero_slot() -> None:
    core, obs = _stepped("paper", num_envs=1)
    lay = core.layout
    assert lay.max_in_degree == 2
    weighted = obs.copy()  # the shipped graphs weigh every edge 1: give them others
    at = [lay.neighbours + L.SLOT * k for k in range(2)]
    weighted[:, at[0] + L.SLOT_WEIGHT] *= 2.0
    weighted[:, at[1] + L.SLOT_WEIGHT] *= 0.5
    err = slice(L.SLOT_POSITION, L.SLOT)
    want = sum(
        c * obs[:, a + L.SLOT_MASK, None] * obs[:, a + err.start : a + err.stop]
        for c, a in zip((2.0, 0.5), at, strict=True)
    )
    slot = pooled_layout(lay).split(pool_slots(weighted, lay))["neighbours"][:, 0]
    np.testing.assert_allclose(slot[:, err], want, rtol=1e-6)
    deaf = obs.copy()
    for a in at:
        deaf[:, a + L.SLOT_MASK] = 0.0
    slot = pooled_layout(lay).split(pool_slots(deaf, lay))["neighbours"][:, 0]
    assert np.all(slot == 0)


def test_the_wrapper_pools_what_the_learner_sees_and_a_loaded_policy_does_the_same() -> None:
    hold = 2
    train = qf.make_sb3_vec_env("paper", num_envs=2, max_cycles=5)
    train.seed(0)
    from quadformation.envs.pooling import PooledVecEnv

    learner = PooledVecEnv(HoldVecEnv(MemoryVecEnv(train, 5.0), hold))
    small = pooled_layout(train.core.layout).size
    assert learner.observation_space.shape == (small + 3,)
    seen_in_training = [learner.reset()]
    zero = np.zeros((6, 3), np.float32)
    for _ in range(3):  # env steps 1-6: the 5-step episodes end inside the third
        learner.step_async(zero)
        obs, _, dones, infos = learner.step_wait()
        seen_in_training.append(obs)
    assert dones.all()
    terminal = np.stack([i["terminal_observation"] for i in infos])
    assert terminal.shape == (6, small + 3)
    assert all(learner.observation_space.contains(row) for row in seen_in_training[1])

    model = _Recorder()
    _evaluate(model, 5, 4, hold=hold, leak_seconds=5.0, pooled=True)
    for got, want in zip(model.seen[:2], seen_in_training[:2], strict=True):
        assert got.shape == want.shape == (6, small + 3)
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)


def test_a_pooled_model_runs_on_any_in_degree_and_its_metadata_is_checked(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from quadformation.envs.pooling import PooledVecEnv

    venv = PooledVecEnv(qf.make_sb3_vec_env("paper", num_envs=1))
    PPO("MlpPolicy", venv, n_steps=8, batch_size=8, device="cpu").save(tmp_path / "m.zip")
    meta = tmp_path / "m.json"
    meta.write_text(json.dumps({"kind": "policy", "pooled_slots": True}))
    star = qf.make_vec_core("star_10", num_envs=1)
    policy = load_sb3(tmp_path / "m.zip", star, None)
    rows = star.reset(seed=0).reshape(star.n_agents, -1)
    assert policy.act(rows).shape == (star.n_agents, 3)
    meta.write_text(json.dumps({"kind": "policy"}))  # trained pooled, loaded without
    with pytest.raises(ValueError, match=r"expects observations of shape \(33,\)"):
        load_sb3(tmp_path / "m.zip", qf.make_vec_core("paper", num_envs=1), None)
    meta.write_text(json.dumps({"kind": "policy", "pooled_slots": "yes"}))
    with pytest.raises(ValueError, match=r"m.json.*pooled_slots='yes', expected true or false"):
        load_sb3(tmp_path / "m.zip", star, None)
