"""API compliance and contract tests of formation_v0 (PettingZoo, Gymnasium, SB3)."""

from __future__ import annotations

import gymnasium
import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    state_test,
)

import quadformation as qf
from quadformation import formation_v0

MODES = ["acceleration", "thrust_torque"]
# Short episodes keep the compliance sweep bounded; each preset/file still loads in full.
SHORT = {"time": {"duration": 1.0}}


def _scenarios() -> list[str]:
    return qf.list_scenarios()


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("scenario", _scenarios())
def test_parallel_api_every_scenario(scenario: str, mode: str) -> None:
    env = formation_v0.parallel_env(scenario=scenario, action_mode=mode, **SHORT)
    parallel_api_test(env, num_cycles=60)


@pytest.mark.parametrize("mode", MODES)
def test_seed_aec_and_state(mode: str) -> None:
    parallel_seed_test(lambda: formation_v0.parallel_env(action_mode=mode, **SHORT), num_cycles=50)
    api_test(formation_v0.env(action_mode=mode, **SHORT), num_cycles=60)
    state_test(
        formation_v0.env(action_mode=mode, **SHORT),
        formation_v0.parallel_env(action_mode=mode, **SHORT),
        num_cycles=10,
    )


def test_max_cycles() -> None:
    max_cycles_test(formation_v0)


def test_render() -> None:
    render_test(lambda render_mode=None: formation_v0.env(render_mode=render_mode, **SHORT))


@pytest.mark.parametrize("mode", MODES)
def test_gymnasium_and_sb3_checkers(mode: str) -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gymnasium.make(qf.FORMATION_V0, action_mode=mode, **SHORT)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped)


def test_registration_makes_both_apis() -> None:
    par = pettingzoo.make("parallel", qf.FORMATION_V0, scenario="paper")
    aec = pettingzoo.make("aec", qf.FORMATION_V0, scenario="paper")
    assert isinstance(par, pettingzoo.ParallelEnv)
    assert isinstance(aec, pettingzoo.AECEnv)
    vec = gymnasium.make_vec(qf.FORMATION_V0, num_envs=3)
    obs, _ = vec.reset(seed=1)
    assert obs.shape == (3, par.observation_space("drone_0").shape[0] * 3)


def _rollout(env, seed: int, steps: int = 50) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = []
    for _ in range(steps):
        acts = {a: rng.uniform(-0.2, 0.2, 3).astype(np.float32) for a in env.agents}
        obs, *_ = env.step(acts)
        out.append(np.stack([obs[a] for a in env.possible_agents]))
    return out


def test_two_envs_same_seed_identical() -> None:
    a = _rollout(formation_v0.parallel_env(scenario="paper_gusts"), seed=5)
    b = _rollout(formation_v0.parallel_env(scenario="paper_gusts"), seed=5)
    c = _rollout(formation_v0.parallel_env(scenario="paper_gusts"), seed=6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_spaces_are_cached_objects() -> None:
    env = formation_v0.parallel_env()
    assert env.observation_space("drone_1") is env.observation_space("drone_1")
    assert env.action_space("drone_0") is env.action_space("drone_0")


@pytest.mark.parametrize(
    ("value", "match"),
    [
        (np.array([np.nan, 0.0, 0.0], np.float32), "finite"),
        (np.array([1.5, 0.0, 0.0], np.float32), "outside the action box"),
        (np.zeros(4, np.float32), "shape"),
    ],
)
def test_bad_actions_raise(value: np.ndarray, match: str) -> None:
    env = formation_v0.parallel_env()
    env.reset(seed=0)
    acts = {a: np.zeros(3, np.float32) for a in env.agents}
    acts["drone_1"] = value
    with pytest.raises(ValueError, match=match):
        env.step(acts)


def test_missing_agent_and_unknown_kwarg_raise() -> None:
    env = formation_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="drone_2"):
        env.step({"drone_0": np.zeros(3), "drone_1": np.zeros(3)})
    with pytest.raises(TypeError, match="reward_mod"):
        formation_v0.parallel_env(reward_mod="team")
    with pytest.raises(ValueError, match="action_mode"):
        formation_v0.parallel_env(action_mode="velocity")


def test_obs_layout_split_names_parts() -> None:
    env = formation_v0.parallel_env()
    obs, _ = env.reset(seed=0)
    parts = env.obs_layout.split(obs["drone_0"])
    # drone_0 has the leader link (b_1 = 1) and one in-neighbour (drone_1).
    assert parts["leader_weight"][0] == 1.0
    assert parts["neighbours"].shape == (env.scenario.topology.max_in_degree, 8)
    assert parts["neighbours"][:, 0].sum() == 1.0
    # Initial leader error of (13): p_1 − χ_d(0) − Δ_1 + mean Δ.
    p1 = np.array([-3.0, 5.0, 0.0])
    expect = p1 - np.array([0.0, 5.0, 0.0]) - env.scenario.offsets[0] + env.scenario.offsets.mean(0)
    np.testing.assert_allclose(parts["leader_error"], expect, atol=1e-6)


def test_local_reward_mode_uses_own_edges() -> None:
    env = formation_v0.parallel_env(reward_mode="local")
    env.reset(seed=0)
    _, rew, *_ = env.step({a: np.zeros(3, np.float32) for a in env.agents})
    assert len(set(rew.values())) == 3  # agents with different neighbourhoods differ
    env = formation_v0.parallel_env(reward_mode="team")
    env.reset(seed=0)
    _, rew, *_ = env.step({a: np.zeros(3, np.float32) for a in env.agents})
    assert len(set(rew.values())) == 1


def test_crash_terminates_with_reason() -> None:
    env = formation_v0.parallel_env(action_mode="thrust_torque")
    env.reset(seed=0)
    act = np.array([1.0, 1.0, 0.0, 0.0], np.float32)  # full thrust, full roll torque
    for _ in range(200):
        _, _, term, _, infos = env.step({a: act for a in env.agents})
        if any(term.values()):
            break
    assert all(term.values())
    assert infos["drone_0"]["crash_code"] == qf.CrashCode.TILT
    assert qf.CRASH_REASONS[infos["drone_0"]["crash_code"]] == "tilt"
    assert env.agents == []


@pytest.mark.parametrize("num_envs", [2, 80])  # the serial and the threaded observer
def test_a_diverged_plant_is_observed_as_zeros_and_terminated(num_envs: int) -> None:
    core = qf.make_vec_core("paper", num_envs=num_envs)
    core.reset(seed=0)
    clean = core.observe()
    core.state.x[1, 0, 3] = np.nan  # agent 0's x velocity in env 1
    core.state.x[1, 2, 0] = 1e39  # agent 2's x: finite in float64, past float32's range
    obs = core.observe()
    assert np.all(np.isfinite(obs))
    parts = core.layout.split(obs)
    assert parts["own_velocity"][1, 0, 0] == 0.0
    slots = core.scenario.topology.mask[2]
    assert slots.any() and np.all(parts["neighbours"][1, 2, slots, 2] == 0.0)  # p_2 - p_j
    # every other env is untouched, and in env 1 an entry either kept its value or is 0
    others = np.arange(num_envs) != 1
    assert np.array_equal(obs[others], clean[others])
    changed = obs[1] != clean[1]
    assert changed.any() and np.all(obs[1][changed] == 0.0)
    obs, _, term, _, info = core.step(np.zeros((num_envs, 3, 3), np.float32))
    assert np.all(np.isfinite(obs)) and term[1] and info["crash_code"][1] == qf.CrashCode.NON_FINITE
    assert not term[others].any()


@pytest.mark.parametrize("mode", MODES)
def test_expert_solves_paper_through_env(mode: str) -> None:
    env = formation_v0.parallel_env(scenario="paper", action_mode=mode)
    obs, _ = env.reset(seed=0)
    expert = qf.ExpertPolicy(env)
    errs = []
    while env.agents:
        obs, _, term, _, infos = env.step(expert(obs))
        errs.append(max(infos["drone_0"]["formation_error"], infos["drone_0"]["centroid_error"]))
    assert not any(term.values())
    assert max(errs[-1000:]) < 0.05  # the last 10 s within 5 cm


@pytest.mark.parametrize("mode", MODES)
def test_expert_episode_reproduces_simulate(mode: str) -> None:
    rollout = qf.simulate("paper", action_mode=mode, duration=5.0, seed=3)
    env = formation_v0.parallel_env(scenario="paper", action_mode=mode, time={"duration": 5.0})
    obs, _ = env.reset(seed=3)
    expert = qf.ExpertPolicy(env)
    positions = [env.core.state.x[0, :, 0:3].copy()]
    while env.agents:
        obs, *_ = env.step(expert(obs))
        positions.append(env.core.state.x[0, :, 0:3].copy())
    np.testing.assert_allclose(np.array(positions), rollout.positions, rtol=0, atol=1e-12)


def test_distributed_non_neighbour_state_does_not_change_command() -> None:
    """Agent 0 hears agent 1 and the leader only: moving agent 2 leaves its action unchanged."""
    env = formation_v0.parallel_env(scenario="paper")
    env.reset(seed=0)
    core = env.core
    expert = qf.ExpertPolicy(env)
    base = expert(dict(zip(env.agents, core.observe()[0], strict=True)))
    core.state.x[0, 2, 0:6] += np.array([3.0, -2.0, 1.0, 0.5, 0.5, -0.5])
    expert.reset()
    moved = expert(dict(zip(env.agents, core.observe()[0], strict=True)))
    np.testing.assert_array_equal(base["drone_0"], moved["drone_0"])
    assert not np.array_equal(base["drone_1"], moved["drone_1"])  # drone_1 hears drone_2
