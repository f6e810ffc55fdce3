"""The native batched TorchRL env (``qf.make_torchrl_env``, issue 19).

Skipped unless torchrl is importable (it is not in the main environment; see
docs/torchrl.md for the venvs these ran in).
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from typing import Any

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs.utils import check_env_specs  # noqa: E402

import quadformation as qf  # noqa: E402

# As in tests/test_clients.py: full thrust and full roll torque tilt the paper
# team past 85° in about 8 steps; random thrust/torque actions in 16 to 18.
CRASHY = {"action_mode": "thrust_torque", "time": {"duration": 1.0}}
CRASH_ACTION = np.array([1.0, 1.0, 0.0, 0.0], np.float32)
HOVERISH = np.zeros(4, np.float32)
DONE_KEYS = ("done", "terminated", "truncated")


def _collector_class() -> Any:
    with warnings.catch_warnings():  # torchrl's own import-time deprecation notices
        warnings.simplefilter("ignore", DeprecationWarning)
        import torchrl.collectors as collectors
    # SyncDataCollector was renamed Collector in torchrl 0.12.
    return getattr(collectors, "SyncDataCollector", None) or collectors.Collector


def _actions(steps: int, batch: int, seed: int = 0) -> np.ndarray:
    """(steps, B, 3, 4) thrust/torque actions: env 0 full thrust and roll (crashes
    about every 8 steps), env 1 random (crashes later), the rest hover."""
    rng = np.random.default_rng(seed)
    a = np.empty((steps, batch, 3, 4), np.float32)
    a[:] = HOVERISH
    a[:, 0] = CRASH_ACTION
    a[:, 1] = rng.uniform(-1, 1, size=(steps, 3, 4))
    return a


class Replay:
    """A TorchRL policy that plays a fixed action sequence."""

    def __init__(self, actions: np.ndarray) -> None:
        self.actions = torch.from_numpy(actions)
        self.k = 0

    def __call__(self, td: Any) -> Any:
        td.set(("agents", "action"), self.actions[self.k].clone())
        self.k += 1
        return td


# -- specs and shapes --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {**CRASHY, "max_cycles": 3},
        {"scenario": "sensor_noise", "reward_mode": "local"},
        {"num_envs": 1},
    ],
)
def test_check_env_specs(kwargs: dict[str, Any]) -> None:
    kwargs = {"num_envs": 3, **kwargs}
    env = qf.make_torchrl_env(**kwargs)
    env.set_seed(0)
    check_env_specs(env, seed=None)
    check_env_specs(env, seed=None, break_when_any_done=False)


def test_spec_keys_shapes_and_bounds() -> None:
    env = qf.make_torchrl_env("paper", num_envs=5)
    B, n = 5, 3
    core = env.core
    d, a = core.layout.size, core.actions.dim
    assert env.batch_size == torch.Size([B])
    assert env.group_map == {"agents": ["drone_0", "drone_1", "drone_2"]}
    obs = env.observation_spec
    assert obs["agents", "observation"].shape == (B, n, d)
    assert obs["agents", "observation"].dtype == torch.float32
    assert float(obs["agents", "observation"].space.high.max()) == 1e9
    assert obs["state"].shape == (B, 12 * n + 6) and obs["state"].dtype == torch.float32
    info = obs["agents", "info"]
    assert {k: (v.shape, v.dtype) for k, v in info.items()} == {
        "crash_code": ((B, n), torch.int64),
        "formation_error": ((B, n), torch.float32),
        "centroid_error": ((B, n), torch.float32),
        "saturated": ((B, n), torch.bool),
    }
    act = env.full_action_spec["agents", "action"]
    assert act.shape == (B, n, a) and act.dtype == torch.float32
    assert torch.all(act.space.low == -1) and torch.all(act.space.high == 1)
    rew = env.full_reward_spec["agents", "reward"]
    assert rew.shape == (B, n, 1) and rew.dtype == torch.float32
    done = env.full_done_spec
    for key in DONE_KEYS:
        assert done[key].shape == (B, 1) and done[key].dtype == torch.bool
        assert done["agents", key].shape == (B, n, 1) and done["agents", key].dtype == torch.bool
    assert set(env.reset_keys) == {"_reset", ("agents", "_reset")}
    assert env.action_keys == [("agents", "action")]
    assert env.reward_keys == [("agents", "reward")]


def test_rollout_shapes_and_dtypes() -> None:
    B, n, steps = 4, 3, 12
    env = qf.make_torchrl_env("paper", num_envs=B, **CRASHY)
    env.set_seed(1)
    td = env.rollout(steps, break_when_any_done=False)
    assert td.batch_size == torch.Size([B, steps])
    d = env.core.layout.size
    expect = {
        ("agents", "observation"): ((B, steps, n, d), torch.float32),
        ("agents", "action"): ((B, steps, n, 4), torch.float32),
        ("state",): ((B, steps, 42), torch.float32),
        ("next", "agents", "observation"): ((B, steps, n, d), torch.float32),
        ("next", "agents", "reward"): ((B, steps, n, 1), torch.float32),
        ("next", "agents", "info", "crash_code"): ((B, steps, n), torch.int64),
        ("next", "agents", "info", "formation_error"): ((B, steps, n), torch.float32),
        ("next", "agents", "info", "saturated"): ((B, steps, n), torch.bool),
        ("next", "state"): ((B, steps, 42), torch.float32),
    }
    for key in DONE_KEYS:
        expect[("next", key)] = ((B, steps, 1), torch.bool)
        expect[("next", "agents", key)] = ((B, steps, n, 1), torch.bool)
    for key, (shape, dtype) in expect.items():
        value = td.get(key)
        assert value.shape == shape and value.dtype == dtype, key
        if dtype == torch.float32:
            assert value.isfinite().all(), key


# -- done, crash and partial reset ------------------------------------------------------------
def test_crash_flags_done_and_partial_reset_leaves_the_others() -> None:
    B = 3
    env = qf.make_torchrl_env("paper", num_envs=B, **CRASHY)
    env.set_seed(0)
    td = env.reset()
    assert not td["done"].any() and not td["agents", "done"].any()
    assert (td["agents", "info", "crash_code"] == 0).all()
    act = torch.zeros(B, 3, 4)
    act[0] = torch.from_numpy(CRASH_ACTION)  # env 0 crashes, the others hover
    for _ in range(20):
        td["agents", "action"] = act.clone()
        out = env.step(td)["next"]
        if out["done"].any():
            break
        td = out
    else:
        pytest.fail("no crash in 20 steps of full thrust and roll")
    assert out["done"].reshape(-1).tolist() == [True, False, False]
    assert out["terminated"].reshape(-1).tolist() == [True, False, False]
    assert not out["truncated"].any()
    for key in DONE_KEYS[:2]:
        assert out["agents", key].reshape(B, 3).tolist() == [[True] * 3, [False] * 3, [False] * 3]
    codes = out["agents", "info", "crash_code"]
    assert codes[0].tolist() == [int(qf.CrashCode.TILT)] * 3 and (codes[1:] == 0).all()
    assert (out["agents", "reward"][0] <= -10.0).all()  # the crash penalty

    core = env.core
    x_before, t_before = core.state.x.copy(), core.state.t.copy()
    kept_obs = out["agents", "observation"][1:].clone()
    reset_td = out.clone()
    reset_td["_reset"] = out["done"].clone()
    reset_td["agents", "_reset"] = out["agents", "done"].clone()
    new = env.reset(reset_td)
    # The done env starts afresh, the others are untouched (state, observation, flags).
    assert core.state.t[0] == 0.0 and core.state.steps[0] == 0
    assert not new["done"].any() and not new["agents", "done"].any()
    assert (new["agents", "info", "crash_code"] == 0).all()
    np.testing.assert_array_equal(core.state.x[1:], x_before[1:])
    np.testing.assert_array_equal(core.state.t[1:], t_before[1:])
    assert torch.equal(new["agents", "observation"][1:], kept_obs)
    assert torch.equal(new["agents", "observation"], torch.from_numpy(core.observe()))
    assert torch.equal(new["state"], torch.from_numpy(core.global_state()))
    # The reset env's initial state is what a fresh env seeded 0 draws after its
    # first episode: the generator goes on from where the episode ended.
    assert not np.array_equal(core.state.x[0], x_before[0])


def test_partial_reset_by_the_env_level_mask_alone() -> None:
    """Only the env-level ``"_reset"`` (no per-agent mask): the envs it names are
    reset, the others keep their last step (truncated here) and their state."""
    env = qf.make_torchrl_env("paper", num_envs=3, max_cycles=2)
    env.set_seed(0)
    td = env.reset()
    for _ in range(2):
        td["agents", "action"] = torch.zeros(3, 3, 3)
        out = env.step(td)["next"]
        td = out
    assert out["truncated"].all() and out["done"].all() and not out["terminated"].any()
    assert out["agents", "truncated"].all()
    x_before = env.core.state.x.copy()
    reset_td = out.clone()
    reset_td["_reset"] = torch.tensor([[False], [True], [False]])
    new = env.reset(reset_td)
    assert new["done"].reshape(-1).tolist() == [True, False, True]
    assert new["agents", "done"][..., 0].tolist() == [[True] * 3, [False] * 3, [True] * 3]
    assert env.core.state.steps.tolist() == [2, 0, 2]
    np.testing.assert_array_equal(env.core.state.x[[0, 2]], x_before[[0, 2]])
    obs = new["agents", "observation"]
    assert torch.equal(obs[[0, 2]], out["agents", "observation"][[0, 2]])
    assert torch.equal(obs[1], torch.from_numpy(env.core.observe()[1]))


def test_nonfinite_blowup_is_finite_and_resets() -> None:
    """A plant that goes NaN: finite entries on its crash step, and partial resets of
    other envs while it waits for its own leave every entry finite."""
    env = qf.make_torchrl_env("paper", num_envs=3, max_cycles=3)
    env.set_seed(0)
    td = env.reset()
    env.core.state.x[0, 1, 0] = np.nan
    td["agents", "action"] = torch.zeros(3, 3, 3)
    out = env.step(td)["next"]
    assert out["terminated"].reshape(-1).tolist() == [True, False, False]
    assert (out["agents", "info", "crash_code"][0] == int(qf.CrashCode.NON_FINITE)).all()
    cap_f, cap_c = env.core.error_caps
    expect = np.float32(-(cap_f + cap_c) - 10.0)
    assert (out["agents", "reward"][0] == torch.tensor(expect)).all()
    for key in (("agents", "observation"), "state", ("agents", "reward")):
        assert out[key].isfinite().all(), key
    assert out["agents", "info", "formation_error"].isfinite().all()
    reset_td = out.clone()
    reset_td["_reset"] = torch.tensor([[False], [True], [False]])
    new = env.reset(reset_td)  # env 0 (NaN) is left as it is
    for key in (("agents", "observation"), "state", ("agents", "info", "formation_error")):
        assert new[key].isfinite().all(), key
    assert new["done"].reshape(-1).tolist() == [True, False, False]
    reset_td = new.clone()
    reset_td["_reset"] = new["done"].clone()
    new = env.reset(reset_td)
    assert not new["done"].any() and np.isfinite(env.core.state.x).all()


# -- seeding and equality with the core -------------------------------------------------------
@pytest.mark.parametrize("scenario", ["paper", "sensor_noise", "paper_gusts"])
def test_same_seed_same_rollout(scenario: str) -> None:
    def run(seed: int) -> Any:
        env = qf.make_torchrl_env(scenario, num_envs=3, **CRASHY)
        env.set_seed(seed)
        torch.manual_seed(0)  # the random actions (the action spec's rand())
        return env.rollout(25, break_when_any_done=False)

    a, b = run(3), run(3)
    assert (a == b).all()
    assert a["next", "done"].any()  # the rollout went through crashes and resets
    if scenario != "paper":  # the paper's start is deterministic
        assert not (run(4) == a).all()


@pytest.mark.parametrize("scenario", ["paper", "sensor_noise", "paper_gusts"])
def test_rollout_equals_the_core_bit_for_bit(scenario: str) -> None:
    """Same seed, same actions: every observation, reward, flag, state and info of a
    TorchRL rollout (through crashes, truncations and the partial resets that
    follow) is the core's, the core auto-reset as the vector envs do."""
    B, steps, seed = 3, 30, 5
    kwargs = {**CRASHY, "max_cycles": 12}
    actions = _actions(steps, B)
    env = qf.make_torchrl_env(scenario, num_envs=B, **kwargs)
    env.set_seed(seed)
    td = env.rollout(steps, policy=Replay(actions), break_when_any_done=False)

    core = qf.make_vec_core(scenario, B, **kwargs)
    obs = core.reset(seed=seed)
    ends = 0
    for k in range(steps):
        np.testing.assert_array_equal(td["agents", "observation"][:, k].numpy(), obs)
        state = core.global_state()
        np.testing.assert_array_equal(td["state"][:, k].numpy(), state)
        obs, rew, term, trunc, info = core.step(actions[k])
        nxt = td["next"][:, k]
        np.testing.assert_array_equal(nxt["agents", "observation"].numpy(), obs, err_msg=str(k))
        np.testing.assert_array_equal(nxt["state"].numpy(), core.global_state())
        np.testing.assert_array_equal(nxt["agents", "reward"][..., 0].numpy(), rew.astype("f4"))
        np.testing.assert_array_equal(nxt["terminated"][:, 0].numpy(), term)
        np.testing.assert_array_equal(nxt["truncated"][:, 0].numpy(), trunc)
        np.testing.assert_array_equal(nxt["done"][:, 0].numpy(), term | trunc)
        np.testing.assert_array_equal(nxt["agents", "done"][..., 0].numpy().T, [term | trunc] * 3)
        got = nxt["agents", "info"]
        np.testing.assert_array_equal(got["crash_code"].numpy().T, [info["crash_code"]] * 3)
        np.testing.assert_array_equal(
            got["formation_error"][:, 0].numpy(), info["formation_error"].astype("f4")
        )
        np.testing.assert_array_equal(got["saturated"].numpy(), info["saturated"])
        rows = np.flatnonzero(term | trunc)
        ends += rows.size
        if rows.size:
            core.reset_rows(rows)
            obs = obs.copy()
            obs[rows] = core.observe(rows)
    assert ends >= 4 and td["next", "terminated"].any() and td["next", "truncated"].any()


def test_env_k_is_the_parallel_env_seeded_seed_plus_k() -> None:
    from quadformation import formation_v0

    B, seed = 3, 11
    env = qf.make_torchrl_env("sensor_noise", num_envs=B)
    env.set_seed(seed)
    td = env.reset()
    for k in range(B):
        single = formation_v0.parallel_env(scenario="sensor_noise")
        obs, _ = single.reset(seed=seed + k)
        expect = np.stack([obs[a] for a in env.agent_names])
        np.testing.assert_array_equal(td["agents", "observation"][k].numpy(), expect)
        np.testing.assert_array_equal(td["state"][k].numpy(), single.state())


# -- clients ----------------------------------------------------------------------------------
def test_collector_runs_with_a_random_policy() -> None:
    Collector = _collector_class()
    B = 3
    env = qf.make_torchrl_env("paper", num_envs=B, **CRASHY)
    env.set_seed(0)
    collector = Collector(env, None, frames_per_batch=B * 10, total_frames=B * 60)
    done = crashes = frames = 0
    try:
        for batch in collector:
            assert batch.batch_size == torch.Size([B, 10])
            assert batch["next", "agents", "observation"].isfinite().all()
            assert batch["next", "agents", "reward"].isfinite().all()
            done += int(batch["next", "done"].sum())
            crashes += int((batch["next", "agents", "info", "crash_code"] == 2).any(-1).sum())
            frames += batch.numel()
            # A step after an env's end starts its next episode (reset by the collector).
            ended = batch["next", "done"][:, :-1, 0]
            assert (batch["agents", "info", "crash_code"][:, 1:][ended] == 0).all()
    finally:
        collector.shutdown()
    assert frames == B * 60 and done >= B and crashes >= B


def test_episode_transforms_restart_with_each_env() -> None:
    """RewardSum and StepCounter (the usual MARL transforms) restart per env on its reset."""
    from torchrl.envs import RewardSum, StepCounter, TransformedEnv

    base = qf.make_torchrl_env("paper", num_envs=3, **CRASHY)
    env = TransformedEnv(
        base, RewardSum(in_keys=[("agents", "reward")], out_keys=[("agents", "episode_reward")])
    )
    env.append_transform(StepCounter())
    check_env_specs(env)
    env.set_seed(0)
    td = env.rollout(40, break_when_any_done=False)
    count = td["next", "step_count"][..., 0]
    done = td["next", "done"][..., 0]
    assert done.any()
    assert (count[:, 1:][done[:, :-1]] == 1).all()  # the step after an end is a first step
    ret = td["next", "agents", "episode_reward"][..., 0]
    rew = td["next", "agents", "reward"][..., 0]
    assert torch.equal(ret[:, 1:][done[:, :-1]], rew[:, 1:][done[:, :-1]])


def test_actions_are_checked() -> None:
    env = qf.make_torchrl_env("paper", num_envs=2)
    td = env.reset()
    td["agents", "action"] = torch.full((2, 3, 3), 1.5)
    with pytest.raises(ValueError, match="outside the action box"):
        env.step(td)
    td["agents", "action"] = torch.full((2, 3, 3), float("nan"))
    with pytest.raises(ValueError, match="finite"):
        env.step(td)


def test_unknown_keyword_has_pythons_wording() -> None:
    with pytest.raises(
        TypeError, match=r"make_torchrl_env\(\) got an unexpected keyword argument 'frameskip'"
    ):
        qf.make_torchrl_env("paper", num_envs=2, frameskip=1)


def test_device_argument() -> None:
    env = qf.make_torchrl_env("paper", num_envs=2, device=torch.device("cpu"))
    assert env.device == torch.device("cpu")
    td = env.rollout(3)
    assert td["next", "agents", "observation"].device == torch.device("cpu")


def test_package_imports_without_torch_and_names_the_install() -> None:
    code = (
        "import sys\n"
        "sys.modules['torch'] = sys.modules['torchrl'] = sys.modules['tensordict'] = None\n"
        "import quadformation as qf\n"
        "assert 'quadformation.envs.torchrl' not in sys.modules\n"
        "try:\n"
        "    qf.make_torchrl_env()\n"
        "except ImportError as exc:\n"
        "    print(exc)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300
    )
    assert "pip install torchrl" in out.stdout, out.stdout + out.stderr
