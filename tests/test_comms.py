"""Communication faults ([comms]): what each receiver holds, and that nothing else changes.

The references are independent of the implementation: the plant's own state
history (a message sent d periods ago is the state d periods ago), the
scenario's graphs, and counting frequencies against the configured
probabilities.
"""

from __future__ import annotations

import numpy as np
import pytest

from quadformation.envs.core import build_core
from quadformation.policies import make_policy
from quadformation.scenario import load_scenario
from quadformation.task.observation import SLOT

RING = {"kind": "ring"}


def _fly(core, steps: int, seed: int = 0):
    """Expert flight: observations, plant states, times and comms infos per period."""
    pol = make_policy("expert", core)
    obs = core.reset(seed=seed)
    pol.reset()
    B, n = core.batch, core.n_agents
    obs_l, x_l, t_l, info_l = [obs], [core.state.x.copy()], [core.state.t.copy()], [None]
    for _ in range(steps):
        a = pol.act(obs.reshape(B * n, -1)).reshape(B, n, -1)
        obs, _, term, trunc, info = core.step(a)
        assert not (term | trunc).any()
        obs_l.append(obs)
        x_l.append(core.state.x.copy())
        t_l.append(core.state.t.copy())
        info_l.append(info)
    return obs_l, x_l, t_l, info_l


def _slot(core, obs, i: int, s: int) -> np.ndarray:
    lay = core.layout
    base = lay.neighbours + SLOT * s
    return obs[..., i, base : base + SLOT]


# -- configuration ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("comms", "message"),
    [
        ({"delay": 0.015}, r"comms.delay=0.015: a delay must be a whole multiple of "),
        ({"delay": [0.05, 0.01]}, r"low must not exceed high"),
        ({"delay": 20.0}, r"2000 control periods; allowed at most 1000"),
        ({"packet_loss": 1.5}, r"comms.packet_loss=1.5; allowed 0 <= packet_loss <= 1"),
        ({"leader_loss": -0.1}, r"comms.leader_loss=-0.1"),
        ({"loss": 0.1}, r"comms: unknown key\(s\) \['loss'\]"),
        ({"switching": {"graphs": [RING]}}, r"either 'schedule' or 'transition'"),
        ({"switching": {"graphs": []}}, r"comms.switching.graphs=\[\]: expected a list"),
        (
            {"switching": {"graphs": [{"kind": "wheel"}], "schedule": [[0, 1]]}},
            r"comms.switching.graphs\[0\].kind='wheel' is not one of",
        ),
        (
            {"switching": {"graphs": [RING], "schedule": [[1.0, 1]]}},
            r"first entry must be at time 0",
        ),
        (
            {"switching": {"graphs": [RING], "schedule": [[0, 0], [5, 0], [2, 1]]}},
            r"times must increase",
        ),
        ({"switching": {"graphs": [RING], "schedule": [[0, 2]]}}, r"schedule\[0\]\[1\]=2"),
        (
            {"switching": {"graphs": [RING], "transition": [[0.5, 0.4], [0.0, 1.0]]}},
            r"transition: row 0 sums to 0.9",
        ),
        (
            {"switching": {"graphs": [RING], "transition": [[1.0, 0.0]]}},
            r"comms.switching.transition",
        ),
    ],
)
def test_bad_comms_config_names_the_key_and_what_is_allowed(comms, message) -> None:
    with pytest.raises(ValueError, match=message):
        load_scenario("paper", comms=comms)


def test_all_off_builds_no_model_and_the_same_layout() -> None:
    for comms in ({}, {"packet_loss": 0.0, "delay": 0.0, "leader_delay": [0.0, 0.0]}):
        core = build_core(load_scenario("paper", comms=comms), 2)
        assert core.comms_model is None
        assert core.layout.size == 41
        core.reset(seed=0)
        _, _, _, _, info = core.step(np.zeros((2, 3, 3), np.float32))
        assert "link_up" not in info


# -- delays -------------------------------------------------------------------------------------
def test_a_fixed_delay_delivers_the_state_of_d_periods_ago() -> None:
    d = 3
    sc = load_scenario("paper", comms={"delay": d * 0.01, "leader_delay": 2 * 0.01})
    core = build_core(sc, 2)
    assert core.layout.size == 41 + 3  # + K = 2 neighbour ages + 1 leader age
    obs, x, t, info = _fly(core, 12)
    topo, off = sc.topology, sc.offsets
    for k in range(13):
        sent = max(k - d, 0)  # before period d only the initial message has arrived
        for i in range(3):
            for s in range(topo.max_in_degree):
                got = _slot(core, obs[k], i, s)
                if not topo.mask[i, s]:
                    assert np.all(got == 0)
                    continue
                j = topo.neighbors[i, s]
                want_p = x[k][:, i, 0:3] - x[sent][:, j, 0:3] - (off[i] - off[j])
                want_v = x[k][:, i, 3:6] - x[sent][:, j, 3:6]
                np.testing.assert_allclose(got[:, 2:5], want_p, rtol=0, atol=1e-5)
                np.testing.assert_allclose(got[:, 5:8], want_v, rtol=0, atol=1e-5)
        ages = obs[k][..., core.layout.parts()["neighbour_age"]]
        want_age = np.where(topo.mask, 0.01 * (d if k >= d else k), 0.0)
        np.testing.assert_allclose(ages, np.broadcast_to(want_age, ages.shape), atol=1e-7)
        # The leader (agent 0 only, b = [1, 0, 0]): χ_d of 2 periods ago.
        lead_sent = max(k - 2, 0)
        pd, vd, _ = sc.reference(t[lead_sent])
        mean_off = off.mean(axis=0)
        want = x[k][:, 0, 0:3] - pd - off[0] + mean_off
        np.testing.assert_allclose(obs[k][:, 0, 16:19], want, atol=1e-5)
        np.testing.assert_allclose(obs[k][:, 0, 19:22], x[k][:, 0, 3:6] - vd, atol=1e-5)
        assert np.all(obs[k][:, 1:, 16:22] == 0)
        if k:
            np.testing.assert_allclose(info[k]["data_age"], obs[k][..., 41:43], atol=1e-7)


def test_delays_drawn_per_link_lie_in_the_range_and_follow_the_seed() -> None:
    sc = load_scenario("hexagon_ring", comms={"delay": [0.01, 0.05]})
    core = build_core(sc, 64)
    core.reset(seed=3)
    drawn = core.comms.link_delay[core.comms_model.union_mask[None].repeat(64, 0)]
    assert drawn.min() == 1 and drawn.max() == 5
    assert set(np.unique(drawn)) == {1, 2, 3, 4, 5}
    again = build_core(sc, 64)
    again.reset(seed=3)
    np.testing.assert_array_equal(again.comms.link_delay, core.comms.link_delay)


# -- losses -------------------------------------------------------------------------------------
def test_a_dead_link_holds_the_initial_message_and_ages() -> None:
    sc = load_scenario("paper", comms={"packet_loss": 1.0, "leader_loss": 1.0})
    core = build_core(sc, 2)
    obs, x, _, info = _fly(core, 10)
    topo, off = sc.topology, sc.offsets
    for k in (1, 5, 10):
        i, s = 1, 0
        j = topo.neighbors[i, s]
        got = _slot(core, obs[k], i, s)
        want = x[k][:, i, 0:3] - x[0][:, j, 0:3] - (off[i] - off[j])
        np.testing.assert_allclose(got[:, 2:5], want, atol=1e-5)
        assert not info[k]["link_up"].any() and not info[k]["leader_up"].any()
        np.testing.assert_allclose(info[k]["data_age"][:, topo.mask], 0.01 * k, atol=1e-12)
        np.testing.assert_allclose(info[k]["leader_data_age"][:, 0], 0.01 * k, atol=1e-12)


def test_packet_loss_drops_links_at_its_rate() -> None:
    p = 0.3
    sc = load_scenario("paper", comms={"packet_loss": p, "leader_loss": 0.6})
    core = build_core(sc, 256)
    _, _, _, info = _fly(core, 20)
    up = np.stack([i["link_up"][:, sc.topology.mask] for i in info[1:]])
    lead = np.stack([i["leader_up"][:, 0] for i in info[1:]])
    for rate, samples, want in ((1 - up.mean(), up.size, p), (1 - lead.mean(), lead.size, 0.6)):
        sigma = np.sqrt(want * (1 - want) / samples)
        assert abs(rate - want) < 5 * sigma, (rate, want)
    # A delivered link's age is its delay (0 here); a dropped one grows by a period.
    age = np.stack([i["data_age"][:, sc.topology.mask] for i in info[1:]])
    assert np.all(age[up] == 0)
    np.testing.assert_allclose(age[1:][~up[1:]], age[:-1][~up[1:]] + 0.01, atol=1e-12)


# -- switching ----------------------------------------------------------------------------------
def test_a_schedule_switches_graphs_and_the_observation_follows() -> None:
    sw = {"graphs": [RING], "schedule": [[0.0, 0], [0.05, 1], [0.1, 0]]}
    sc = load_scenario("paper", comms={"switching": sw})
    core = build_core(sc, 1)
    obs, _, t, info = _fly(core, 14)
    ring = sc.comms.switching.graphs[1]
    for k in range(1, 15):
        graph = 1 if 0.05 - 1e-9 <= t[k][0] < 0.1 - 1e-9 else 0
        assert info[k]["graph"][0] == graph, (k, t[k])
        g = sc.comms.switching.graphs[graph]
        K = core.layout.max_in_degree
        for i in range(3):
            for s in range(K):
                flag = _slot(core, obs[k], i, s)[0, 0:2]
                live = s < g.max_in_degree and g.mask[i, s]
                assert flag[0] == float(live)
                assert flag[1] == (g.weights[i, s] if live else 0.0)
    # Agent 0 hears agent 2 only in the ring.
    assert 2 in ring.neighbors[0][ring.mask[0]]
    assert 2 not in sc.topology.neighbors[0][sc.topology.mask[0]]


def test_a_markov_chain_switches_at_its_transition_rates() -> None:
    P = [[0.9, 0.1], [0.3, 0.7]]
    sc = load_scenario("paper", comms={"switching": {"graphs": [RING], "transition": P}})
    core = build_core(sc, 256)
    _, _, _, info = _fly(core, 30)
    # Every env starts from graph 0 at reset.
    g = np.stack([np.zeros(256, np.int64)] + [i["graph"] for i in info[1:]])
    moves = np.zeros((2, 2))
    for a, b in zip(g[:-1].ravel(), g[1:].ravel(), strict=True):
        moves[a, b] += 1
    rates = moves / moves.sum(axis=1, keepdims=True)
    for a in range(2):
        for b in range(2):
            sigma = np.sqrt(P[a][b] * (1 - P[a][b]) / moves[a].sum())
            assert abs(rates[a, b] - P[a][b]) < 5 * sigma, (a, b, rates)


# -- batching, resets, noise --------------------------------------------------------------------
FAULTS = {
    "packet_loss": 0.2,
    "delay": [0.0, 0.03],
    "leader_loss": 0.3,
    "leader_delay": 0.01,
    "switching": {"graphs": [RING], "transition": [[0.9, 0.1], [0.2, 0.8]]},
}


def test_env_b_of_a_batch_is_the_env_alone_with_seed_plus_b() -> None:
    sc = load_scenario("paper", comms=FAULTS)
    batch = _fly(build_core(sc, 3), 25, seed=10)
    alone = _fly(build_core(sc, 1), 25, seed=12)
    for k in range(26):
        np.testing.assert_array_equal(batch[0][k][2], alone[0][k][0])
        if k:
            for key, value in alone[3][k].items():
                np.testing.assert_array_equal(batch[3][k][key][2], value[0], err_msg=key)


def test_a_partial_reset_restarts_only_its_envs() -> None:
    sc = load_scenario("paper", comms={"packet_loss": 1.0})
    core = build_core(sc, 3)
    core.reset(seed=0)
    for _ in range(5):
        core.step(np.zeros((3, 3, 3), np.float32))
    before = core.comms_info()
    core.reset_rows(np.array([1]))
    after = core.comms_info()
    np.testing.assert_array_equal(after["data_age"][[0, 2]], before["data_age"][[0, 2]])
    assert np.all(after["data_age"][1] == 0)
    assert np.all(before["data_age"][1][sc.topology.mask] > 0)
    np.testing.assert_array_equal(core.observe(np.array([1]))[0], core.observe()[1])


def test_sensor_noise_leaves_absent_entries_exactly_zero() -> None:
    sc = load_scenario("sensor_noise")
    core = build_core(sc, 8)
    obs = core.reset(seed=0)
    topo, lay = sc.topology, core.layout
    slots = obs[..., lay.neighbours : lay.neighbours + SLOT * topo.max_in_degree]
    slots = slots.reshape(8, sc.n_agents, topo.max_in_degree, SLOT)
    assert np.all(slots[:, ~topo.mask] == 0)
    assert np.all(slots[:, topo.mask][..., 2:] != 0)  # noisy where the neighbour is
    absent = topo.leader == 0
    assert np.all(obs[:, absent, 16:22] == 0)
    assert np.all(obs[:, ~absent, 16:22] != 0)
