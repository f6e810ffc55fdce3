"""SB3 baselines: PPO smoke runs, the residual wrapper, a learning test, shipped weights."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

import quadformation as qf
from _scripts import ROOT, load_script
from quadformation.envs.residual import ResidualVecEnv
from quadformation.studies.benchmark import run_benchmark, weights_path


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


def test_held_residual_is_the_expert_plus_a_constant_for_hold_periods() -> None:
    hold, kw = 4, {"time": {"duration": 0.25}}  # 25 periods: the episode ends inside a hold
    res = ResidualVecEnv(qf.make_sb3_vec_env("paper", num_envs=2, **kw), scale=0.2, hold=hold)
    ref = qf.make_sb3_vec_env("paper", num_envs=2, **kw)
    res.seed(3)
    ref.seed(3)
    obs_r, obs_e = res.reset(), ref.reset()
    expert = qf.ExpertPolicy(ref)
    rng = np.random.default_rng(0)
    period = 0
    for _ in range(7):  # 28 periods
        pi = rng.uniform(-1, 1, (6, 3)).astype(np.float32)
        obs_r, rew_r, done_r, info_r = res.step(pi)
        total, ended, first = np.zeros(6), np.zeros(6, bool), None
        for _ in range(hold):
            obs_e, rew_e, done_e, info_e = ref.step(np.clip(expert.act(obs_e) + 0.2 * pi, -1, 1))
            if done_e.any():
                expert.reset(np.flatnonzero(done_e))
            period += 1
            total[~ended] += rew_e[~ended]
            if done_e.any() and first is None:
                first = info_e
            ended |= done_e
        np.testing.assert_array_equal(obs_r, obs_e)
        np.testing.assert_allclose(rew_r, total, rtol=1e-6)
        np.testing.assert_array_equal(done_r, ended)
        if ended.any():
            assert period == 28 and first is not None  # 25 is inside the 7th hold
            for r in range(6):
                np.testing.assert_array_equal(
                    info_r[r]["terminal_observation"], first[r]["terminal_observation"]
                )
                assert info_r[r]["TimeLimit.truncated"] is True
    assert ended.all()


def test_hold_repeats_the_action_and_sums_the_rewards() -> None:
    """HoldVecEnv (a learned-only policy's action repeat) is the env stepped ``hold``
    times with the same action, ended rows keeping their episode's sum."""
    from quadformation.envs.residual import HoldVecEnv

    kw = {"time": {"duration": 0.1}}  # 10 periods: the episode ends inside the 3rd hold
    held = HoldVecEnv(qf.make_sb3_vec_env("paper", num_envs=2, **kw), hold=4)
    ref = qf.make_sb3_vec_env("paper", num_envs=2, **kw)
    held.seed(5)
    ref.seed(5)
    held.reset()
    ref.reset()
    rng = np.random.default_rng(1)
    for step in range(3):
        a = rng.uniform(-0.1, 0.1, (6, 3)).astype(np.float32)
        obs_h, rew_h, done_h, _ = held.step(a)
        total, ended = np.zeros(6), np.zeros(6, bool)
        for _ in range(4):
            obs_e, rew_e, done_e, _ = ref.step(a)
            total[~ended] += rew_e[~ended]
            ended |= done_e
        np.testing.assert_array_equal(obs_h, obs_e)
        np.testing.assert_allclose(rew_h, total, rtol=1e-6)
        np.testing.assert_array_equal(done_h, ended)
        assert done_h.all() == (step == 2)
    for hold in (0, 1.5, False):
        with pytest.raises(ValueError, match=f"hold={hold!r}: must be an int >= 1"):
            HoldVecEnv(ref, hold=hold)
    with pytest.raises(ValueError, match=r"actions have shape \(6, 2\); expected \(6, 3\)"):
        held.step(np.zeros((6, 2), np.float32))


def test_the_feedforward_actor_also_reads_the_reference_acceleration() -> None:
    from quadformation.policies.learn import error_indices, policy_kwargs_for

    layout = qf.make_sb3_vec_env("paper", num_envs=1).core.layout
    leader, errors, _ = error_indices(layout)
    ref = layout.parts()["reference_accel"]
    with_ff = policy_kwargs_for(layout, feedforward=True)["indices"]
    assert with_ff["leader"] == [*range(ref.start, ref.stop), *leader]
    assert with_ff["errors"] == errors
    assert policy_kwargs_for(layout)["indices"]["leader"] == leader


def test_residual_rejects_bad_scale_and_nan() -> None:
    venv = qf.make_sb3_vec_env("paper", num_envs=1)
    with pytest.raises(ValueError, match="scale"):
        ResidualVecEnv(venv, scale=0.0)
    for hold in (0, 2.5, True):
        with pytest.raises(ValueError, match=f"hold={hold!r}"):
            ResidualVecEnv(venv, hold=hold)
    res = ResidualVecEnv(venv)
    res.reset()
    with pytest.raises(ValueError, match="finite"):
        res.step(np.full((3, 3), np.nan, np.float32))


def test_the_gate_is_the_observed_position_error_squared_over_the_radius() -> None:
    """error_gate reads the leader error and the heard neighbours' position errors
    (not their velocities, not a padded slot) and caps at 1."""
    from quadformation import _obs_layout as L
    from quadformation.policies import error_gate

    core = qf.make_vec_core("hexagon_ring", num_envs=1)  # a ring: two neighbours each
    lay = core.layout
    obs = np.zeros((3, lay.size), np.float32)
    lead = lay.parts()["leader_error"]
    slot0 = lay.neighbours + L.SLOT_POSITION
    obs[0, lead] = [0.03, 0.0, 0.04]  # 5 cm from the leader's slot
    obs[1, lay.neighbours + L.SLOT_MASK] = 1.0
    obs[1, slot0 : slot0 + 3] = [0.0, 0.06, 0.0]  # 6 cm from a heard neighbour
    obs[1, lay.neighbours + L.SLOT_VELOCITY] = 5.0  # velocities do not count
    obs[2, slot0 : slot0 + 3] = [1.0, 1.0, 1.0]  # a padded slot (mask 0) does not count
    np.testing.assert_allclose(error_gate(obs, lay, 0.1), [0.25, 0.36, 0.0], rtol=1e-6)
    np.testing.assert_array_equal(error_gate(obs, lay, 0.01), [1.0, 1.0, 0.0])


def test_a_gated_residual_fades_out_at_the_formation_and_acts_in_full_far_from_it() -> None:
    kw = {"time": {"duration": 1.0}}
    res = ResidualVecEnv(qf.make_sb3_vec_env("paper", num_envs=1, **kw), scale=0.2, gate_radius=0.5)
    ref = qf.make_sb3_vec_env("paper", num_envs=1, **kw)
    res.seed(1)
    ref.seed(1)
    obs_r, obs_e = res.reset(), ref.reset()
    expert = qf.ExpertPolicy(ref)
    pi = np.full((3, 3), 0.5, np.float32)
    gates = []
    for _ in range(20):
        gate = qf.policies.error_gate(obs_e, ref.core.layout, 0.5)
        gates.append(gate)
        obs_r, *_ = res.step(pi)
        obs_e, *_ = ref.step(np.clip(expert.act(obs_e) + 0.2 * gate[:, None] * pi, -1, 1))
        np.testing.assert_array_equal(obs_r, obs_e)
    assert np.all(np.concatenate(gates) == 1.0)  # the paper's start is metres away
    # At the formation, on the reference, the gate closes: the expert flies alone.
    from quadformation.policies import combine_residual

    zero_error = np.zeros_like(obs_e)
    gate = qf.policies.error_gate(zero_error, ref.core.layout, 0.5)
    assert np.all(gate == 0.0)
    base = np.full((3, 3), 0.1, np.float32)
    np.testing.assert_array_equal(combine_residual(base, pi, 0.2, gate), base)


def test_a_followers_only_residual_leaves_the_leader_linked_agents_to_the_expert(
    tmp_path: Path,
) -> None:
    """``followers_only``: the residual is multiplied by the follower mask (1 where
    b_i = 0), so in the paper's chain agent 0 (b_0 = 1) flies the expert exactly;
    a loaded model whose JSON says so does the same, and the key is checked."""
    from quadformation.policies import follower_mask
    from quadformation.policies.sb3 import read_model_metadata

    kw = {"time": {"duration": 1.0}}
    res = ResidualVecEnv(
        qf.make_sb3_vec_env("paper", num_envs=2, **kw), scale=0.2, followers_only=True
    )
    ref = qf.make_sb3_vec_env("paper", num_envs=2, **kw)
    res.seed(1)
    ref.seed(1)
    obs_r, obs_e = res.reset(), ref.reset()
    np.testing.assert_array_equal(follower_mask(obs_e, ref.core.layout), [0, 1, 1] * 2)
    expert = qf.ExpertPolicy(ref)
    pi = np.full((6, 3), 0.5, np.float32)
    mask = np.array([0, 1, 1] * 2, np.float32)[:, None]
    for _ in range(10):
        obs_r, *_ = res.step(pi)
        obs_e, *_ = ref.step(np.clip(expert.act(obs_e) + 0.2 * mask * pi, -1, 1))
        np.testing.assert_array_equal(obs_r, obs_e)
    with pytest.raises(ValueError, match=r"followers_only='yes': expected True or False"):
        ResidualVecEnv(ref, followers_only="yes")
    meta = tmp_path / "m.json"
    meta.write_text(json.dumps({"kind": "residual", "scale": 1.0, "followers_only": 1}))
    with pytest.raises(ValueError, match=r"m.json.*followers_only=1, expected true or false"):
        read_model_metadata(tmp_path / "m.zip")
    # A loaded model acts the same way: agent 0's action is the expert's own.
    from quadformation.policies.sb3 import load_sb3

    PPO("MlpPolicy", ref, n_steps=8, batch_size=8, seed=0, device="cpu").save(tmp_path / "m.zip")
    meta.write_text(json.dumps({"kind": "residual", "scale": 0.5, "followers_only": True}))
    core = qf.make_vec_core("paper", num_envs=1)
    rows = core.reset(seed=0).reshape(3, -1)
    got, base = load_sb3(tmp_path / "m.zip", core, None).act(rows), qf.ExpertPolicy(core).act(rows)
    np.testing.assert_array_equal(got[0], base[0])
    assert np.abs(got[1:] - base[1:]).max() > 1e-3


def test_gate_radius_is_checked_where_it_is_given(tmp_path: Path) -> None:
    from quadformation.policies.sb3 import read_model_metadata

    venv = qf.make_sb3_vec_env("paper", num_envs=1)
    for bad in (0.0, -1.0, float("nan"), "0.5", True):
        with pytest.raises(ValueError, match=r"gate_radius=.*expected None \(no gate\)"):
            ResidualVecEnv(venv, gate_radius=bad)
    meta = tmp_path / "m.json"
    meta.write_text(json.dumps({"kind": "residual", "scale": 1.0, "gate_radius": -0.2}))
    with pytest.raises(ValueError, match=r"m.json.*gate_radius=-0.2"):
        read_model_metadata(tmp_path / "m.zip")


def test_error_policy_is_zero_and_odd_in_the_errors(tmp_path: Path) -> None:
    from quadformation.policies.learn import ErrorResidualPolicy, error_indices, policy_kwargs_for

    venv = qf.make_sb3_vec_env("hexagon_ring", num_envs=2)
    layout = venv.core.layout
    model = PPO(
        ErrorResidualPolicy, venv, policy_kwargs=policy_kwargs_for(layout), n_steps=32,
        batch_size=64, n_epochs=1, seed=0, device="cpu",
    )  # fmt: skip
    assert np.all(model.predict(venv.reset(), deterministic=True)[0] == 0)  # starts as the expert
    with torch.no_grad():
        model.policy.action_net.weight.normal_(0.0, 0.3)
    venv.seed(1)
    obs = venv.reset()
    leader, errors, _ = error_indices(layout)
    err = np.zeros(obs.shape[1], bool)
    err[leader + errors] = True
    assert not err[layout.parts()["own_velocity"]].any()
    zeroed, flipped = obs.copy(), obs.copy()
    zeroed[:, err] = 0.0
    flipped[:, err] *= -1.0

    def mean(o: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return model.policy.get_distribution(model.policy.obs_to_tensor(o)[0]).mode().numpy()

    pi = mean(obs)
    assert np.abs(pi).max() > 1e-3  # the test below is not about a zero network
    np.testing.assert_array_equal(mean(zeroed), 0.0)
    np.testing.assert_allclose(mean(flipped), -pi, atol=1e-6)
    model.learn(64)
    model.save(tmp_path / "m.zip")
    again = PPO.load(tmp_path / "m.zip", device="cpu")
    assert type(again.policy) is ErrorResidualPolicy
    np.testing.assert_array_equal(
        again.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0]
    )


# A bandit with a known optimum, through the project's residual pipeline: one
# quadrotor hovering at its reference with a true mass 30 % above nominal, the
# expert without its disturbance observer as the base, and one residual held
# for the whole 0.5 s episode (hold = its 50 periods), so every learner step is
# one episode and one decision. The residual that holds the drone up is the
# mass error's share of gravity: u_z = 0.3·g, i.e. a normalised action of
# 0.3·g / (scale · 40 m/s²) = 0.294.
BANDIT_PERIODS = 50
BANDIT = {
    "name": "sag",
    "n_agents": 1,
    "topology": {"kind": "chain"},
    "formation": {"offsets": [[0.0, 0.0, 0.0]]},
    "reference": {"kind": "hover"},
    "initial": {"positions": [[0.0, 0.0, 0.0]]},
    "vehicle": {"mass_error": 0.3},
    "time": {"duration": BANDIT_PERIODS * 0.01},
}
BANDIT_SCALE = 0.25


def _bandit_env(n: int) -> ResidualVecEnv:
    venv = qf.make_sb3_vec_env(BANDIT, num_envs=n, inner_loop="ideal")
    return ResidualVecEnv(venv, scale=BANDIT_SCALE, base="expert-no-observer", hold=BANDIT_PERIODS)


def _bandit_optimum() -> float:
    """The best constant vertical residual, by a scan of the env's own reward."""
    env = _bandit_env(1)

    def value(a_z: float) -> float:
        env.reset()
        _, rew, done, _ = env.step(np.array([[0.0, 0.0, a_z]], np.float32))
        assert done[0]  # one decision per episode
        return float(rew[0])

    grid = np.round(np.arange(0.0, 0.6, 0.005), 4)
    return float(grid[int(np.argmax([value(a) for a in grid]))])


def test_ppo_finds_the_known_optimum_of_a_residual_bandit() -> None:
    best = _bandit_optimum()
    physics = 0.3 * 9.81 / (BANDIT_SCALE * qf.make_vec_core(BANDIT).actions.scale[0])
    assert abs(best - physics) <= 0.005  # the scan finds the known optimum
    for seed in (0, 1, 2):  # every seed, not one pinned seed that happens to learn
        venv = _bandit_env(8)
        model = PPO(
            "MlpPolicy", venv, n_steps=32, batch_size=256, n_epochs=10, gamma=0.0,
            learning_rate=3e-3, seed=seed, device="cpu",
            policy_kwargs={"log_std_init": -1.0, "net_arch": [16]},
        )  # fmt: skip
        model.learn(8 * 32 * 40)  # 40 updates of 256 one-decision episodes
        act, _ = model.predict(venv.reset(), deterministic=True)
        assert np.all(np.abs(act[:, :2]) < 0.02), (seed, act)
        assert np.all(np.abs(act[:, 2] - best) < 0.02), (seed, act, best)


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


def _training_script() -> Any:
    """``baselines/train_residual.py``, imported as a module."""
    return load_script(ROOT / "baselines" / "train_residual.py", "train_residual")


def test_the_training_script_writes_a_learned_only_model_the_benchmark_loads(
    tmp_path: Path,
) -> None:
    """``train_residual.py --scratch --policy error --hold N``: the learned-only
    recipe end to end, at toy size; the JSON records what the loader needs and
    the log has the error columns the training curves draw."""
    import csv

    from quadformation.policies.sb3 import load_sb3

    train = _training_script()
    out = tmp_path / "toy.zip"
    argv = [
        "--scratch", "--policy", "error", "--hold", "5", "--reward-shape", "bounded",
        "--error-scale", "2", "--reward-mode", "local", "--num-envs", "2",
        "--episode-seconds", "0.5", "--timesteps", "1024", "--n-steps", "64",
        "--batch-size", "128", "--epochs", "1", "--log-std-init", "-2.5", "--threads", "1",
        "--out", str(out),
    ]  # fmt: skip
    assert train.main(argv) == 0
    meta = json.loads(out.with_suffix(".json").read_text(encoding="utf-8"))
    assert meta["kind"] == "policy" and meta["hold"] == 5
    hp = meta["hyperparameters"]
    assert (hp["reward_shape"], hp["error_scale"], hp["policy"]) == ("bounded", 2.0, "error")
    with (tmp_path / "toy" / "progress.csv").open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    errors = [float(r["rollout/ep_final_formation_error"]) for r in rows]
    assert errors and all(e > 0 for e in errors)
    core = qf.make_vec_core("paper", num_envs=1)
    policy = load_sb3(out, core, None)
    assert policy.hold == 5 and policy.expert is None
    obs = core.reset(seed=0).reshape(3, -1)
    assert policy.act(obs).shape == (3, 3)


def test_the_training_script_ships_a_model_that_reads_its_memory(tmp_path: Path) -> None:
    """``--error-integral TAU --disturbance-estimate TAU_D``: the actor reads both
    features (its last 6 inputs), the JSON records them, and the loader rebuilds
    them from it."""
    from quadformation.policies.learn import policy_kwargs_for
    from quadformation.policies.sb3 import load_sb3

    core = qf.make_vec_core("paper", num_envs=1)
    size = core.layout.size
    leader = policy_kwargs_for(core.layout, feedforward=True, memory=6)["indices"]["leader"]
    assert leader[-6:] == [*range(size, size + 6)]
    train = _training_script()
    out = tmp_path / "toy.zip"
    argv = [
        "--scratch", "--policy", "error", "--hold", "2", "--reward-shape", "bounded",
        "--reward-mode", "local", "--num-envs", "2", "--episode-seconds", "0.3",
        "--timesteps", "256", "--n-steps", "32", "--batch-size", "64", "--epochs", "1",
        "--threads", "1", "--error-integral", "2.5", "--disturbance-estimate", "0.5",
        "--out", str(out),
    ]  # fmt: skip
    assert train.main(argv) == 0
    meta = json.loads(out.with_suffix(".json").read_text(encoding="utf-8"))
    assert meta["error_integral"] == {"leak_seconds": 2.5}
    assert meta["disturbance_estimate"] == {"filter_seconds": 0.5}
    policy = load_sb3(out, core, None)
    assert policy.memory is not None
    assert [type(f).__name__ for f in policy.memory.features] == [
        "ErrorIntegral", "DisturbanceEstimate"
    ]  # fmt: skip
    assert policy.model.observation_space.shape == (size + 6,)
    with pytest.raises(SystemExit, match="--error-integral applies with --scratch only"):
        train.main(["--error-integral", "5", "--out", str(tmp_path / "r.zip")])
    with pytest.raises(SystemExit, match=r"--disturbance-estimate=-1.0: must be finite and >= 0"):
        train.main(["--scratch", "--disturbance-estimate", "-1", "--out", str(tmp_path / "r.zip")])
    with pytest.raises(SystemExit, match=r"--threads=0: must be >= 1"):
        train.main(["--threads", "0", "--out", str(tmp_path / "r.zip")])


# A training run of the script small enough for a test: 2 envs, 256 learner steps.
_TOY_RUN = [
    "--num-envs", "2", "--episode-seconds", "0.3", "--timesteps", "256", "--n-steps", "32",
    "--batch-size", "64", "--epochs", "1", "--threads", "1",
]  # fmt: skip


@pytest.mark.parametrize(("flag", "meta_value"), [([], True), (["hop"], "hop")])
def test_the_training_script_ships_a_pooled_residual_that_runs_on_any_graph(
    tmp_path: Path, flag: list[str], meta_value: bool | str
) -> None:
    """``--pooled`` (one slot) and ``--pooled hop`` (two, split by hops to the
    leader): the learner sees the pooled view (its width whatever the graph),
    the JSON says which, and the loader runs the model on a star it was not
    trained on, the residual on top of the expert."""
    from quadformation.policies.sb3 import load_sb3
    from quadformation.task.pooling import pooled_layout

    train = _training_script()
    out = tmp_path / "toy.zip"
    argv = ["--pooled", *flag, *_TOY_RUN, "--out", str(out)]
    assert train.main(argv) == 0
    meta = json.loads(out.with_suffix(".json").read_text(encoding="utf-8"))
    assert meta["pooled_slots"] == meta_value and meta["kind"] == "residual"
    star = qf.make_vec_core("star_10", num_envs=1)
    policy = load_sb3(out, star, None)
    assert policy.pooled == meta_value and policy.expert is not None
    width = pooled_layout(star.layout, "hop" if flag else "sum").size
    assert policy.model.observation_space.shape == (width,)
    rows = star.reset(seed=0).reshape(star.n_agents, -1)
    assert policy.act(rows).shape == (star.n_agents, 3)


def test_the_training_script_records_a_layered_base_and_the_loader_rebuilds_it(
    tmp_path: Path,
) -> None:
    """``--base expert-observer-layer``: the residual trains on the expert with the
    boundary layer in observer (20); the JSON records it (``base_observer_layer``)
    and the loader's base expert has it, acting as that analytic policy does."""
    from quadformation.policies import make_policy
    from quadformation.policies.analytic import OBSERVER_LAYER
    from quadformation.policies.sb3 import load_sb3

    train = _training_script()
    out = tmp_path / "layered.zip"
    argv = ["--base", "expert-observer-layer", *_TOY_RUN, "--out", str(out)]
    assert train.main(argv) == 0
    meta = json.loads(out.with_suffix(".json").read_text(encoding="utf-8"))
    assert meta["base_observer_layer"] == OBSERVER_LAYER and meta["base_gains"] == "default"
    core = qf.make_vec_core("paper", num_envs=1)
    policy = load_sb3(out, core, None)
    assert policy.expert is not None
    assert policy.expert._expert.gains.position_observer_layer == OBSERVER_LAYER
    layered = make_policy("expert-observer-layer", core)
    assert policy.expert._expert.gains == layered._expert.gains
    # A bad value is refused, by name.
    meta["base_observer_layer"] = -1.0
    out.with_suffix(".json").write_text(json.dumps(meta), encoding="utf-8")
    with pytest.raises(ValueError, match=r"layered.json: base_observer_layer: .*-1.0"):
        load_sb3(out, core, None)
    with pytest.raises(SystemExit, match="--base applies to the residual only"):
        train.main(["--scratch", "--base", "expert-observer-layer", "--out", str(out)])


def test_the_training_script_saves_checkpoints_the_benchmark_loads(tmp_path: Path) -> None:
    """``--checkpoint-every N``: the model as it stood each time the learner passed
    another N steps × rows (here 6 rows a step, 2 envs of 3 agents, and an update
    every 96), each with its JSON, loadable as the final model is; the final one is
    saved once, as before."""
    import torch

    from quadformation.policies.sb3 import load_sb3

    train = _training_script()
    out = tmp_path / "toy.zip"
    argv = [
        "--scenario", "paper", "--num-envs", "2", "--episode-seconds", "0.3",
        "--timesteps", "256", "--n-steps", "16", "--batch-size", "48", "--epochs", "1",
        "--threads", "1", "--checkpoint-every", "64", "--out", str(out),
    ]  # fmt: skip
    assert train.main(argv) == 0
    saved = sorted(p.name for p in tmp_path.glob("toy*.zip"))
    assert saved == ["toy.zip", "toy_step132.zip", "toy_step192.zip", "toy_step66.zip"]
    core = qf.make_vec_core("paper", num_envs=1)
    actors = {}
    for name in ("toy_step66", "toy_step132", "toy_step192", "toy"):
        meta = json.loads((tmp_path / f"{name}.json").read_text(encoding="utf-8"))
        assert meta["timesteps"] == (256 if name == "toy" else int(name.split("step")[1]))
        assert meta.get("checkpoint_of") == (None if name == "toy" else "toy.zip")
        policy = load_sb3(tmp_path / f"{name}.zip", core, None)
        actors[name] = torch.nn.utils.parameters_to_vector(policy.model.policy.parameters())
    # Each is the model of its time: 66 before the first update, 132 and 192 after
    # it (192 ends the second rollout, before its update), the final after three.
    assert not torch.equal(actors["toy_step66"], actors["toy_step132"])
    assert torch.equal(actors["toy_step132"], actors["toy_step192"])
    assert not torch.equal(actors["toy_step192"], actors["toy"])
    with pytest.raises(SystemExit, match=r"--checkpoint-every=-1: must be >= 0"):
        train.main(["--checkpoint-every", "-1", "--out", str(tmp_path / "r.zip")])
