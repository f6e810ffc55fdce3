"""The scenario family: members drawn from their seed, within the stated ranges, and
the committed run recomputed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from quadformation.studies import family

COMMITTED = Path(__file__).resolve().parents[1] / "docs" / "results" / "family.json"


def test_a_member_is_its_seeds_alone() -> None:
    assert family.draw_spec(11) == family.draw_spec(11)
    assert family.draw_spec(11) != family.draw_spec(12)
    a, b = family.draw_scenario(5), family.draw_scenario(5)
    np.testing.assert_array_equal(a.offsets, b.offsets)
    np.testing.assert_array_equal(a.topology.adjacency(), b.topology.adjacency())


def test_members_stay_in_the_stated_ranges() -> None:
    graphs, sizes, leader_counts = set(), set(), set()
    for seed in range(60):
        spec = family.draw_spec(seed)
        sc = family.draw_scenario(seed)
        n = sc.n_agents
        assert family.N_RANGE[0] <= n <= family.N_RANGE[1]
        sizes.add(n)
        graphs.add(spec["topology"]["kind"])
        leaders = np.flatnonzero(sc.topology.leader)
        assert 1 <= len(leaders) <= 2 and list(leaders) == spec["topology"]["leader"]
        leader_counts.add(len(leaders))
        assert np.linalg.norm(spec["disturbance"]["position"][1]["value"]) <= family.MAX_WIND
        assert not sc.topology.directed and sc.time.control_period == 0.01
        lo, hi = (np.asarray(r) for r in sc.initial.region)
        np.testing.assert_allclose(hi - lo, family.CUBE)
    assert graphs == set(family.GRAPHS) and leader_counts == {1, 2} and len(sizes) >= 7


@pytest.mark.parametrize("index", [0, 1, 66])
def test_committed_members_recompute(index: int) -> None:
    report = json.loads(COMMITTED.read_text("utf-8"))
    want = report["members"][index]
    (got,) = family.run(None, draws=1, seed=want["seed"])["members"]
    assert got["solved"] == want["solved"] and got["crash_reason"] == want["crash_reason"]
    for key in ("formation_error_rms_final", "centroid_error_rms_final"):
        assert got[key] == pytest.approx(want[key], rel=1e-6), key
    assert report["solved_fraction"] == sum(m["solved"] for m in report["members"]) / 100


def test_the_graph_weight_run_draws_the_same_members() -> None:
    base = json.loads(COMMITTED.read_text("utf-8"))
    half = json.loads(COMMITTED.with_name("family_graph_weight_0.5.json").read_text("utf-8"))
    assert half["graph_weight"] == 0.5 and base["graph_weight"] == 1.0
    same = ("seed", "n_agents", "graph", "leaders", "wind")
    assert [{k: m[k] for k in same} for m in half["members"]] == [
        {k: m[k] for k in same} for m in base["members"]
    ]
    assert family.draw_scenario(3, 0.5).topology.weights.max() == 0.5
    (got,) = family.run(None, draws=1, seed=2, graph_weight=0.5, gains=half["gains"])["members"]
    want = half["members"][2]
    assert got["centroid_error_rms_final"] == pytest.approx(
        want["centroid_error_rms_final"], rel=1e-6
    )


def test_bad_draws_are_refused() -> None:
    with pytest.raises(ValueError, match="draws=0: expected a whole number >= 1"):
        family.run(None, draws=0)
