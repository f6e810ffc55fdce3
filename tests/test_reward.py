"""The reward, checked number by number against its formula (envs/core.py's docstring),
with the errors recomputed here from the positions, offsets, graph and reference."""

from __future__ import annotations

import numpy as np
import pytest

import quadformation as qf

WEIGHTS = {"formation_weight": 2.0, "centroid_weight": 3.0, "effort_weight": 0.5}


def _errors(core) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """E_f, E_c (B,) and e_i, b_i‖e_L,i‖ (B, n) from their definitions."""
    sc, s = core.scenario, core.state
    p, delta = s.x[..., 0:3], np.asarray(sc.offsets)
    a = sc.topology.adjacency()  # a[i, j] > 0: i receives from j
    chi = sc.reference(s.t)[0]  # (B, 3)
    n = sc.n_agents
    e_f = np.zeros(core.batch)
    e_i = np.zeros((core.batch, n))
    for i in range(n):
        for j in range(n):
            gap = p[:, i] - p[:, j] - (delta[i] - delta[j])
            sq = np.sum(gap**2, axis=-1)
            if a[i, j] > 0:
                e_i[:, i] += sq
            if i < j and (a[i, j] > 0 or a[j, i] > 0):
                e_f += sq
    e_c = np.linalg.norm(p.mean(axis=1) - chi, axis=-1)
    lead = np.linalg.norm(p - delta + delta.mean(axis=0) - chi[:, None, :], axis=-1)
    return np.sqrt(e_f), e_c, np.sqrt(e_i), (sc.topology.leader > 0) * lead


def _step(mode: str, shift: float = 0.0):
    core = qf.make_vec_core("hexagon_ring", num_envs=3, reward_mode=mode, **WEIGHTS)
    core.reset(seed=4)
    if shift:
        core.state.x[1, 2, 0] += shift  # env 1 leaves the bound radius
    a = np.random.default_rng(0).uniform(-1, 1, (3, core.n_agents, core.actions.dim))
    _, reward, terminated, _, info = core.step(a.astype(np.float32))
    return core, a.astype(np.float32).astype(np.float64), reward, terminated, info


def test_team_reward_is_the_weighted_errors_and_effort() -> None:
    core, a, reward, terminated, _ = _step("team")
    assert not terminated.any()
    e_f, e_c, _, _ = _errors(core)
    effort = np.mean(np.sum(a**2, axis=-1), axis=1)
    want = -(2.0 * e_f + 3.0 * e_c) - 0.5 * effort
    np.testing.assert_allclose(reward, np.repeat(want[:, None], core.n_agents, 1), rtol=1e-12)
    assert np.all(reward < 0)


def test_local_reward_is_each_agents_own_terms() -> None:
    core, a, reward, terminated, _ = _step("local")
    assert not terminated.any()
    _, _, e_i, lead = _errors(core)
    want = -(2.0 * e_i + 3.0 * lead) - 0.5 * np.sum(a**2, axis=-1)
    np.testing.assert_allclose(reward, want, rtol=1e-12)
    assert np.ptp(reward[0]) > 0  # agents differ: not the team reward repeated


@pytest.mark.parametrize("mode", ["team", "local"])
def test_a_crash_costs_the_penalty_on_capped_errors(mode: str) -> None:
    core, a, reward, terminated, info = _step(mode, shift=1e3)
    assert terminated.tolist() == [False, True, False]
    assert int(info["crash_code"][1]) == qf.CrashCode.OUT_OF_BOUNDS
    e_f, e_c, e_i, lead = _errors(core)
    cap_f, cap_c = core.error_caps
    assert e_f[1] > cap_f  # the cap binds: the crashed env's error is past it
    if mode == "team":
        effort = np.mean(np.sum(a**2, axis=-1), axis=1)
        want = -(2.0 * np.minimum(e_f, cap_f) + 3.0 * np.minimum(e_c, cap_c)) - 0.5 * effort
        want = np.repeat(want[:, None], core.n_agents, 1)
    else:
        want = -(2.0 * np.minimum(e_i, cap_f) + 3.0 * np.minimum(lead, cap_c))
        want = want - 0.5 * np.sum(a**2, axis=-1)
    want[1] -= 10.0  # the default crash penalty, on the crashed env only
    np.testing.assert_allclose(reward, want, rtol=1e-12)


@pytest.mark.parametrize("mode", ["team", "local"])
def test_the_bounded_shape_pays_s_over_s_plus_e_per_term(mode: str) -> None:
    kw = {"reward_mode": mode, "reward_shape": "bounded", "error_scale": 0.5, **WEIGHTS}
    core = qf.make_vec_core("hexagon_ring", num_envs=3, **kw)
    core.reset(seed=4)
    core.state.x[1, 2, 0] += 1e3  # env 1 crashes: its terms are taken at the caps
    a = np.random.default_rng(0).uniform(-1, 1, (3, core.n_agents, core.actions.dim))
    a = a.astype(np.float32)
    _, reward, terminated, _, _ = core.step(a)
    assert terminated.tolist() == [False, True, False]
    e_f, e_c, e_i, lead = _errors(core)
    cap_f, cap_c = core.error_caps

    def term(e: np.ndarray, cap: float) -> np.ndarray:
        return 0.5 / (0.5 + np.minimum(e, cap))

    a64 = a.astype(np.float64)
    if mode == "team":
        want = 2.0 * term(e_f, cap_f) + 3.0 * term(e_c, cap_c)
        want = want - 0.5 * np.mean(np.sum(a64**2, axis=-1), axis=1)
        want = np.repeat(want[:, None], core.n_agents, 1)
    else:
        want = 2.0 * term(e_i, cap_f) + 3.0 * term(lead, cap_c) - 0.5 * np.sum(a64**2, axis=-1)
    want[1] -= 10.0
    np.testing.assert_allclose(reward, want, rtol=1e-12)


def test_under_the_bounded_shape_flying_on_pays_more_than_crashing() -> None:
    """Every step flown, however far off, earns more than the nothing after a crash."""
    core = qf.make_vec_core("paper", num_envs=2, reward_shape="bounded")
    core.reset(seed=0)
    core.state.x[:, :, 0:3] += np.array([[30.0, 0.0, 0.0], [0.0, 60.0, 0.0]])[:, None, :]
    _, reward, terminated, _, _ = core.step(np.zeros((2, 3, 3), np.float32))
    assert not terminated.any() and np.all(reward > 0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"reward_shape": "exp"}, r"reward_shape='exp' is not one of \('linear', 'bounded'\)"),
        ({"reward_shape": "bounded", "error_scale": 0.0}, r"error_scale=0\.0: expected a finite"),
        ({"error_scale": float("nan")}, r"error_scale=nan"),
        ({"error_scale": True}, r"error_scale=True"),
    ],
)
def test_bad_reward_shape_arguments_name_the_field(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        qf.make_vec_core("paper", **kwargs)
