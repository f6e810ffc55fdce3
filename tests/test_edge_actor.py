"""The edge actor (``policies.learn.EdgeMlpExtractor``): one MLP on each neighbour
slot's errors, summed. On an undirected graph its mean residuals sum to zero over
the team; it runs on any in-degree; the loader and the training script carry it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import quadformation as qf

pytest.importorskip("stable_baselines3")
import torch as th
from stable_baselines3 import PPO

from quadformation.policies.learn import (
    EdgeMlpExtractor,
    ErrorResidualPolicy,
    edge_mean,
    edge_slot_errors,
    policy_kwargs_for,
)
from quadformation.policies.sb3 import load_sb3
from test_baselines import _training_script


def _model(edge: bool, seed: int = 0, edge_leader: bool = False) -> PPO:
    """An error-actor PPO on ``paper`` (in-degree 2) with random, non-zero weights."""
    venv = qf.make_sb3_vec_env("paper", num_envs=2)
    kwargs = policy_kwargs_for(venv.core.layout, edge=edge, edge_leader=edge_leader)
    model = PPO(ErrorResidualPolicy, venv, policy_kwargs=kwargs, n_steps=8, batch_size=8)
    th.manual_seed(seed)  # every weight of the actor random (SB3 starts biases at 0)
    actor = [model.policy.mlp_extractor.policy_net, model.policy.action_net]
    if edge_leader:
        actor.append(model.policy.mlp_extractor.leader_net)
    for p in (p for net in actor for p in net.parameters()):
        th.nn.init.normal_(p, std=1.0)
    return model


def _disturbed(scenario: str, num_envs: int = 4) -> tuple[qf.FormationCore, np.ndarray]:
    """A core whose agents are a metre or so off their slots, and its observation rows."""
    core = qf.make_vec_core(scenario, num_envs=num_envs)
    core.reset(seed=1)
    rng = np.random.default_rng(0)
    core.state.x[..., :6] += rng.normal(0.0, 1.0, core.state.x[..., :6].shape)
    return core, core.observe().reshape(num_envs * core.n_agents, -1)


def _team_sums(model: PPO, scenario: str) -> tuple[float, float]:
    core, obs = _disturbed(scenario)
    if isinstance(model.policy.mlp_extractor, EdgeMlpExtractor):
        mu = edge_mean(model.policy, edge_slot_errors(obs, core.layout))
    else:  # the error actor reads the training layout only: paper's
        mu = model.policy.get_distribution(th.as_tensor(obs)).distribution.mean.detach().numpy()
    mu = mu.reshape(core.batch, core.n_agents, -1)
    return float(np.abs(mu.sum(axis=1)).max()), float(np.abs(mu).max())


@pytest.mark.parametrize("scenario", ["paper", "heldout_star5_gusts", "heldout_chain10"])
def test_the_edge_actors_residuals_sum_to_zero_over_a_team(scenario: str) -> None:
    # Every shipped graph is undirected: a_ij = a_ji, and an edge's relative errors
    # are opposite at its two ends, so the odd per-slot terms cancel in the sum.
    assert not qf.load_scenario(scenario).topology.directed
    total, size = _team_sums(_model(edge=True), scenario)
    assert size > 1.0  # the residuals themselves are not small
    assert total < 1e-5 * size  # float32 rounding of the sums only


def test_the_error_actor_does_not_sum_to_zero() -> None:
    # The control: the same check fails for the per-slot error actor (it reads the
    # leader error and each slot through one joint MLP).
    total, size = _team_sums(_model(edge=False), "paper")
    assert total > 1e-2 * size


def test_the_edge_actor_is_the_training_forward_for_any_slot_count_and_order() -> None:
    model = _model(edge=True)
    core, obs = _disturbed("paper")
    slots = edge_slot_errors(obs, core.layout)
    assert slots.shape == (obs.shape[0], 2, 6)
    trained = model.policy.get_distribution(th.as_tensor(obs)).distribution.mean
    mu = edge_mean(model.policy, slots)
    np.testing.assert_array_equal(mu, trained.detach().numpy())
    # Silent slots (mask 0) add nothing, and the slots' order does not matter.
    padded = np.concatenate([slots[:, ::-1], np.zeros_like(slots)], axis=1)
    np.testing.assert_allclose(edge_mean(model.policy, padded), mu, rtol=0, atol=1e-6)
    with pytest.raises(TypeError, match="not an edge actor"):
        edge_mean(_model(edge=False).policy, slots)
    with pytest.raises(ValueError, match="no feedforward or memory"):
        policy_kwargs_for(core.layout, edge=True, memory=6)


def test_an_edge_model_runs_on_any_in_degree_and_its_metadata_is_checked(tmp_path: Path) -> None:
    _model(edge=True).save(tmp_path / "m.zip")
    meta = tmp_path / "m.json"
    spec = {"kind": "residual", "scale": 0.75, "gate_radius": 0.5, "actor": "edge"}
    meta.write_text(json.dumps(spec))
    star, obs = _disturbed("heldout_star5_gusts", num_envs=1)  # the hub hears 4
    policy = load_sb3(tmp_path / "m.zip", star, None)
    assert policy.edge
    assert policy.act(obs).shape == (star.n_agents, 3)
    # π is the edge actor's mean on this graph's slots, clipped to the box
    want = np.clip(edge_mean(policy.model.policy, edge_slot_errors(obs, star.layout)), -1, 1)
    policy.reset()
    np.testing.assert_array_equal(policy._policy(obs), want)
    meta.write_text(json.dumps({**spec, "actor": "edges"}))
    with pytest.raises(ValueError, match=r"m.json.*actor='edges', expected one of \('errors'"):
        load_sb3(tmp_path / "m.zip", star, None)
    meta.write_text(json.dumps({**spec, "pooled_slots": "hop"}))
    with pytest.raises(ValueError, match=r"m.json.*edge actor takes no pooled_slots"):
        load_sb3(tmp_path / "m.zip", star, None)


def test_the_training_script_ships_an_edge_model(tmp_path: Path) -> None:
    train = _training_script()
    out = tmp_path / "edge.zip"
    argv = [
        "--edge", "--num-envs", "2", "--episode-seconds", "0.3", "--timesteps", "256",
        "--n-steps", "32", "--batch-size", "64", "--epochs", "1", "--threads", "1",
        "--out", str(out),
    ]  # fmt: skip
    assert train.main(argv) == 0
    meta = json.loads(out.with_suffix(".json").read_text(encoding="utf-8"))
    assert meta["kind"] == "residual" and meta["actor"] == "edge"
    assert "pooled_slots" not in meta
    core, obs = _disturbed("heldout_star5_gusts", num_envs=1)
    policy = load_sb3(out, core, None)
    assert policy.edge and policy.act(obs).shape == (core.n_agents, 3)
    with pytest.raises(SystemExit, match="--edge is an actor of the residual"):
        train.main([*argv, "--pooled", "hop"])


def test_the_leader_term_acts_on_the_leader_linked_agents_only(tmp_path: Path) -> None:
    from quadformation.policies.learn import error_indices

    model = _model(edge=True, edge_leader=True)
    core, obs = _disturbed("heldout_star5_gusts", num_envs=2)
    slots = edge_slot_errors(obs, core.layout)
    leader = obs[:, error_indices(core.layout)[0]]
    with_term = edge_mean(model.policy, slots, leader)
    without = edge_mean(model.policy, slots, np.zeros_like(leader))
    linked = core.scenario.topology.leader[np.arange(obs.shape[0]) % core.n_agents] > 0
    assert linked.any() and not linked.all()
    np.testing.assert_array_equal(with_term[~linked], without[~linked])  # b_i = 0: none
    assert np.abs(with_term[linked] - without[linked]).min() > 1e-3
    with pytest.raises(ValueError, match="has a leader term"):
        edge_mean(model.policy, slots)
    # The training forward (on the training graph's layout) is the same sum.
    paper, rows = _disturbed("paper", num_envs=2)
    trained = model.policy.get_distribution(th.as_tensor(rows)).distribution.mean
    lead = rows[:, error_indices(paper.layout)[0]]
    np.testing.assert_allclose(
        edge_mean(model.policy, edge_slot_errors(rows, paper.layout), lead),
        trained.detach().numpy(),
        rtol=1e-6,
        atol=1e-6,
    )
    # The loader reads the term from the JSON, and refuses a JSON that misnames it.
    model.save(tmp_path / "m.zip")
    spec = {"kind": "residual", "scale": 0.75, "gate_radius": 0.5, "actor": "edge_leader"}
    (tmp_path / "m.json").write_text(json.dumps(spec))
    policy = load_sb3(tmp_path / "m.zip", core, None)
    np.testing.assert_array_equal(policy._policy(obs), np.clip(with_term, -1, 1))
    (tmp_path / "m.json").write_text(json.dumps({**spec, "actor": "edge"}))
    with pytest.raises(ValueError, match="actor='edge', but the model's actor is an edge actor wi"):
        load_sb3(tmp_path / "m.zip", core, None)
