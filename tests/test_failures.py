"""[[failures]]: a motor that caps its thrust, a drone that leaves; the team flies on."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import quadformation as qf
from quadformation import formation_v0
from quadformation.envs.core import FAILED_DROP_OUT, FAILED_MOTOR_OUT, build_core
from quadformation.policies import make_policy
from quadformation.scenario import load_scenario
from quadformation.task.observation import SLOT


def _fly(core, steps: int, seed: int = 0):
    pol = make_policy("expert", core)
    obs = core.reset(seed=seed)
    pol.reset()
    B, n = core.batch, core.n_agents
    out = []
    for _ in range(steps):
        a = pol.act(obs.reshape(B * n, -1)).reshape(B, n, -1)
        x_before = core.state.x.copy()
        obs, rew, term, trunc, info = core.step(a)
        info = {**info, "t": core.state.t.copy(), "peak": core.state.peak[..., 0].copy()}
        out.append((x_before, core.state.x.copy(), obs, rew, term, trunc, info))
    return out


@pytest.mark.parametrize(
    ("failures", "message"),
    [
        ({"agent": 1}, r"failures=\{'agent': 1\}: expected a list of tables"),
        ([{"agent": 3, "time": 1, "kind": "drop_out"}], r"failures\[0\].agent=3; allowed 0 <="),
        ([{"agent": 1, "time": 1, "kind": "melt"}], r"failures\[0\].kind='melt' is not one of"),
        ([{"agent": 1, "kind": "drop_out"}], r"failures\[0\]: 'time' is required"),
        ([{"agent": 1, "time": -1.0, "kind": "drop_out"}], r"failures\[0\].time=-1"),
        (
            [{"agent": 1, "time": 1, "kind": "drop_out", "fraction": 0.5}],
            r"'fraction' is for kind 'motor_out' only",
        ),
        (
            [{"agent": 1, "time": 1, "kind": "motor_out", "fraction": 1.5}],
            r"failures\[0\].fraction=1.5",
        ),
        (
            [
                {"agent": 1, "time": 1, "kind": "drop_out"},
                {"agent": 1, "time": 2, "kind": "drop_out"},
            ],
            r"agent\(s\) \[1\] fail more than once",
        ),
        ([{"agent": 1, "time": 1, "kind": "drop_out", "when": 2}], r"unknown key\(s\) \['when'\]"),
    ],
)
def test_bad_failures_name_the_entry_and_what_is_allowed(failures, message) -> None:
    with pytest.raises(ValueError, match=message):
        load_scenario("paper", failures=failures)


def test_motor_out_caps_the_thrust_from_its_time_on_and_changes_nothing_before() -> None:
    # A cap of 0.26·T_max = 4.77 N, above hover (4.59 N) but below the thrust the
    # healthy drone asks for while it climbs to the formation.
    F = [{"agent": 2, "time": 0.5, "kind": "motor_out", "fraction": 0.26}]
    sc = load_scenario("paper", failures=F)
    failed = _fly(build_core(sc, 2), 300)
    healthy = _fly(build_core(load_scenario("paper"), 2), 300)
    cap = 0.26 * sc.thrust_max
    for k, (rec, ref) in enumerate(zip(failed, healthy, strict=True)):
        if 0.01 * k < 0.5 - 1e-9:
            np.testing.assert_array_equal(rec[1], ref[1])  # the same bits before the failure
            assert np.all(rec[6]["failed"] == 0)
        else:
            assert np.all(rec[6]["failed"][:, 2] == FAILED_MOTOR_OUT)
            assert np.all(rec[6]["alive"])
            assert np.all(rec[6]["peak"][:, 2] <= cap + 1e-12)
    after = np.stack([r[6]["peak"][:, 2] for r in healthy[50:]])
    assert after.max() > cap  # the cap binds: the healthy drone asked for more


def test_a_failed_drone_that_falls_leaves_and_the_team_flies_on() -> None:
    F = [{"agent": 2, "time": 1.0, "kind": "motor_out", "fraction": 0.1}]  # below hover
    core = build_core(load_scenario("paper", failures=F, time={"duration": 12.0}), 2)
    rec = _fly(core, 1200)
    assert not any(r[4].any() or r[5][:-1].any() for r in rec[:-1])  # no crash ends it
    final = rec[-1][6]
    assert not final["alive"][:, 2].any() and final["alive"][:, :2].all()
    assert np.all(final["failed"][:, 2] == FAILED_MOTOR_OUT)
    assert rec[-1][5].all()  # truncated at the end of the episode, not terminated
    assert np.all(np.isfinite(rec[-1][3])) and np.all(rec[-1][3][:, 2] == 0.0)


def test_drop_out_freezes_the_drone_and_its_neighbours_stop_hearing_it() -> None:
    F = [{"agent": 2, "time": 0.3, "kind": "drop_out"}]
    sc = load_scenario("paper", failures=F)
    core = build_core(sc, 2)
    rec = _fly(core, 60)
    topo, lay = sc.topology, core.layout
    for k, (x0, x1, obs, rew, term, trunc, info) in enumerate(rec):
        gone = 0.01 * k >= 0.3 - 1e-9
        assert np.all(info["alive"][:, 2] == (not gone))
        if not gone:
            continue
        assert np.all(info["failed"][:, 2] == FAILED_DROP_OUT)
        np.testing.assert_array_equal(x1[:, 2], x0[:, 2])  # frozen where it left
        assert np.all(obs[:, 2] == 0) and np.all(rew[:, 2] == 0)
        assert not (term | trunc).any()
        # Agent 1 heard agent 2 in slot 1: now that slot reads as padded.
        (s,) = np.flatnonzero(topo.mask[1] & (topo.neighbors[1] == 2))
        base = lay.neighbours + SLOT * s
        assert np.all(obs[:, 1, base : base + SLOT] == 0)
        # The errors are the remaining team's: edge 0-1, and its centroid against
        # χ_d plus its mean offset minus the team's.
        p = x1[..., 0:3]
        off = sc.offsets
        pd, _, _ = sc.reference(info["t"])
        want_f = np.linalg.norm((p[:, 0] - off[0]) - (p[:, 1] - off[1]), axis=-1)
        cen = p[:, :2].mean(axis=1) - off[:2].mean(axis=0) + off.mean(axis=0)
        want_c = np.linalg.norm(cen - pd, axis=-1)
        np.testing.assert_allclose(info["formation_error"], want_f, rtol=1e-12)
        np.testing.assert_allclose(info["centroid_error"], want_c, rtol=1e-12)


def test_the_episode_ends_when_no_drone_is_left() -> None:
    F = [{"agent": i, "time": 0.05 * (i + 1), "kind": "drop_out"} for i in range(3)]
    core = build_core(load_scenario("paper", failures=F), 1)
    core.reset(seed=0)
    for _ in range(20):
        _, _, term, trunc, info = core.step(np.zeros((1, 3, 3), np.float32))
        if trunc[0]:
            break
    assert not term[0] and trunc[0] and not info["alive"].any()
    assert core.state.steps[0] == 16  # the period that starts at 0.15 s, when the last leaves


def test_the_parallel_env_lets_a_departed_drone_go() -> None:
    F = [{"agent": 1, "time": 0.2, "kind": "drop_out"}]
    kwargs = {"scenario": "paper", "failures": F, "time": {"duration": 1.0}}
    parallel_api_test(formation_v0.parallel_env(**kwargs), num_cycles=150)
    env = formation_v0.parallel_env(**kwargs)
    obs, infos = env.reset(seed=0)
    expert = qf.ExpertPolicy(env)
    steps, left = 0, None
    while env.agents:
        obs, rew, term, _, infos = env.step(expert(obs))
        steps += 1
        if term.get("drone_1"):
            left = steps
            assert not term["drone_0"] and not term["drone_2"] and rew["drone_1"] == 0.0
            assert infos["drone_1"]["failed"] == FAILED_DROP_OUT and not infos["drone_1"]["alive"]
            assert env.agents == ["drone_0", "drone_2"]
    assert left == 21 and steps == 100  # the others fly to the time limit
    # An action for the departed drone is refused, not dropped silently.
    obs, _ = env.reset(seed=0)
    for _ in range(21):
        obs, *_ = env.step(expert(obs))
    with pytest.raises(ValueError, match=r"unknown or departed \['drone_1'\]"):
        env.step({a: np.zeros(3, np.float32) for a in env.possible_agents})


def test_env_b_of_a_batch_is_the_env_alone_with_failures() -> None:
    F = [
        {"agent": 0, "time": 0.1, "kind": "motor_out", "fraction": 0.1},
        {"agent": 2, "time": 0.2, "kind": "drop_out"},
    ]
    sc = load_scenario("paper", failures=F, comms={"packet_loss": 0.3})
    batch = _fly(build_core(sc, 3), 40, seed=4)
    alone = _fly(build_core(sc, 1), 40, seed=6)
    for rb, ra in zip(batch, alone, strict=True):
        np.testing.assert_array_equal(rb[2][2], ra[2][0])
        for key in ("alive", "failed", "formation_error", "link_up"):
            np.testing.assert_array_equal(rb[6][key][2], ra[6][key][0], err_msg=key)


def test_with_comms_a_departed_drones_links_go_silent() -> None:
    F = [{"agent": 2, "time": 0.1, "kind": "drop_out"}]
    sc = load_scenario("paper", failures=F, comms={"delay": 0.01})
    core = build_core(sc, 1)
    rec = _fly(core, 30)
    (s,) = np.flatnonzero(sc.topology.mask[1] & (sc.topology.neighbors[1] == 2))
    for k, r in enumerate(rec):
        info = r[6]
        if 0.01 * k >= 0.1 + 0.01:  # from the period after it left
            assert not info["link_up"][0, 1, s]
            assert info["data_age"][0, 1, s] > info["data_age"][0, 0, 0]  # ages, agent 0's not
    assert rec[-1][6]["data_age"][0, 1, s] == pytest.approx(0.01 * 20, abs=0.015)
