"""The memory features (``task.memory``: the leaky error integral and the
disturbance estimate), their SB3 wrapper, and a loaded policy that reads them:
the same values in training and in evaluation."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import quadformation as qf
from quadformation.envs.memory import MemoryVecEnv
from quadformation.envs.residual import HoldVecEnv
from quadformation.policies.sb3 import SB3Policy, load_sb3
from quadformation.task.memory import DisturbanceEstimate, ErrorIntegral, Memory


def _consensus_error(core: qf.FormationCore) -> np.ndarray:
    """ξ of every agent from the world state and the scenario's graph, (B·n, 3)."""
    sc, x = core.scenario, core.state.x
    p = x[..., 0:3]
    delta = sc.offsets
    a, b = sc.topology.adjacency(), np.asarray(sc.topology.leader, float)
    lead = p - sc.reference(core.state.t)[0][:, None, :] - delta + delta.mean(axis=0)
    xi = b[None, :, None] * lead
    for i in range(p.shape[1]):
        for j in range(p.shape[1]):
            xi[:, i] += a[i, j] * (p[:, i] - p[:, j] - (delta[i] - delta[j]))
    return xi.reshape(-1, 3)


def test_xi_is_the_agents_consensus_position_error() -> None:
    core = qf.make_vec_core("paper", num_envs=2)
    core.reset(seed=3)
    integral = ErrorIntegral(core.layout, 6, core.scenario.time.control_period, 5.0)
    zero = np.zeros((2, 3, core.actions.dim), np.float32)
    for _ in range(3):
        obs = core.step(zero)[0]
    xi = integral.error(obs.reshape(6, -1))
    assert np.abs(xi).max() > 0.1  # a start away from the formation
    np.testing.assert_allclose(xi, _consensus_error(core), rtol=1e-5, atol=1e-5)


def test_z_is_the_leaky_sum_of_the_errors_from_the_second_observation() -> None:
    core = qf.make_vec_core("paper", num_envs=1)
    obs = core.reset(seed=0).reshape(3, -1)
    dt, tau = core.scenario.time.control_period, 2.0
    integral = ErrorIntegral(core.layout, 3, dt, tau)
    xi = integral.error(obs)
    for _ in range(8):  # the first is the episode's first observation: z stays 0
        integral.update(obs)
    decay = math.exp(-dt / tau)
    np.testing.assert_allclose(integral.value, dt * xi * (1 - decay**7) / (1 - decay), rtol=1e-12)
    integral.reset(np.array([1]))
    assert np.all(integral.value[1] == 0) and np.any(integral.value[0] != 0)
    before = integral.value.copy()
    integral.update(obs[[0, 1]], [0, 1])  # rows 0 and 1 only; row 1 starts again: still 0
    np.testing.assert_allclose(integral.value[0], decay * before[0] + dt * xi[0], rtol=1e-12)
    assert np.all(integral.value[1] == 0) and np.all(integral.value[2] == before[2])


def test_the_disturbance_estimate_converges_to_the_lumped_disturbance() -> None:
    """Under a constant wind (mass error off) d̂ → the true lumped acceleration
    disturbance the world reports, within the filter's lag."""
    core = qf.make_vec_core("wind", num_envs=1)
    core.reset(seed=0)
    dt = core.scenario.time.control_period
    est = DisturbanceEstimate(core.layout, 3, dt, 0.2)
    hover = np.zeros((1, 3, core.actions.dim), np.float32)
    est.update(core.observe().reshape(3, -1))
    assert np.all(est.value == 0)
    for _ in range(300):
        est.update(core.step(hover)[0].reshape(3, -1))
    true = core.disturbances()[0].reshape(3, 3)
    assert np.abs(true).max() > 0.1
    np.testing.assert_allclose(est.value, true, atol=0.05 * np.abs(true).max())


def test_bad_leak_and_shapes_are_named() -> None:
    core = qf.make_vec_core("paper", num_envs=1)
    for bad in (0.0, -1.0, math.inf, math.nan, "5", True):
        with pytest.raises(ValueError, match=r"leak_seconds=.*finite number of seconds > 0"):
            ErrorIntegral(core.layout, 3, 0.01, bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"filter_seconds=-1: must be a finite number"):
        DisturbanceEstimate(core.layout, 3, 0.01, -1)
    integral = ErrorIntegral(core.layout, 3, 0.01, 5.0)
    with pytest.raises(ValueError, match=r"observations of shape \(2, 41\); expected \(3, 41\)"):
        integral.update(np.zeros((2, 41)))
    with pytest.raises(ValueError, match="needs leak_seconds or filter_seconds"):
        Memory(core.layout, 3, 0.01)


def test_the_wrapper_appends_the_features_and_restarts_them_with_each_episode() -> None:
    venv = qf.make_sb3_vec_env("paper", num_envs=2, max_cycles=4)
    venv.seed(0)
    env = MemoryVecEnv(venv, 5.0, 0.1)
    size = venv.observation_space.shape[0]
    assert env.observation_space.shape == (size + 6,)
    obs = env.reset()
    assert np.all(obs[:, size:] == 0)
    check = Memory(venv.core.layout, 6, venv.core.scenario.time.control_period, 5.0, 0.1)
    check.update(obs[:, :size])
    zero = np.zeros((6, 3), np.float32)
    for k in range(4):
        env.step_async(zero)
        obs, _, dones, infos = env.step_wait()
        raw = obs[:, :size] if k < 3 else np.stack([i["terminal_observation"] for i in infos])
        check.update(raw[:, :size])
        if k < 3:
            assert not dones.any()
            np.testing.assert_allclose(obs[:, size:], check.values(), rtol=1e-6)
    assert dones.all()  # the episodes ended on the 4th step
    terminal = np.stack([i["terminal_observation"] for i in infos])
    np.testing.assert_allclose(terminal[:, size:], check.values(), rtol=1e-6)
    assert np.all(np.abs(terminal[:, size:]).max(axis=0) > 0) and np.all(obs[:, size:] == 0)
    env.step_async(zero)  # the new episode's second observation: both features move again
    obs = env.step_wait()[0]
    assert np.all(np.abs(obs[:, size:]).max(axis=0) > 0)


class _Recorder:
    """A stand-in for an SB3 model: records what π is given, acts 0."""

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        self.seen.append(np.array(obs))
        return np.zeros((obs.shape[0], 3), np.float32), None


def _evaluate(model: _Recorder, max_cycles: int, steps: int, **policy: Any) -> Any:
    """Run ``model`` as an SB3Policy (``policy``: its arguments) on a plain 2-env
    ``paper`` VecEnv for ``steps`` steps, resetting it with each episode."""
    plain = qf.make_sb3_vec_env("paper", num_envs=2, max_cycles=max_cycles)
    plain.seed(0)
    agent = SB3Policy(model, plain.core, **policy)
    obs = plain.reset()
    for _ in range(steps):
        plain.step_async(agent.act(obs))
        obs, _, dones, _ = plain.step_wait()
        if dones.any():
            agent.reset(np.flatnonzero(dones))
    return plain


def test_a_loaded_policy_gives_pi_the_features_it_was_trained_on() -> None:
    """Training (the wrapper under the hold) and evaluation (SB3Policy on the
    plain env, reset at each episode) hand π the same observations and features."""
    hold = 3
    train = qf.make_sb3_vec_env("paper", num_envs=2, max_cycles=7)
    train.seed(0)
    learner = HoldVecEnv(MemoryVecEnv(train, 5.0, 0.1), hold)
    seen_in_training = [learner.reset()]
    zero = np.zeros((6, 3), np.float32)
    for _ in range(2):  # env steps 1-6, inside the first 7-step episode
        learner.step_async(zero)
        seen_in_training.append(learner.step_wait()[0])

    model = _Recorder()
    plain = _evaluate(model, 7, 8, hold=hold, leak_seconds=5.0, filter_seconds=0.1)
    # π is evaluated at an episode's first step and every `hold` steps after it:
    # at steps 0, 3, 6 of the first episode, then at the first of the next.
    assert len(model.seen) == 4
    size = plain.observation_space.shape[0]
    for got, want in zip(model.seen[:3], seen_in_training, strict=True):
        assert got.shape == want.shape == (6, size + 6)
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)
    assert np.all(np.abs(model.seen[2][:, size:]).max(axis=0) > 0)
    assert np.all(model.seen[3][:, size:] == 0)  # a new episode starts from 0


def test_the_metadata_names_a_bad_memory_entry(tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    venv = MemoryVecEnv(qf.make_sb3_vec_env("paper", num_envs=1), 5.0)
    PPO("MlpPolicy", venv, n_steps=8, batch_size=8, device="cpu").save(tmp_path / "m.zip")
    core = qf.make_vec_core("paper", num_envs=1)
    meta = tmp_path / "m.json"
    meta.write_text(json.dumps({"kind": "policy", "error_integral": {"leak_seconds": -1}}))
    with pytest.raises(ValueError, match=r"m.json.*error_integral.leak_seconds=-1"):
        load_sb3(tmp_path / "m.zip", core, None)
    meta.write_text(json.dumps({"kind": "policy"}))  # trained with z, loaded without
    with pytest.raises(ValueError, match=r"expects observations of shape \(44,\)"):
        load_sb3(tmp_path / "m.zip", core, None)
    meta.write_text(json.dumps({"kind": "policy", "error_integral": {"leak_seconds": 5}}))
    policy = load_sb3(tmp_path / "m.zip", core, None)
    assert policy.memory is not None and policy.memory.width == 3
    assert policy.act(core.reset(seed=0).reshape(3, -1)).shape == (3, 3)
    meta.write_text(json.dumps({"kind": "policy", "disturbance_estimate": {"filter_seconds": 0}}))
    with pytest.raises(ValueError, match=r"disturbance_estimate.filter_seconds=0: must be"):
        load_sb3(tmp_path / "m.zip", core, None)
