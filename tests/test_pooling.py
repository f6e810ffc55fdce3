"""The pooled observation (``task.pooling``): the slots summed into the consensus
errors (or into two sums split by hops to the leader), the same for every
neighbour order and in-degree; its SB3 wrapper and a loaded policy that reads it."""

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
from quadformation.task.pooling import (
    SlotPooling,
    hops_to_leader,
    pool_slots,
    pooled_layout,
    upstream_slots,
)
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


@pytest.mark.parametrize(
    ("pooling", "meta"), [("sum", True), ("hop", "hop"), ("hop_normalised", "hop_normalised")]
)
def test_the_wrapper_pools_what_the_learner_sees_and_a_loaded_policy_does_the_same(
    pooling: str, meta: bool | str
) -> None:
    hold = 2
    train = qf.make_sb3_vec_env("paper", num_envs=2, max_cycles=5)
    train.seed(0)
    from quadformation.envs.pooling import PooledVecEnv

    learner = PooledVecEnv(HoldVecEnv(MemoryVecEnv(train, 5.0), hold), pooling)
    small = pooled_layout(train.core.layout, pooling).size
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
    # Each row's terminal observation is pooled as its own agent's (the hop view's
    # groups differ from agent to agent).
    slot0 = terminal[:, train.core.layout.neighbours + L.SLOT_MASK]
    want = [1] * 6 if pooling == "sum" else [0, 1, 1] * 2
    np.testing.assert_array_equal(slot0, want)
    assert all(learner.observation_space.contains(row) for row in seen_in_training[1])

    model = _Recorder()
    _evaluate(model, 5, 4, hold=hold, leak_seconds=5.0, pooled=meta)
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
    with pytest.raises(ValueError, match=r"m.json.*pooled_slots='yes', expected true, false or"):
        load_sb3(tmp_path / "m.zip", star, None)
    meta.write_text(json.dumps({"kind": "policy", "pooled_slots": "hop"}))  # 41 wide, not 33
    with pytest.raises(ValueError, match=r"shape \(33,\); scenario 'star_10' gives \(41,\) with"):
        load_sb3(tmp_path / "m.zip", star, None)


def test_hops_count_from_the_leader_links_along_heard_links() -> None:
    hops = {
        name: hops_to_leader(qf.make_vec_core(name, num_envs=1).scenario.topology).tolist()
        for name in ("paper", "heldout_chain10", "hexagon_ring", "heldout_star5_gusts")
    }
    assert hops == {
        "paper": [0, 1, 2],
        "heldout_chain10": [5, 4, 3, 2, 1, 0, 1, 2, 3, 4],
        "hexagon_ring": [0, 1, 2, 3, 2, 1],
        "heldout_star5_gusts": [0, 1, 1, 1, 1],
    }
    # A complete graph led from agent 0: agents 1 and 2 are as near as each other.
    full = qf.make_vec_core(
        {
            "name": "full",
            "n_agents": 3,
            "topology": {"kind": "complete", "leader": 0},
            "formation": {"kind": "line"},
            "initial": {"region": [[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]},
        },
        num_envs=1,
    ).scenario
    assert hops_to_leader(full.topology).tolist() == [0, 1, 1]
    assert full.topology.neighbors.tolist() == [[1, 2], [0, 2], [0, 1]]
    assert upstream_slots(full).tolist() == [[False, False], [True, False], [True, False]]
    # The ring's far agent hears two neighbours nearer the leader; its slots say so.
    ring = qf.make_vec_core("hexagon_ring", num_envs=1).scenario
    near = upstream_slots(ring)
    assert near[3].tolist() == [True, True] and near[0].tolist() == [False, False]


def test_the_hop_view_splits_the_sum_by_the_leader_side_and_ignores_the_numbering() -> None:
    core, obs = _stepped("paper", num_envs=2)
    lay, pool = core.layout, SlotPooling(core.scenario, core.layout, "hop")
    two = pool.pooled.split(pool(obs))["neighbours"]  # (6, 2, SLOT)
    one = pooled_layout(lay).split(pool_slots(obs, lay))["neighbours"][:, 0]
    err = slice(L.SLOT_POSITION, L.SLOT)
    np.testing.assert_allclose(two[:, 0, err] + two[:, 1, err], one[:, err], rtol=1e-6)
    # Agent 1 of the chain 0 - 1 - 2: slot 0 is agent 0 (nearer), slot 1 agent 2.
    slots = lay.split(obs)["neighbours"]
    np.testing.assert_array_equal(two[1::3, 0, err], slots[1::3, 0, err])
    np.testing.assert_array_equal(two[1::3, 1, err], slots[1::3, 1, err])
    # Agent 0 hears no one nearer; agent 2 hears agent 1, nearer, and no one else.
    assert two[0::3, 0, L.SLOT_MASK].tolist() == [0, 0] and np.all(two[0::3, 0] == 0)
    assert two[2::3, 1, L.SLOT_MASK].tolist() == [0, 0] and np.all(two[2::3, 1] == 0)
    # Renumbered (the same team and starts, agent j of the new numbering is agent
    # order[j] of the old), each agent's hop view is its old one: the slots it
    # sums change places, the sums do not.
    base, outward = [0, 1, 2, 3, 4], [2, 1, 3, 0, 4]
    raw, views = [], []
    for order in (base, outward):
        chain = qf.make_vec_core(_chain_spec(order), num_envs=1)
        rows = chain.reset(seed=0).reshape(chain.n_agents, -1)
        back = np.argsort(order)  # old agent i is new agent back[i]
        raw.append(rows[back])
        views.append(SlotPooling(chain.scenario, chain.layout, "hop")(rows)[back])
    assert not np.allclose(raw[1], raw[0], atol=1e-3)  # the per-slot view moved
    np.testing.assert_allclose(views[1], views[0], rtol=1e-6, atol=1e-6)


def test_the_normalised_hop_view_weighs_its_inputs_as_the_expert_does() -> None:
    """``hop_normalised``: the hop view's sums, and the leader errors times b_i,
    over the agent's heard weight b_i + Σ a_ik (2, 2 and 1 in the paper's chain,
    5 at the star's hub, 1 at its leaves); the rest is unchanged."""
    for name, totals in (("paper", [2, 2, 1]), ("heldout_star5_gusts", [5, 1, 1, 1, 1])):
        core, obs = _stepped(name, num_envs=1)
        hop = SlotPooling(core.scenario, core.layout, "hop")
        norm = SlotPooling(core.scenario, core.layout, "hop_normalised")
        a, b = hop(obs), norm(obs)
        assert a.shape == b.shape
        total = np.asarray(totals, np.float32)[:, None]
        start = hop.pooled.neighbours
        for slot in range(2):
            err = slice(start + slot * L.SLOT + L.SLOT_POSITION, start + (slot + 1) * L.SLOT)
            np.testing.assert_allclose(b[:, err], a[:, err] / total, rtol=1e-6)
        parts = hop.pooled.parts()
        lead = slice(parts["leader_error"].start, parts["leader_velocity"].stop)
        weight = a[:, parts["leader_weight"]]
        np.testing.assert_allclose(b[:, lead], a[:, lead] * weight / total, rtol=1e-6)
        assert np.any(a[:, lead] != 0) and np.any(weight != 1)  # the scaling was exercised
        rest = np.ones(a.shape[1], bool)
        rest[lead] = False
        for slot in range(2):
            rest[start + slot * L.SLOT + L.SLOT_POSITION : start + (slot + 1) * L.SLOT] = False
        np.testing.assert_array_equal(b[:, rest], a[:, rest])


def test_the_hop_view_refuses_a_switching_graph() -> None:
    core = qf.make_vec_core("faults_switching", num_envs=1)
    with pytest.raises(ValueError, match=r"'faults_switching': pooling by hops needs one .*has 3"):
        SlotPooling(core.scenario, core.layout, "hop")
    SlotPooling(core.scenario, core.layout, "sum")  # the one sum reads any graph
    with pytest.raises(
        ValueError, match=r"pooling='mean', expected one of \('sum', 'hop', 'hop_normalised'\)"
    ):
        SlotPooling(core.scenario, core.layout, "mean")


def _chain_spec(order: list[int]) -> dict:
    """A 5-agent chain led from its middle, no disturbance, fixed starts, with the
    agents numbered so that new agent j is agent ``order[j]`` of the base numbering."""
    n = len(order)
    a = np.zeros((n, n))
    for i in range(n - 1):
        a[i, i + 1] = a[i + 1, i] = 1.0
    b = np.zeros(n)
    b[2] = 1.0
    offsets = np.stack([np.arange(n) - 2.0, np.zeros(n), np.zeros(n)], axis=1)
    starts = np.random.default_rng(0).uniform(-3.0, 3.0, (n, 3))
    p = np.asarray(order)
    return {
        "name": "chain5",
        "n_agents": n,
        "time": {"duration": 1.0},
        "topology": {
            "kind": "adjacency",
            "adjacency": a[np.ix_(p, p)].tolist(),
            "leader_weights": b[p].tolist(),
        },
        "formation": {"offsets": offsets[p].tolist()},
        "reference": {"kind": "helix"},
        "initial": {"positions": starts[p].tolist()},
    }


def _fly(name: str, order: list[int]) -> np.ndarray:
    """The states (steps, n, 12) of ``name`` flying the chain numbered by ``order``,
    in the base numbering's agent order."""
    from quadformation.policies.sb3 import weights_path

    core = qf.make_vec_core(_chain_spec(order), num_envs=1)
    policy = load_sb3(weights_path(name), core, None)
    obs = core.reset(seed=0)
    states = []
    for _ in range(100):
        obs = core.step(policy.act(obs.reshape(core.n_agents, -1))[None])[0]
        states.append(core.state.x[0].copy())
    back = np.argsort(order)  # base agent i is new agent back[i]
    return np.stack(states)[:, back]


def _acts_along_the_expert(name: str, order: list[int]) -> np.ndarray:
    """The first-step actions (steps, n, 3) of ``name`` at each state of the
    expert's rollout on the chain numbered by ``order``, in the base numbering's
    agent order (the policy is reset before each, so each is a function of that
    state's observation alone)."""
    from quadformation.policies.sb3 import weights_path

    core = qf.make_vec_core(_chain_spec(order), num_envs=1)
    expert, learned = qf.ExpertPolicy(core), load_sb3(weights_path(name), core, None)
    obs = core.reset(seed=0).reshape(core.n_agents, -1)
    acts = []
    for _ in range(100):
        learned.reset()
        acts.append(learned.act(obs))
        obs = core.step(expert.act(obs)[None])[0].reshape(core.n_agents, -1)
    return np.stack(acts)[:, np.argsort(order)]


@pytest.mark.parametrize("name", ["residual-ppo", "ippo"])
def test_the_shipped_hop_models_act_the_same_on_a_renumbered_team(name: str) -> None:
    """On the same states (the expert flies both numberings to the same bits), the
    shipped residual's and ``ippo``'s actions are renumbered with the agents and
    change by no more than float32 rounding. Their hop view is the same bits in
    both numberings; the network's products move in the last bits with a row's
    place in the batch. A per-slot model (``ppo``) is the control: its actions
    change."""
    pytest.importorskip("stable_baselines3")
    base, outward = [0, 1, 2, 3, 4], [2, 1, 3, 0, 4]  # outward: from the leader on
    pooled = _acts_along_the_expert(name, base), _acts_along_the_expert(name, outward)
    assert np.abs(pooled[0]).max() > 0.1  # it acts
    np.testing.assert_allclose(pooled[1], pooled[0], rtol=0, atol=1e-6)
    slots = _acts_along_the_expert("ppo", base), _acts_along_the_expert("ppo", outward)
    assert np.abs(slots[1] - slots[0]).max() > 1e-2  # 4 orders above; here 29 % of the box


def test_the_pooled_residual_flies_a_renumbered_team_the_same_way() -> None:
    """Flown closed-loop, renumbering the agents renumbers the shipped residual's
    rollout: the positions stay within 1 mm for the 1 s (a hundredth of the 0.1 m
    by which the per-slot control, ``ppo``, must part). Not to the last bits: the
    expert's observer (20) steps d̂ by k2·h·sign(x − x̂), so the closed loop is
    discontinuous, and the network's float32 rounding (the test above) can move a
    sign change by one step; the two rollouts then differ by that step (here from
    0.28 s on, by up to 1e-4 m in position and 1e-2 rad/s in rate)."""
    pytest.importorskip("stable_baselines3")
    base, outward = [0, 1, 2, 3, 4], [2, 1, 3, 0, 4]  # outward: from the leader on
    pooled = _fly("residual-ppo", base), _fly("residual-ppo", outward)
    assert np.abs(pooled[0][-1, :, :3] - pooled[0][0, :, :3]).max() > 0.1  # it moved
    np.testing.assert_allclose(pooled[1][..., :3], pooled[0][..., :3], rtol=0, atol=1e-3)
    slots = _fly("ppo", base), _fly("ppo", outward)
    assert np.abs(slots[1] - slots[0])[..., :3].max() > 0.1  # 0.7 m apart within 1 s
