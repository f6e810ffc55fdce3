from __future__ import annotations

import numpy as np
import pytest

from quadformation.scenario import topology as T


def test_paper_exact_values() -> None:
    g = T.paper()
    np.testing.assert_array_equal(
        g.adjacency(), np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    )
    np.testing.assert_array_equal(
        g.laplacian(), np.array([[1.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]])
    )
    np.testing.assert_array_equal(g.leader, [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(g.in_degree(), [1.0, 2.0, 1.0])
    assert g.name == "paper" and not g.directed
    assert g.n_agents == 3 and g.max_in_degree == 2


def test_paper_edges() -> None:
    e = T.paper().edges()
    assert e.dtype == np.int64
    np.testing.assert_array_equal(e, [[0, 1], [1, 2]])


@pytest.mark.parametrize(
    ("graph", "degree"),
    [
        (T.chain(4), [1, 2, 2, 1]),
        (T.chain(4, directed=True), [0, 1, 1, 1]),
        (T.ring(5), [2] * 5),
        (T.ring(5, directed=True), [1] * 5),
        (T.star(4), [3, 1, 1, 1]),
        (T.star(4, directed=True), [0, 1, 1, 1]),
        (T.star(4, hub=2, weight=0.5), [0.5, 0.5, 1.5, 0.5]),
        (T.complete(4), [3] * 4),
        (T.chain(1), [0]),
    ],
)
def test_builder_in_degree(graph: T.Topology, degree: list[float]) -> None:
    np.testing.assert_allclose(graph.in_degree(), degree)
    graph.validate()
    np.testing.assert_allclose(graph.laplacian().sum(axis=1), 0.0, atol=1e-12)
    assert np.all(np.diagonal(graph.adjacency()) == 0)


def test_directed_conventions() -> None:
    a = T.chain(3, directed=True).adjacency()
    assert a[1, 0] == 1 and a[0, 1] == 0  # 1 receives from 0
    a = T.ring(3, directed=True).adjacency()
    assert a[0, 2] == 1 and a[2, 0] == 0  # 0 receives from 2 (wrap-around)
    a = T.star(3, directed=True).adjacency()
    assert a[1, 0] == 1 and a[0, 1] == 0  # leaves receive from the hub
    assert T.star(3, hub=1).leader.tolist() == [0.0, 1.0, 0.0]


def test_leader_specs() -> None:
    assert T.chain(3, leader=[0, 2]).leader.tolist() == [1.0, 0.0, 1.0]
    assert T.chain(3, leader=np.array([0.0, 2.5, 0.0])).leader.tolist() == [0.0, 2.5, 0.0]
    with pytest.raises(ValueError, match="leader = 3"):
        T.chain(3, leader=3)
    with pytest.raises(ValueError, match="expected \\(3,\\)"):
        T.chain(3, leader=np.array([1.0, 0.0]))


def test_disconnected_undirected_rejected() -> None:
    a = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 0]], dtype=float)
    with pytest.raises(ValueError, match=r"not connected.*agent 2 is unreachable"):
        T.from_adjacency(a, [1, 0, 0])


def test_no_leader_rejected() -> None:
    with pytest.raises(ValueError, match="Assumption 3"):
        T.from_adjacency(T.paper().adjacency(), [0.0, 0.0, 0.0])


def test_self_loop_rejected() -> None:
    a = T.paper().adjacency()
    a[2, 2] = 1.0
    with pytest.raises(ValueError, match=r"agent 2 has a self-loop \(A\[2, 2\] = 1.0\)"):
        T.from_adjacency(a, [1, 0, 0])
    with pytest.raises(ValueError, match="self-loop"):
        T.from_edges(3, [(0, 1), (1, 2), (2, 2)])


def test_negative_and_nonfinite_weight_rejected() -> None:
    a = T.paper().adjacency()
    a[0, 1] = -1.0
    with pytest.raises(ValueError, match=r"A\[0, 1\] = -1.0"):
        T.from_adjacency(a, [1, 0, 0])
    a[0, 1] = np.inf
    with pytest.raises(ValueError, match="finite"):
        T.from_adjacency(a, [1, 0, 0])
    with pytest.raises(ValueError, match="weight"):
        T.chain(3, weight=-1.0)
    with pytest.raises(ValueError, match=r"b\[1\] = -1\.0"):
        T.from_adjacency(T.paper().adjacency(), [1.0, -1.0, 0.0])


def test_shape_mismatch_rejected() -> None:
    with pytest.raises(ValueError, match="square"):
        T.from_adjacency(np.zeros((2, 3)), [1, 0])
    with pytest.raises(ValueError, match="b has shape"):
        T.from_adjacency(T.paper().adjacency(), [1, 0])


def test_from_adjacency_infers_direction() -> None:
    g = T.from_adjacency(T.chain(3, directed=True).adjacency(), [1, 0, 0])
    assert g.directed
    assert not T.from_adjacency(T.paper().adjacency(), [1, 0, 0]).directed


def test_directed_chain_reachability() -> None:
    T.chain(5, directed=True, leader=0).validate()
    with pytest.raises(ValueError, match=r"agents \[0, 1, 2, 3\] are not reachable"):
        T.chain(5, directed=True, leader=4)
    # The undirected chain is fine with the leader at either end.
    T.chain(5, leader=4).validate()


def test_undirected_flag_requires_symmetry() -> None:
    g = T.chain(3, directed=True)
    with pytest.raises(ValueError, match="not symmetric"):
        T.Topology(g.neighbors, g.weights, g.mask, g.leader, directed=False)


def test_arrays_are_read_only_copies() -> None:
    g = T.paper()
    with pytest.raises(ValueError):
        g.weights[0, 0] = 5.0


def test_from_edges_convention_and_duplicates() -> None:
    g = T.from_edges(3, [(0, 1), (1, 2)], directed=True, weights=[2.0, 3.0])
    a = g.adjacency()
    assert a[1, 0] == 2.0 and a[2, 1] == 3.0 and a.sum() == 5.0
    with pytest.raises(ValueError, match=r"\(0, 1\) duplicates"):
        T.from_edges(3, [(0, 1), (1, 2), (0, 1)], directed=True)
    with pytest.raises(ValueError, match=r"\(1, 0\) duplicates edge 0 = \(0, 1\)"):
        T.from_edges(3, [(0, 1), (1, 0), (1, 2)])
    T.from_edges(2, [(0, 1), (1, 0)], directed=True).validate()


def test_ring_needs_three() -> None:
    with pytest.raises(ValueError, match="n >= 3"):
        T.ring(2)


def test_random_connected_deterministic() -> None:
    a = T.random_connected(50, edge_probability=0.1, seed=7)
    b = T.random_connected(50, edge_probability=0.1, seed=7)
    c = T.random_connected(50, edge_probability=0.1, seed=8)
    np.testing.assert_array_equal(a.adjacency(), b.adjacency())
    assert not np.array_equal(a.adjacency(), c.adjacency())
    np.testing.assert_array_equal(a.adjacency(), a.adjacency().T)


def test_random_connected_dense_and_tree() -> None:
    tree = T.random_connected(20, edge_probability=0.0, seed=1)
    assert tree.edges().shape == (19, 2)
    full = T.random_connected(20, edge_probability=1.0, seed=1)
    assert full.edges().shape == (190, 2)
    half = T.random_connected(20, edge_probability=0.8, seed=1, directed=True)
    half.validate()


@pytest.mark.parametrize("directed", [False, True])
def test_random_connected_large(directed: bool) -> None:
    g = T.random_connected(1000, edge_probability=0.004, seed=3, directed=directed, leader=5)
    assert g.neighbors.shape == (1000, g.max_in_degree)
    assert g.max_in_degree < 100  # padded storage, not (n, n)
    assert g.directed is directed
    g.validate()  # connected / reachable from agent 5


def test_bad_types() -> None:
    with pytest.raises(TypeError, match=r"chain: n = 2\.0 is a float; expected a whole number"):
        T.chain(2.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="n = 0"):
        T.chain(0)
    with pytest.raises(ValueError, match=r"edge_probability = 1\.5"):
        T.random_connected(5, edge_probability=1.5, seed=0)


def test_weights_are_bounded_and_arguments_typed() -> None:
    with pytest.raises(ValueError, match=r"chain: weight = 10000\.0; allowed 0 < weight <= 1000"):
        T.chain(3, weight=1e4)
    a = T.paper().adjacency() * 2e3
    with pytest.raises(ValueError, match=r"A\[0, 1\] = 2000\.0; edge weights must be finite, > 0"):
        T.from_adjacency(a, [1, 0, 0])
    with pytest.raises(ValueError, match=r"b\[0\] = 5000\.0; .* <= 1000"):
        T.from_adjacency(T.paper().adjacency(), [5e3, 0, 0])
    with pytest.raises(ValueError, match=r"random_connected: seed = -1; allowed seed >= 0"):
        T.random_connected(4, edge_probability=0.5, seed=-1)
    with pytest.raises(TypeError, match=r"random_connected: seed = '1' is a str"):
        T.random_connected(4, edge_probability=0.5, seed="1")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"from_edges: edges = \[\[0, 1\], \[2\]\] is not a rect"):
        T.from_edges(3, [[0, 1], [2]])
    with pytest.raises(TypeError, match=r"star: hub = True is a bool"):
        T.star(3, hub=True)
    # NumPy scalars are numbers; np.bool_ is a bool.
    g = T.random_connected(np.int64(5), edge_probability=np.float32(0.5), seed=np.uint8(3))
    assert g.n_agents == 5
    assert T.ring(np.int32(4), directed=np.bool_(True), weight=np.float32(0.5)).directed is True


def test_make_builds_every_kind_as_the_scenario_files_do() -> None:
    from quadformation import load_scenario
    from quadformation.scenario import topology

    assert set(topology.KINDS) == {*topology.BUILDERS, "adjacency"}
    direct = topology.make("ring", 6, leader=[0, 2])
    via_file = load_scenario("hexagon_ring", topology={"kind": "ring", "leader": [0, 2]}).topology
    np.testing.assert_array_equal(direct.adjacency(), via_file.adjacency())
    np.testing.assert_array_equal(direct.leader, via_file.leader)
    with pytest.raises(ValueError, match=r"topology\.kind.*'wheel'"):
        topology.make("wheel", 4)
    with pytest.raises(ValueError, match=r"\(kind 'star', n_agents = 4\): star: hub = 9; allowed"):
        topology.make("star", 4, hub=9)
