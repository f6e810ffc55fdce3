"""Batched vector envs: equivalence with the ParallelEnv and the SB3/Gymnasium contracts."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import quadformation as qf
from quadformation import formation_v0

SHORT = {"time": {"duration": 0.5}}  # 50 steps: episodes end inside the tests


@pytest.mark.parametrize("scenario", ["paper_gusts", "sensor_noise", "randomized_params"])
def test_env_k_of_a_batch_steps_like_a_single_env(scenario: str) -> None:
    B, seed, steps = 4, 11, 70  # crosses one auto-reset at step 50
    vec = qf.make_sb3_vec_env(scenario, num_envs=B, **SHORT)
    vec.seed(seed)
    obs_vec = vec.reset()
    n = vec.n_agents
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, size=(steps, B * n, 3)).astype(np.float32)
    vec_obs = [obs_vec.copy()]
    for k in range(steps):
        obs_vec, *_ = vec.step(actions[k])
        vec_obs.append(obs_vec.copy())
    for b in (0, B - 1):
        env = formation_v0.parallel_env(scenario=scenario, **SHORT)
        obs, _ = env.reset(seed=seed + b)
        single = [np.stack([obs[a] for a in env.possible_agents])]
        for k in range(steps):
            if not env.agents:
                obs, _ = env.reset()
                single[-1] = np.stack([obs[a] for a in env.possible_agents])
            acts = {a: actions[k, b * n + i] for i, a in enumerate(env.possible_agents)}
            obs, *_ = env.step(acts)
            if env.agents:
                single.append(np.stack([obs[a] for a in env.possible_agents]))
            else:
                single.append(None)  # replaced by the reset observation next step
        if single[-1] is None:
            obs, _ = env.reset()
            single[-1] = np.stack([obs[a] for a in env.possible_agents])
        for k in range(steps + 1):
            rows = slice(b * n, (b + 1) * n)
            np.testing.assert_array_equal(vec_obs[k][rows], single[k], err_msg=f"step {k}")


def test_sb3_vecenv_contract() -> None:
    vec = qf.make_sb3_vec_env("paper", num_envs=2, **SHORT)
    vec.seed(0)
    obs = vec.reset()
    assert obs.shape == (6, vec.observation_space.shape[0]) and obs.dtype == np.float32
    zeros = np.zeros((6, 3), np.float32)
    for _ in range(50):
        obs, rew, dones, infos = vec.step(zeros)
        assert rew.shape == (6,) and dones.shape == (6,)
        assert all("TimeLimit.truncated" in i for i in infos)
    assert dones.all()
    assert all(i["TimeLimit.truncated"] for i in infos)
    terminal = np.stack([i["terminal_observation"] for i in infos])
    assert not np.array_equal(terminal, obs)  # obs is already the reset observation
    fresh = qf.make_sb3_vec_env("paper", num_envs=2, **SHORT)
    fresh.seed(0)
    np.testing.assert_array_equal(obs, fresh.reset())
    assert vec.get_attr("render_mode") == [None] * 6
    assert vec.env_is_wrapped(object) == [False] * 6
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((5, 3), np.float32))


def test_running_rows_share_one_read_only_info_and_done_rows_own_theirs() -> None:
    import copy
    import pickle

    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    lengths = np.array([3, 5])  # env 0 ends at step 3, env 1 at step 5
    vec = VecNormalize(VecMonitor(qf.make_sb3_vec_env("paper", num_envs=2, max_cycles=lengths)))
    vec.reset()
    zeros = np.zeros((6, 3), np.float32)
    for _ in range(3):
        _, _, dones, infos = vec.step(zeros)
    assert dones.tolist() == [True] * 3 + [False] * 3
    running = infos[3]
    assert running is infos[4] is infos[5]  # one object for the rows that go on
    assert running == {"TimeLimit.truncated": False, "crash_code": 0}
    assert isinstance(running, dict)
    for change in (
        lambda d: d.__setitem__("x", 1),
        lambda d: d.update(x=1),
        lambda d: d.setdefault("x", 1),
        lambda d: d.pop("crash_code"),
        lambda d: d.clear(),
        lambda d: d.__delitem__("crash_code"),
    ):
        with pytest.raises(TypeError, match="read-only; copy it first"):
            change(running)
    mine = running.copy()
    mine["x"] = 1  # a copy is an ordinary dict
    assert type(mine) is dict and "x" not in running
    assert type(copy.deepcopy(running)) is dict
    assert type(pickle.loads(pickle.dumps(running))) is dict
    # The done rows' infos are their own, written to by SB3's wrappers
    # (VecMonitor's "episode", VecNormalize's normalised terminal_observation).
    assert len({id(i) for i in infos[:3]}) == 3
    assert all("episode" in i and "terminal_observation" in i for i in infos[:3])


def test_sb3_crash_sets_terminal_not_truncated() -> None:
    vec = qf.make_sb3_vec_env("paper", num_envs=1, action_mode="thrust_torque")
    vec.seed(0)
    vec.reset()
    act = np.tile(np.array([1.0, 1.0, 0.0, 0.0], np.float32), (3, 1))
    for _ in range(300):
        _, _, dones, infos = vec.step(act)
        if dones.any():
            break
    assert dones.all()
    assert infos[0]["TimeLimit.truncated"] is False
    assert infos[0]["crash_code"] == qf.CrashCode.TILT


def test_gymnasium_vector_same_step_autoreset() -> None:
    same_step = gymnasium.vector.AutoresetMode.SAME_STEP
    vec = gymnasium.make_vec(qf.FORMATION_V0, num_envs=3, autoreset_mode=same_step, **SHORT)
    assert vec.metadata["autoreset_mode"] == same_step
    obs, _ = vec.reset(seed=4)
    acts = np.zeros((3, 9), np.float32)
    for _ in range(50):
        obs, _, term, trunc, infos = vec.step(acts)
    assert trunc.all() and not term.any()
    assert infos["_final_obs"].all()
    final = np.stack(infos["final_obs"])
    assert final.shape == obs.shape and not np.array_equal(final, obs)
    with pytest.raises(ValueError, match="single int seed"):
        vec.reset(seed=[1, 2, 3])


def test_batched_expert_matches_single_expert() -> None:
    vec = qf.make_sb3_vec_env("paper", num_envs=3, time={"duration": 2.0})
    vec.seed(2)
    obs = vec.reset()
    expert = qf.ExpertPolicy(vec)
    for _ in range(100):
        obs, *_ = vec.step(expert.act(obs))
    env = formation_v0.parallel_env(scenario="paper", time={"duration": 2.0})
    o, _ = env.reset(seed=4)
    single = qf.ExpertPolicy(env)
    for _ in range(100):
        o, *_ = env.step(single(o))
    np.testing.assert_array_equal(obs[6:9], np.stack([o[a] for a in env.possible_agents]))
