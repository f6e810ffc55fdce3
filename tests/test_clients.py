"""Every client's own wrapper through an episode that crashes (issue 19).

PettingZoo, Gymnasium (single env, ``make_vec``, vector wrappers) and SB3 run
in the main environment. TorchRL and RLlib are not installed there: their tests
skip unless the package is importable (see the report of the venvs they were
run in).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from pettingzoo.test import api_test, parallel_api_test

import quadformation as qf
from quadformation import formation_v0
from quadformation.envs.gym_env import CentralizedFormationEnv
from quadformation.envs.vector import FormationVectorEnv

# Random thrust/torque actions tilt the paper team past 85° in 16 to 18 steps
# (seeds 0-2); full thrust and full roll torque in 8. One second is 100 steps.
CRASHY = {"action_mode": "thrust_torque", "time": {"duration": 1.0}}
CRASH_ACTION = np.array([1.0, 1.0, 0.0, 0.0], np.float32)
HOVERISH = np.zeros(4, np.float32)
PZ_INFO_KEYS = {
    "formation_error",
    "centroid_error",
    "position_disturbance",
    "attitude_disturbance",
    "saturated",
    "crash_code",
}
GYM_INFO_KEYS = {"formation_error", "centroid_error", "crash_code", "saturated"}


def _signature(info: dict[str, Any]) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Key -> (dtype, shape) of an info dict whose values must all be numpy numbers."""
    out = {}
    for key, value in info.items():
        assert isinstance(value, np.ndarray | np.generic), (key, type(value))
        assert value.dtype.kind in "biuf", (key, value.dtype)
        assert np.all(np.isfinite(value)), (key, value)
        out[key] = (str(value.dtype), np.shape(value))
    return out


# -- the crash lookup ---------------------------------------------------------------------------
def test_crash_codes_and_names() -> None:
    assert [int(c) for c in qf.CrashCode] == [0, 1, 2, 3, 4, 5]
    assert qf.CRASH_REASONS == ("", "non_finite", "tilt", "out_of_bounds", "ground", "collision")
    assert qf.CrashCode(3).reason == "out_of_bounds" and qf.CrashCode.NONE.reason == ""
    from quadformation.codes import crash_reason

    assert crash_reason(np.int64(2)) == "tilt"
    with pytest.raises(ValueError, match="crash code 9"):
        crash_reason(9)


# -- PettingZoo ---------------------------------------------------------------------------------
def test_pettingzoo_api_tests_through_crashes() -> None:
    parallel_api_test(formation_v0.parallel_env(**CRASHY), num_cycles=100)
    api_test(formation_v0.env(**CRASHY), num_cycles=100)


def test_parallel_infos_same_keys_and_dtypes_from_reset_through_a_crash() -> None:
    env = formation_v0.parallel_env(**CRASHY)
    _, infos = env.reset(seed=0)
    first = _signature(infos["drone_0"])
    assert set(first) == PZ_INFO_KEYS
    assert infos["drone_0"]["crash_code"] == 0
    steps = 0
    while env.agents:
        _, rew, term, _, infos = env.step({a: CRASH_ACTION for a in env.agents})
        steps += 1
        for a in infos:
            assert _signature(infos[a]) == first
        assert all(np.isfinite(r) for r in rew.values())
    assert all(term.values()) and steps < 20
    assert infos["drone_1"]["crash_code"] == qf.CrashCode.TILT


def test_aec_infos_same_keys_through_a_crash() -> None:
    aec = formation_v0.env(**CRASHY)
    aec.reset(seed=0)
    first = _signature(aec.infos["drone_0"])
    codes = []
    for _agent in aec.agent_iter(max_iter=300):
        _, _, term, trunc, info = aec.last()
        assert _signature(info) == first
        codes.append(int(info["crash_code"]))
        aec.step(None if term or trunc else CRASH_ACTION)
    assert qf.CrashCode.TILT in codes


# -- Gymnasium ----------------------------------------------------------------------------------
def test_gym_view_infos_numpy_from_reset_through_a_crash() -> None:
    env = gymnasium.make(qf.FORMATION_V0, **CRASHY)
    _, info = env.reset(seed=0)
    first = _signature(info)
    assert set(first) == GYM_INFO_KEYS
    action = np.tile(CRASH_ACTION, 3)
    for _ in range(50):
        _, rew, term, trunc, info = env.step(action)
        assert _signature(info) == first and np.isfinite(rew)
        if term or trunc:
            break
    assert term and info["crash_code"] == qf.CrashCode.TILT
    with pytest.raises(RuntimeError, match="call reset"):
        env.unwrapped.step(action)


@pytest.mark.parametrize(
    "make",
    [
        lambda: formation_v0.parallel_env(frameskip=1),
        lambda: formation_v0.env(frameskip=1),
        lambda: gymnasium.make(qf.FORMATION_V0, frameskip=1),
        lambda: gymnasium.make_vec(qf.FORMATION_V0, num_envs=2, frameskip=1),
        lambda: qf.make_vec_core("paper", num_envs=2, frameskip=1),
    ],
)
def test_unknown_keyword_has_pythons_wording(make: Any) -> None:
    # TorchRL's GymEnv retries without frameskip on exactly this wording.
    with pytest.raises(TypeError, match=r"\(\) got an unexpected keyword argument 'frameskip'"):
        make()


def test_make_vec_defaults_to_next_step_and_takes_vector_wrappers() -> None:
    vec = gymnasium.make_vec(qf.FORMATION_V0, num_envs=3, **CRASHY)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    wrapped = gymnasium.wrappers.vector.NormalizeObservation(vec)
    wrapped = gymnasium.wrappers.vector.RecordEpisodeStatistics(wrapped)
    obs, info = wrapped.reset(seed=0)
    first = {k: (v.dtype, v.shape) for k, v in info.items()}
    rng = np.random.default_rng(0)
    ended = np.zeros(3, dtype=bool)
    for _ in range(40):
        acts = rng.uniform(-1, 1, size=(3, 12)).astype(np.float32)
        obs, rew, term, _, info = wrapped.step(acts)
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
        stats = ("episode", "_episode")  # RecordEpisodeStatistics' own, on done envs
        assert {k: (v.dtype, v.shape) for k, v in info.items() if k not in stats} == first
        ended |= term
    assert ended.all()  # every env crashed (tilt) at least once, then auto-reset


def _vector_pair(mode: AutoresetMode, **kwargs: Any) -> tuple[Any, Any]:
    ours = FormationVectorEnv(num_envs=3, autoreset_mode=mode, **kwargs)
    ref = SyncVectorEnv(
        [lambda: CentralizedFormationEnv(**kwargs) for _ in range(3)], autoreset_mode=mode
    )
    return ours, ref


def _assert_same_infos(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], dict):
            _assert_same_infos(a[key], b[key])
        elif a[key].dtype == object:
            for x, y in zip(a[key], b[key], strict=True):
                assert (x is None and y is None) or np.array_equal(x, y), key
        else:
            assert a[key].dtype == b[key].dtype, key
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.parametrize(
    ("mode", "scenario"),
    [
        (AutoresetMode.NEXT_STEP, "paper"),
        (AutoresetMode.SAME_STEP, "paper"),
        # random draws at reset, at every step (noise, gusts): the generators of the
        # envs that auto-reset must be where a single env's would be
        (AutoresetMode.NEXT_STEP, "sensor_noise"),
        (AutoresetMode.NEXT_STEP, "paper_gusts"),
        (AutoresetMode.NEXT_STEP, "randomized_params"),
    ],
)
def test_vector_env_is_sync_vector_env_of_the_gym_view(mode: AutoresetMode, scenario: str) -> None:
    """Env 0 crashes after about 8 steps, env 1 later, env 2 truncates at max_cycles = 12."""
    kwargs = {**CRASHY, "max_cycles": 12, "scenario": scenario}
    ours, ref = _vector_pair(mode, **kwargs)
    assert ours.metadata["autoreset_mode"] == mode
    o1, i1 = ours.reset(seed=7)
    o2, i2 = ref.reset(seed=7)
    np.testing.assert_array_equal(o1, o2)
    _assert_same_infos(i1, i2)
    crash = np.tile(CRASH_ACTION, 3)
    seen = {"term": 0, "trunc": 0}
    for k in range(30):
        acts = np.stack(
            [crash, crash if k % 2 else np.tile(HOVERISH, 3), np.tile(HOVERISH, 3)]
        ).astype(np.float32)
        r1, r2 = ours.step(acts), ref.step(acts)
        for x, y, what in zip(r1[:4], r2[:4], ("obs", "reward", "term", "trunc"), strict=True):
            assert x.dtype == y.dtype, (k, what)
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}: {what}")
        _assert_same_infos(r1[4], r2[4])
        seen["term"] += int(r1[2].sum())
        seen["trunc"] += int(r1[3].sum())
    assert seen["term"] >= 2 and seen["trunc"] >= 1


def test_vector_env_rejects_unsupported_autoreset_mode() -> None:
    with pytest.raises(ValueError, match="autoreset_mode"):
        FormationVectorEnv(num_envs=2, autoreset_mode=AutoresetMode.DISABLED)
    env = FormationVectorEnv(num_envs=2, autoreset_mode="SameStep")
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert FormationVectorEnv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


# -- SB3 ----------------------------------------------------------------------------------------
def test_sb3_vecenv_checks_through_a_crash() -> None:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    raw = qf.make_sb3_vec_env("paper", num_envs=2, **CRASHY)
    raw.seed(0)
    obs = raw.reset()
    assert raw.reset_infos == [{"crash_code": 0}] * 6
    assert raw.observation_space.contains(obs[0])
    venv = VecNormalize(VecMonitor(raw), norm_reward=True)
    venv.reset()
    act = np.tile(CRASH_ACTION, (6, 1))
    act[3:] = HOVERISH  # env 1 hovers
    keys = {"TimeLimit.truncated", "crash_code"}
    # The rows of an env that ended: SB3's terminal_observation, VecMonitor's episode
    # and the terminal step's errors.
    terminal = {"terminal_observation", "episode", "formation_error", "centroid_error"}
    episodes = 0
    for _ in range(120):
        obs, rew, dones, infos = venv.step(act)
        assert obs.shape == (6, raw.observation_space.shape[0]) and np.all(np.isfinite(obs))
        assert rew.shape == (6,) and np.all(np.isfinite(rew)) and dones.dtype == bool
        for r, info in enumerate(infos):
            assert set(info) == keys | (terminal if dones[r] else set()), (r, set(info))
            numbers = keys | {"formation_error", "centroid_error"}
            assert all(np.isfinite(v) for k, v in info.items() if k in numbers)
            if dones[r]:
                assert info["terminal_observation"].shape == raw.observation_space.shape
                crashed = info["crash_code"] == qf.CrashCode.TILT
                assert info["TimeLimit.truncated"] is (not crashed)
        episodes += int(dones.sum())
    assert episodes >= 6 * 2


def test_nonfinite_blowup_gives_finite_terminal_reward_and_infos() -> None:
    """A plant that goes NaN ends with the crash penalty and capped errors, in every adapter."""
    pytest.importorskip("stable_baselines3")
    penalty = 10.0
    env = formation_v0.parallel_env()
    env.reset(seed=0)
    cap_f, cap_c = env.core.error_caps
    assert np.isfinite(cap_f) and np.isfinite(cap_c) and cap_c >= 100.0
    env.core.state.x[0, 1, 0] = np.nan
    _, rew, term, _, infos = env.step({a: np.zeros(3, np.float32) for a in env.agents})
    assert all(term.values())
    expect = -(cap_f + cap_c) - penalty
    assert all(r == expect for r in rew.values())
    for info in infos.values():
        assert info["crash_code"] == qf.CrashCode.NON_FINITE
        assert info["formation_error"] == cap_f and info["centroid_error"] == cap_c
        _signature(info)  # every value finite

    local = formation_v0.parallel_env(reward_mode="local")
    local.reset(seed=0)
    local.core.state.x[0, 2, 4] = np.inf
    _, rew, *_ = local.step({a: np.zeros(3, np.float32) for a in local.agents})
    assert all(np.isfinite(r) and r <= -penalty for r in rew.values())

    gym_env = gymnasium.make(qf.FORMATION_V0).unwrapped
    gym_env.reset(seed=0)
    gym_env.core.state.x[0, 0, 6] = np.nan
    _, r, term, _, info = gym_env.step(np.zeros(9, np.float32))
    assert term and r == pytest.approx(expect, rel=1e-12)
    assert info["crash_code"] == qf.CrashCode.NON_FINITE
    _signature(info)

    vec = gymnasium.make_vec(qf.FORMATION_V0, num_envs=2)
    vec.reset(seed=0)
    vec.unwrapped.core.state.x[1, 0, 0] = np.nan
    _, r, term, _, info = vec.step(np.zeros((2, 9), np.float32))
    assert term.tolist() == [False, True] and np.all(np.isfinite(r))
    assert r[1] == pytest.approx(expect, rel=1e-12)
    assert info["crash_code"].tolist() == [0, 1]
    assert all(np.all(np.isfinite(v)) for v in info.values())

    sb3 = qf.make_sb3_vec_env("paper", num_envs=2)
    sb3.seed(0)
    sb3.reset()
    sb3.core.state.x[0, 0, 0] = np.nan
    _, r, dones, infos = sb3.step(np.zeros((6, 3), np.float32))
    assert dones.tolist() == [True] * 3 + [False] * 3 and np.all(np.isfinite(r))
    assert np.float32(expect) == r[0] and infos[0]["crash_code"] == qf.CrashCode.NON_FINITE
    assert np.isfinite(infos[0]["formation_error"])


def test_sb3_ppo_stays_finite_through_blowups() -> None:
    """The issue's failure: a NaN terminal reward turned PPO's weights into NaN."""
    pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class BlowUp(VecEnvWrapper):
        """Makes env 0's plant NaN every 7th step."""

        def __init__(self, venv: Any) -> None:
            super().__init__(venv)
            self.k = 0

        def reset(self) -> np.ndarray:
            return self.venv.reset()

        def step_wait(self) -> Any:
            return self.venv.step_wait()

        def step_async(self, actions: np.ndarray) -> None:
            self.k += 1
            if self.k % 7 == 0:
                self.venv.core.state.x[0, 0, 3] = np.nan
            self.venv.step_async(actions)

    raw = qf.make_sb3_vec_env("paper", num_envs=2, time={"duration": 0.3})
    model = PPO("MlpPolicy", BlowUp(raw), n_steps=16, batch_size=32, n_epochs=2, seed=0)
    model.learn(total_timesteps=192)
    assert all(bool(p.isfinite().all()) for p in model.policy.parameters())


# -- TorchRL (installed in its own venv) --------------------------------------------------------
@pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested using:UserWarning")
def test_torchrl_pettingzoo_wrapper_rolls_through_crashes() -> None:
    pytest.importorskip("torchrl")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    for use_mask in (False, True):
        env = PettingZooWrapper(
            env=formation_v0.parallel_env(**CRASHY), use_mask=use_mask, return_state=True
        )
        env.set_seed(0)
        td = env.rollout(60, break_when_any_done=False)
        done = td["next", "done"].reshape(-1)
        assert done.any(), "no crash in 60 random steps"
        group = next(iter(env.group_map))  # "drone": the agents share a name prefix
        agents = td["next", group]
        codes = agents["info", "crash_code"]
        assert (codes == int(qf.CrashCode.TILT)).any()
        for key in ("reward", "observation"):
            assert agents[key].isfinite().all()
        assert agents["info", "formation_error"].isfinite().all()


def test_torchrl_gym_env_rolls_through_crashes() -> None:
    pytest.importorskip("torchrl")
    from torchrl.envs.libs.gym import GymEnv

    env = GymEnv(qf.FORMATION_V0, **CRASHY)  # passes frameskip first, then retries without
    env = env.auto_register_info_dict()  # every info entry read as a tensor, reset included
    env.set_seed(0)
    td = env.rollout(60, break_when_any_done=False)
    assert td["next", "done"].any()
    assert (td["next", "crash_code"] == int(qf.CrashCode.TILT)).any()
    assert td["next", "reward"].isfinite().all()
    assert td["next", "formation_error"].isfinite().all()


# -- RLlib (installed in its own venv) ----------------------------------------------------------
def test_rllib_parallel_pettingzoo_env_through_a_crash() -> None:
    pytest.importorskip("ray.rllib")
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    env = ParallelPettingZooEnv(formation_v0.parallel_env(**CRASHY))
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(infos) == {"drone_0", "drone_1", "drone_2"}
    for _ in range(30):
        obs, rew, term, trunc, infos = env.step({a: CRASH_ACTION for a in obs})
        assert all(np.isfinite(r) for r in rew.values())
        if term["__all__"] or trunc["__all__"]:
            break
    assert term["__all__"] and infos["drone_0"]["crash_code"] == qf.CrashCode.TILT
    obs, infos = env.reset(seed=1)
    assert infos["drone_0"]["crash_code"] == 0
