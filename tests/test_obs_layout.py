"""The observation layout is named once (_obs_layout) and every reader agrees with it."""

from __future__ import annotations

import itertools

import numpy as np

from quadformation import _obs_layout as L
from quadformation.envs.core import build_core
from quadformation.policies.learn import error_indices
from quadformation.scenario import load_scenario


def test_offsets_follow_the_table_of_widths() -> None:
    start = 0
    for name, width in L.FIXED:
        assert getattr(L, name.upper()) == start, name
        start += width
    assert start == L.PREVIOUS_ACTION
    assert [w for _, w in L.SLOT_PARTS] == [1, 1, 3, 3]
    assert (L.SLOT_MASK, L.SLOT_WEIGHT, L.SLOT_POSITION, L.SLOT_VELOCITY, L.SLOT) == (0, 1, 2, 5, 8)


def test_the_layouts_slices_are_the_named_offsets() -> None:
    core = build_core("star_10", 1, absolute_observations=True, comms={"delay": 0.01})
    lay = core.layout
    parts = lay.parts()
    for name, width in L.FIXED:
        assert parts[name] == slice(getattr(L, name.upper()), getattr(L, name.upper()) + width)
    assert parts["previous_action"].start == L.PREVIOUS_ACTION
    K, A = lay.max_in_degree, core.actions.dim
    assert parts["neighbours"] == slice(L.PREVIOUS_ACTION + A, L.PREVIOUS_ACTION + A + L.SLOT * K)
    # The parts tile the observation, in order, with no gap.
    bounds = sorted((s.start, s.stop) for s in parts.values())
    assert bounds[0][0] == 0 and bounds[-1][1] == lay.size
    assert all(a[1] == b[0] for a, b in itertools.pairwise(bounds))


def test_the_writer_puts_each_named_part_where_the_names_say() -> None:
    sc = load_scenario("paper")
    core = build_core(sc, 2)
    obs = core.reset(seed=3)
    x = core.state.x
    topo = sc.topology
    np.testing.assert_array_equal(obs[..., L.OWN_VELOCITY : L.OWN_VELOCITY + 3], x[..., 3:6])
    np.testing.assert_array_equal(obs[..., L.OWN_ATTITUDE : L.OWN_ATTITUDE + 3], x[..., 6:9])
    np.testing.assert_array_equal(obs[..., L.OWN_RATES : L.OWN_RATES + 3], x[..., 9:12])
    np.testing.assert_array_equal(obs[..., L.LEADER_WEIGHT], np.broadcast_to(topo.leader, (2, 3)))
    base = core.layout.neighbours
    for s in range(topo.max_in_degree):
        slot = obs[..., base + L.SLOT * s : base + L.SLOT * (s + 1)]
        np.testing.assert_array_equal(
            slot[..., L.SLOT_MASK], np.broadcast_to(topo.mask[:, s], (2, 3))
        )
        np.testing.assert_array_equal(
            slot[..., L.SLOT_WEIGHT], np.broadcast_to(topo.weights[:, s], (2, 3))
        )
        j = topo.neighbors[:, s]
        dv = (x[:, :, 3:6] - x[:, j, 3:6]) * topo.mask[:, s, None]
        np.testing.assert_allclose(slot[..., L.SLOT_VELOCITY : L.SLOT_VELOCITY + 3], dv, atol=1e-6)


def test_the_learned_actors_error_indices_are_the_named_ones() -> None:
    lay = build_core("paper", 1).layout
    leader, errors, weights = error_indices(lay)
    assert leader == [
        *range(L.LEADER_ERROR, L.LEADER_ERROR + 3),
        *range(L.LEADER_VELOCITY, L.LEADER_VELOCITY + 3),
    ]
    first = lay.neighbours
    assert errors[:6] == [*range(first + L.SLOT_POSITION, first + L.SLOT)]
    assert weights[:2] == [first + L.SLOT_MASK, first + L.SLOT_WEIGHT]
