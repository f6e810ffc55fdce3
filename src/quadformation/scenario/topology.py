"""Communication graph of the follower agents and their links to the leader.

Conventions
-----------
* ``A[i, j] > 0`` means agent ``i`` RECEIVES agent ``j``'s information: the
  edge is ``j -> i`` and ``j`` is an in-neighbour of ``i``.
* The diagonal of ``A`` is zero (no self-loops).
* ``b[i] > 0`` means agent ``i`` receives the leader's reference directly.
* In-degree ``d_i = sum_j A[i, j]``; Laplacian ``L = D - A`` with
  ``D = diag(d)``.
* Undirected graphs have ``A == A.T`` and must be connected; directed graphs
  must let every agent be reached from an agent with ``b_i > 0`` by following
  edges ``j -> i`` (Assumption 3 of the paper needs at least one ``b_i > 0``).

Storage
-------
Hot paths (consensus errors for n = 1000 agents) must not touch an ``(n, n)``
matrix, so a :class:`Topology` stores padded in-neighbour arrays of shape
``(n, K)`` with ``K`` the largest in-degree (number of in-neighbours).  Row
``i`` lists the in-neighbours ``j`` of agent ``i`` in its first ``deg_i``
slots; padded slots have ``mask == False``, index 0 and weight 0.0, so
``weights.sum(axis=1)`` is the in-degree and gathers such as
``x[neighbors]`` are always in range.  Dense ``adjacency()`` and
``laplacian()`` are built on demand for documentation, tests and small n.

Builders take ``leader`` as an int (that agent gets ``b = 1``), a list/tuple
or integer array of agent indices (each gets ``b = 1``), or a float array of
shape ``(n,)`` used as ``b`` itself; ``weight`` (> 0) is every edge's ``a_ij``.

Every :class:`Topology` is validated when it is constructed, so builders and
:func:`from_adjacency` always return a valid graph.
"""

from __future__ import annotations

import numbers
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _validate as V
from .._validate import MAX_WEIGHT

__all__ = [
    "BUILDERS",
    "KINDS",
    "Topology",
    "chain",
    "complete",
    "from_adjacency",
    "from_edges",
    "make",
    "paper",
    "random_connected",
    "ring",
    "star",
]

# Error messages list at most this many agents so n = 1000 graphs stay readable.
_MAX_LISTED = 10

LeaderSpec = int | Sequence[int] | np.ndarray


def _fmt_agents(agents: np.ndarray | Sequence[int]) -> str:
    agents = [int(a) for a in agents]
    if len(agents) <= _MAX_LISTED:
        return str(agents)
    head = ", ".join(str(a) for a in agents[:_MAX_LISTED])
    return f"[{head}, ...] ({len(agents)} agents)"


@dataclass(frozen=True, eq=False)
class Topology:
    """Validated communication graph in padded in-neighbour form.

    Attributes:
        neighbors: ``(n, K)`` int64; ``neighbors[i, k]`` is an in-neighbour
            ``j`` of agent ``i`` (``A[i, j] > 0``), 0 where ``mask`` is False.
        weights: ``(n, K)`` float64; ``a_ij`` for each slot, 0.0 where padded.
        mask: ``(n, K)`` bool; True for a real neighbour slot.
        leader: ``(n,)`` float64; leader link weights ``b_i >= 0``.
        directed: False requires a symmetric ``A``.
        name: label used in reports.

    The arrays are copied and made read-only on construction, then
    :meth:`validate` runs, so an instance can never hold an invalid graph.
    """

    neighbors: np.ndarray
    weights: np.ndarray
    mask: np.ndarray
    leader: np.ndarray
    directed: bool
    name: str = "custom"

    def __post_init__(self) -> None:
        for field, kind, dtype in (
            ("neighbors", "iu", np.int64),
            ("weights", "iuf", np.float64),
            ("mask", "b", np.bool_),
            ("leader", "iuf", np.float64),
        ):
            value = np.asarray(getattr(self, field))
            if value.dtype.kind not in kind:
                raise TypeError(
                    f"topology: {field} has dtype {value.dtype}; expected {np.dtype(dtype).name}"
                )
            # Copy so later mutation of the caller's array cannot bypass validation.
            value = np.array(value, dtype=dtype, copy=True)
            value.setflags(write=False)
            object.__setattr__(self, field, value)
        object.__setattr__(self, "directed", V.check_bool(self.directed, "topology", "directed"))
        V.check_str(self.name, "topology", "name")
        self.validate()

    # ------------------------------------------------------------------ sizes
    @property
    def n_agents(self) -> int:
        """Number of agents n."""
        return int(self.leader.shape[0])

    @property
    def max_in_degree(self) -> int:
        """Padded width K (largest number of in-neighbours of any agent)."""
        return int(self.neighbors.shape[1])

    # ---------------------------------------------------------- dense views
    def adjacency(self) -> np.ndarray:
        """Dense adjacency ``A``, shape ``(n, n)`` float64 (O(n^2) memory)."""
        n = self.n_agents
        a = np.zeros((n, n), dtype=np.float64)
        rows, slots = np.nonzero(self.mask)
        a[rows, self.neighbors[rows, slots]] = self.weights[rows, slots]
        return a

    def laplacian(self) -> np.ndarray:
        """Dense Laplacian ``L = D - A``, shape ``(n, n)`` float64."""
        return np.diag(self.in_degree()) - self.adjacency()

    def in_degree(self) -> np.ndarray:
        """Weighted in-degrees ``d_i = sum_j A[i, j]``, shape ``(n,)`` float64."""
        # Padded slots hold weight 0.0, so they do not contribute.
        return self.weights.sum(axis=1)

    def edges(self) -> np.ndarray:
        """Undirected pairs ``(i, j)``, ``i < j``, with ``A[i, j] > 0`` or ``A[j, i] > 0``.

        Returns:
            ``(E, 2)`` int64 array sorted lexicographically (``(0, 2)`` if
            there are no edges).
        """
        rows, slots = np.nonzero(self.mask)
        cols = self.neighbors[rows, slots]
        pairs = np.stack([np.minimum(rows, cols), np.maximum(rows, cols)], axis=1)
        if pairs.shape[0] == 0:
            return np.zeros((0, 2), dtype=np.int64)
        return np.unique(pairs.astype(np.int64), axis=0)

    # ------------------------------------------------------------ validation
    def validate(self) -> None:
        """Check shapes, weights, self-loops, leader links and reachability.

        Raises:
            ValueError: naming the offending field, agent or entry.
        """
        nb, w, m, b = self.neighbors, self.weights, self.mask, self.leader
        if b.ndim != 1 or b.shape[0] < 1:
            raise ValueError(
                f"topology: leader must have shape (n,) with n >= 1, got shape {b.shape}"
            )
        n = b.shape[0]
        for field, arr in (("neighbors", nb), ("weights", w), ("mask", m)):
            if arr.ndim != 2 or arr.shape[0] != n:
                raise ValueError(
                    f"topology: {field} must have shape (n, K) = ({n}, K) to match "
                    f"leader of shape ({n},), got shape {arr.shape}"
                )
        if not (nb.shape == w.shape == m.shape):
            raise ValueError(
                "topology: neighbors, weights and mask must have the same shape, got "
                f"{nb.shape}, {w.shape} and {m.shape}"
            )
        k = nb.shape[1]
        if k == 0 and n > 1:
            raise ValueError(
                f"topology: max_in_degree K = 0 with n = {n} agents; "
                "only a single agent may have no neighbours"
            )

        bad = ~np.isfinite(b) | (b < 0) | (b > MAX_WEIGHT)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"topology: leader weight b[{i}] = {b[i]}; leader weights must be finite, "
                f">= 0 and <= {MAX_WEIGHT:g}"
            )
        if not (b > 0).any():
            raise ValueError(
                "topology: no agent receives the leader (all b_i == 0); "
                "Assumption 3 needs at least one agent with b_i > 0"
            )

        padded = ~m
        if (nb[padded] != 0).any() or (w[padded] != 0.0).any():
            i, s = (int(v[0]) for v in np.nonzero(padded & ((nb != 0) | (w != 0.0))))
            raise ValueError(
                f"topology: padded slot neighbors[{i}, {s}] (mask False) holds index "
                f"{nb[i, s]} and weight {w[i, s]}; padded slots must hold 0 and 0.0"
            )
        rows, slots = np.nonzero(m)
        cols = nb[rows, slots]
        vals = w[rows, slots]
        out = (cols < 0) | (cols >= n)
        if out.any():
            e = int(np.flatnonzero(out)[0])
            raise ValueError(
                f"topology: neighbors[{rows[e]}, {slots[e]}] = {cols[e]} is not an "
                f"agent index; allowed 0..{n - 1}"
            )
        bad = ~np.isfinite(vals) | (vals <= 0) | (vals > MAX_WEIGHT)
        if bad.any():
            e = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"topology: weight A[{rows[e]}, {cols[e]}] = {vals[e]}; edge weights "
                f"must be finite, > 0 and <= {MAX_WEIGHT:g} (drop the edge instead of using 0)"
            )
        loops = cols == rows
        if loops.any():
            e = int(np.flatnonzero(loops)[0])
            raise ValueError(
                f"topology: agent {rows[e]} has a self-loop (A[{rows[e]}, {rows[e]}] = "
                f"{vals[e]}); the diagonal must be zero"
            )

        keys = rows.astype(np.int64) * n + cols
        order = np.argsort(keys, kind="stable")
        sk = keys[order]
        dup = np.flatnonzero(sk[1:] == sk[:-1])
        if dup.size:
            i, j = divmod(int(sk[dup[0]]), n)
            raise ValueError(
                f"topology: agent {i} lists in-neighbour {j} more than once; "
                "each edge j -> i may appear in one slot only"
            )

        if not self.directed:
            self._check_symmetric(sk, vals[order], n)
            self._check_connected(rows, cols, n)
        else:
            self._check_reachable(rows, cols, n)

    def _check_symmetric(self, sorted_keys: np.ndarray, sorted_vals: np.ndarray, n: int) -> None:
        i, j = np.divmod(sorted_keys, n)
        rev = j * n + i
        pos = np.searchsorted(sorted_keys, rev)
        pos_c = np.minimum(pos, max(sorted_keys.size - 1, 0))
        found = (pos < sorted_keys.size) & (sorted_keys[pos_c] == rev)
        same = found & (sorted_vals[pos_c] == sorted_vals)
        if not same.all():
            e = int(np.flatnonzero(~same)[0])
            back = sorted_vals[pos_c[e]] if found[e] else 0.0
            raise ValueError(
                f"topology: directed=False but A is not symmetric: "
                f"A[{i[e]}, {j[e]}] = {sorted_vals[e]} while A[{j[e]}, {i[e]}] = {back}; "
                "use directed=True or make the weights symmetric"
            )

    @staticmethod
    def _components(rows: np.ndarray, cols: np.ndarray, n: int) -> list[list[int]]:
        # Symmetric graph: in-neighbour lists are also out-neighbour lists.
        adj = _out_lists(sources=cols, targets=rows, n=n)
        label = np.full(n, -1, dtype=np.int64)
        comps: list[list[int]] = []
        for start in range(n):
            if label[start] >= 0:
                continue
            label[start] = len(comps)
            members = _bfs(adj, np.array([start]), label, len(comps))
            comps.append(sorted(members))
        return comps

    def _check_connected(self, rows: np.ndarray, cols: np.ndarray, n: int) -> None:
        comps = self._components(rows, cols, n)
        if len(comps) > 1:
            shown = "; ".join(_fmt_agents(c) for c in comps[:_MAX_LISTED])
            more = "" if len(comps) <= _MAX_LISTED else f"; ... ({len(comps)} in total)"
            raise ValueError(
                f"topology: undirected graph is not connected; it has {len(comps)} "
                f"components: {shown}{more}; agent {comps[1][0]} is unreachable from "
                f"agent {comps[0][0]}"
            )

    def _check_reachable(self, rows: np.ndarray, cols: np.ndarray, n: int) -> None:
        # Information flows j -> i for A[i, j] > 0, so j's out-list contains i.
        adj = _out_lists(sources=cols, targets=rows, n=n)
        roots = np.flatnonzero(self.leader > 0)
        seen = np.full(n, -1, dtype=np.int64)
        seen[roots] = 0
        _bfs(adj, roots, seen, 0)
        unreachable = np.flatnonzero(seen < 0)
        if unreachable.size:
            raise ValueError(
                f"topology: agents {_fmt_agents(unreachable)} are not reachable from the "
                f"leader-linked agents {_fmt_agents(roots)} following edges j -> i "
                "(A[i, j] > 0); every agent needs a directed path from an agent with b_i > 0"
            )


def _out_lists(sources: np.ndarray, targets: np.ndarray, n: int) -> list[np.ndarray]:
    """CSR-style out-neighbour lists: element ``s`` holds targets of edges from ``s``."""
    order = np.argsort(sources, kind="stable")
    counts = np.bincount(sources, minlength=n)
    return np.split(targets[order], np.cumsum(counts)[:-1])


def _bfs(adj: list[np.ndarray], starts: np.ndarray, label: np.ndarray, value: int) -> list[int]:
    """Breadth-first search in O(n + E); marks reached agents with ``value`` in ``label``.

    ``starts`` must already be marked.  Returns the reached agents (including starts).
    """
    queue = deque(int(s) for s in starts)
    reached = list(queue)
    while queue:
        nbrs = adj[queue.popleft()]
        new = nbrs[label[nbrs] < 0]
        if new.size:
            label[new] = value
            new_list = new.tolist()
            queue.extend(new_list)
            reached.extend(new_list)
    return reached


# ---------------------------------------------------------------- arg checks
def _check_weight(weight: object, who: str) -> float:
    return V.check_real(weight, who, "weight", low=0.0, low_open=True, high=MAX_WEIGHT)


def _as_array(value: object, who: str, field: str) -> np.ndarray:
    """``np.asarray(value)``, with ragged nesting reported under the argument's name."""
    try:
        return np.asarray(value)
    except (ValueError, TypeError):
        raise ValueError(
            f"{who}: {field} = {V.show(value)} is not a rectangular array of numbers"
        ) from None


def _leader_vector(leader: LeaderSpec, n: int, who: str) -> np.ndarray:
    """Turn a leader spec into ``b`` of shape ``(n,)``.

    An int is one agent index with ``b = 1``; a float ndarray of shape ``(n,)``
    is the weight vector itself; any other sequence (list, tuple, int ndarray)
    is a collection of agent indices that each get ``b = 1``.
    """
    b = np.zeros(n, dtype=np.float64)
    if isinstance(leader, np.ndarray) and leader.dtype.kind == "f":
        if leader.shape != (n,):
            raise ValueError(
                f"{who}: leader weight array has shape {leader.shape}; expected ({n},)"
            )
        return leader.astype(np.float64, copy=True)
    if isinstance(leader, (numbers.Integral, np.integer)) and not isinstance(
        leader, (bool, np.bool_)
    ):
        b[V.check_agent_index(leader, n, who, "leader")] = 1.0
        return b
    if isinstance(leader, (Sequence, np.ndarray)) and not isinstance(leader, str):
        idx = [V.check_agent_index(v, n, who, "leader index") for v in leader]
        if not idx:
            raise ValueError(f"{who}: leader index list is empty; give at least one agent")
        if len(set(idx)) != len(idx):
            raise ValueError(f"{who}: leader indices {idx} contain duplicates")
        b[idx] = 1.0
        return b
    raise TypeError(
        f"{who}: leader must be an int, a sequence of agent indices or a float "
        f"array of shape ({n},), got {type(leader).__name__}"
    )


def _build(
    n: int,
    src: np.ndarray,
    dst: np.ndarray,
    w: np.ndarray,
    b: np.ndarray,
    *,
    directed: bool,
    name: str,
) -> Topology:
    """Pack directed edges ``src -> dst`` (``A[dst, src] = w``) into padded arrays."""
    src = np.asarray(src, dtype=np.int64)
    dst = np.asarray(dst, dtype=np.int64)
    w = np.asarray(w, dtype=np.float64)
    order = np.lexsort((src, dst))
    src, dst, w = src[order], dst[order], w[order]
    counts = np.bincount(dst, minlength=n) if dst.size else np.zeros(n, dtype=np.int64)
    k = int(counts.max()) if n else 0
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(dst.size) - starts[dst]
    neighbors = np.zeros((n, k), dtype=np.int64)
    weights = np.zeros((n, k), dtype=np.float64)
    mask = np.zeros((n, k), dtype=bool)
    neighbors[dst, slot] = src
    weights[dst, slot] = w
    mask[dst, slot] = True
    return Topology(neighbors, weights, mask, b, directed=directed, name=name)


def _both_ways(src: np.ndarray, dst: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, ...]:
    return (np.concatenate([src, dst]), np.concatenate([dst, src]), np.concatenate([w, w]))


# ------------------------------------------------------------------ builders
def paper() -> Topology:
    """The paper's Section 4 graph: 3 agents, undirected path 0 - 1 - 2, b = (1, 0, 0)."""
    src = np.array([0, 1])
    dst = np.array([1, 2])
    s, d, w = _both_ways(src, dst, np.ones(2))
    return _build(3, s, d, w, np.array([1.0, 0.0, 0.0]), directed=False, name="paper")


def chain(
    n: int, *, directed: bool = False, leader: LeaderSpec = 0, weight: float = 1.0
) -> Topology:
    """Path graph 0 - 1 - ... - (n-1); directed means agent i receives from i - 1."""
    n = V.check_agent_count(n, "chain")
    directed = V.check_bool(directed, "chain", "directed")
    weight = _check_weight(weight, "chain")
    b = _leader_vector(leader, n, "chain")
    src = np.arange(n - 1)
    dst = src + 1
    w = np.full(n - 1, weight)
    if not directed:
        src, dst, w = _both_ways(src, dst, w)
    return _build(n, src, dst, w, b, directed=bool(directed), name="chain")


def ring(
    n: int, *, directed: bool = False, leader: LeaderSpec = 0, weight: float = 1.0
) -> Topology:
    """Cycle graph on n >= 3 agents; directed means i receives from (i - 1) mod n."""
    # n <= 2 would make the closing edge duplicate the path edge; use chain() there.
    n = V.check_agent_count(n, "ring", minimum=3)
    directed = V.check_bool(directed, "ring", "directed")
    weight = _check_weight(weight, "ring")
    b = _leader_vector(leader, n, "ring")
    src = np.arange(n)
    dst = (src + 1) % n
    w = np.full(n, weight)
    if not directed:
        src, dst, w = _both_ways(src, dst, w)
    return _build(n, src, dst, w, b, directed=bool(directed), name="ring")


def star(
    n: int,
    *,
    hub: int = 0,
    directed: bool = False,
    leader: LeaderSpec | None = None,
    weight: float = 1.0,
) -> Topology:
    """Star with centre ``hub``; directed means leaves receive from the hub only.

    ``leader=None`` links the leader to the hub.
    """
    n = V.check_agent_count(n, "star")
    hub = V.check_agent_index(hub, n, "star", "hub")
    directed = V.check_bool(directed, "star", "directed")
    weight = _check_weight(weight, "star")
    b = _leader_vector(hub if leader is None else leader, n, "star")
    dst = np.delete(np.arange(n), hub)
    src = np.full(n - 1, hub)
    w = np.full(n - 1, weight)
    if not directed:
        src, dst, w = _both_ways(src, dst, w)
    return _build(n, src, dst, w, b, directed=bool(directed), name="star")


def complete(n: int, *, leader: LeaderSpec = 0, weight: float = 1.0) -> Topology:
    """Undirected complete graph (K = n - 1, so O(n^2) storage by nature)."""
    n = V.check_agent_count(n, "complete")
    weight = _check_weight(weight, "complete")
    b = _leader_vector(leader, n, "complete")
    dst, src = np.nonzero(~np.eye(n, dtype=bool))
    return _build(n, src, dst, np.full(src.size, weight), b, directed=False, name="complete")


def random_connected(
    n: int,
    *,
    edge_probability: float,
    seed: int,
    directed: bool = False,
    leader: LeaderSpec = 0,
    weight: float = 1.0,
) -> Topology:
    """Random connected graph: a random spanning tree plus extra random edges.

    The tree is grown by random attachment from a leader-linked root (each new
    agent attaches to a uniformly chosen earlier agent); tree edges point away
    from the root, so a directed graph is always reachable from the leader.
    Each remaining candidate edge (unordered pair if undirected, ordered
    ``src -> dst`` pair if directed) is then added independently with
    probability ``edge_probability``: the number of extra edges is drawn from
    the binomial law and the edges are sampled without replacement by
    rejection, so memory is O(n + E), not O(n^2).

    Args:
        n: number of agents (>= 1).
        edge_probability: in [0, 1].
        seed: seed for ``numpy.random.default_rng``; same seed, same graph.
    """
    who = "random_connected"
    n = V.check_agent_count(n, who)
    directed = V.check_bool(directed, who, "directed")
    weight = _check_weight(weight, who)
    edge_probability = V.check_real(edge_probability, who, "edge_probability", low=0.0, high=1.0)
    seed = V.check_int(seed, who, "seed", low=0)
    b = _leader_vector(leader, n, who)
    rng = np.random.default_rng(seed)

    root = int(np.flatnonzero(b > 0)[0]) if (b > 0).any() else 0
    others = np.delete(np.arange(n), root)
    order = np.concatenate([[root], rng.permutation(others)]).astype(np.int64)
    # Agent order[k] (k >= 1) attaches to a uniformly random earlier agent.
    parent_pos = (rng.random(n - 1) * np.arange(1, n)).astype(np.int64)
    tree_src = order[parent_pos]
    tree_dst = order[1:]

    if directed:
        tree_keys = tree_src * n + tree_dst
        n_candidates = n * (n - 1) - (n - 1)
    else:
        tree_keys = np.minimum(tree_src, tree_dst) * n + np.maximum(tree_src, tree_dst)
        n_candidates = n * (n - 1) // 2 - (n - 1)
    m = int(rng.binomial(n_candidates, edge_probability)) if n_candidates > 0 else 0
    extra = _sample_pairs(rng, n, m, n_candidates, tree_keys, directed=directed)
    src = np.concatenate([tree_src, extra // n])
    dst = np.concatenate([tree_dst, extra % n])
    w = np.full(src.size, weight)
    if not directed:
        src, dst, w = _both_ways(src, dst, w)
    return _build(n, src, dst, w, b, directed=bool(directed), name="random_connected")


def _sample_pairs(
    rng: np.random.Generator,
    n: int,
    m: int,
    n_candidates: int,
    excluded: np.ndarray,
    *,
    directed: bool,
) -> np.ndarray:
    """``m`` distinct uniform pair keys ``src * n + dst`` not in ``excluded``."""
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    if 2 * m > n_candidates:
        # Dense case: the output is O(n^2) anyway, so enumerating is affordable
        # and avoids rejection sampling with a low acceptance rate.
        i, j = np.nonzero(~np.eye(n, dtype=bool))
        if not directed:
            keep = i < j
            i, j = i[keep], j[keep]
        keys = i.astype(np.int64) * n + j
        keys = keys[~np.isin(keys, excluded)]
        return rng.choice(keys, size=m, replace=False)
    chosen = np.zeros(0, dtype=np.int64)
    while chosen.size < m:
        draws = 2 * (m - chosen.size) + 16
        i = rng.integers(0, n, size=draws)
        j = rng.integers(0, n, size=draws)
        keep = i != j
        i, j = i[keep], j[keep]
        if not directed:
            i, j = np.minimum(i, j), np.maximum(i, j)
        keys = i * n + j
        keys = keys[~np.isin(keys, excluded)]
        pool = np.concatenate([chosen, keys])
        # Keep first occurrences in draw order so the trimmed sample stays uniform.
        _, first = np.unique(pool, return_index=True)
        chosen = pool[np.sort(first)][:m]
    return chosen


def from_edges(
    n: int,
    edges: Sequence[tuple[int, int]] | np.ndarray,
    *,
    directed: bool = False,
    leader: LeaderSpec = 0,
    weights: Sequence[float] | np.ndarray | None = None,
) -> Topology:
    """Build from an edge list of ``(src, dst)`` pairs: ``dst`` receives from ``src``.

    Each pair sets ``A[dst, src] = w``; for ``directed=False`` also
    ``A[src, dst] = w``.  ``weights`` is ``(E,)`` (default all 1.0).
    Repeating a pair (or, undirected, giving both ``(i, j)`` and ``(j, i)``)
    is an error.
    """
    who = "from_edges"
    n = V.check_agent_count(n, who)
    directed = V.check_bool(directed, who, "directed")
    e = _as_array(edges, who, "edges")
    if e.size == 0:
        e = np.zeros((0, 2), dtype=np.int64)
    if e.ndim != 2 or e.shape[1] != 2:
        raise ValueError(f"{who}: edges must have shape (E, 2) of (src, dst), got {e.shape}")
    if e.dtype.kind not in "iu":
        raise TypeError(f"{who}: edges must hold integer agent indices, got dtype {e.dtype}")
    e = e.astype(np.int64)
    bad = (e < 0) | (e >= n)
    if bad.any():
        r = int(np.flatnonzero(bad.any(axis=1))[0])
        raise ValueError(
            f"{who}: edge {r} = ({e[r, 0]}, {e[r, 1]}) has an agent index outside 0..{n - 1}"
        )
    if weights is None:
        w = np.ones(e.shape[0])
    else:
        w = _as_array(weights, who, "weights")
        if w.dtype.kind not in "iuf":
            raise TypeError(f"{who}: weights must be real numbers, got dtype {w.dtype}")
        if w.shape != (e.shape[0],):
            raise ValueError(
                f"{who}: weights has shape {w.shape}; expected ({e.shape[0]},), one per edge"
            )
        w = w.astype(np.float64)
    src, dst = e[:, 0], e[:, 1]
    keys = src * n + dst if directed else np.minimum(src, dst) * n + np.maximum(src, dst)
    order = np.argsort(keys, kind="stable")
    dup = np.flatnonzero(keys[order][1:] == keys[order][:-1])
    if dup.size:
        a, c = order[dup[0]], order[dup[0] + 1]
        raise ValueError(
            f"{who}: edge {c} = ({src[c]}, {dst[c]}) duplicates edge {a} = "
            f"({src[a]}, {dst[a]})" + ("" if directed else " (undirected graph)")
        )
    b = _leader_vector(leader, n, who)
    if not directed:
        src, dst, w = _both_ways(src, dst, w)
    return _build(n, src, dst, w, b, directed=bool(directed), name="custom")


def from_adjacency(
    A: np.ndarray | Sequence[Sequence[float]],
    b: np.ndarray | Sequence[float],
    *,
    name: str = "custom",
) -> Topology:
    """Build from a dense ``(n, n)`` adjacency ``A`` and leader weights ``b`` ``(n,)``.

    ``directed`` is inferred as ``not np.array_equal(A, A.T)``.
    """
    who = "from_adjacency"
    a = _as_array(A, who, "A")
    bb = _as_array(b, who, "b")
    for field, arr in (("A", a), ("b", bb)):
        if arr.dtype.kind not in "iuf":
            raise TypeError(f"{who}: {field} must hold real numbers, got dtype {arr.dtype}")
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"{who}: A must be square (n, n), got shape {a.shape}")
    n = a.shape[0]
    if n < 1:
        raise ValueError(f"{who}: A has shape {a.shape}; allowed n >= 1")
    if bb.shape != (n,):
        raise ValueError(f"{who}: b has shape {bb.shape}; expected ({n},) to match A {a.shape}")
    a = a.astype(np.float64)
    bad = ~np.isfinite(a) | (a < 0)
    if bad.any():
        i, j = (int(v[0]) for v in np.nonzero(bad))
        raise ValueError(f"{who}: A[{i}, {j}] = {a[i, j]}; entries must be finite and >= 0")
    diag = np.diagonal(a)
    if (diag != 0).any():
        i = int(np.flatnonzero(diag)[0])
        raise ValueError(
            f"topology: agent {i} has a self-loop (A[{i}, {i}] = {a[i, i]}); "
            "the diagonal must be zero"
        )
    dst, src = np.nonzero(a)
    directed = not np.array_equal(a, a.T)
    return _build(n, src, dst, a[dst, src], bb.astype(np.float64), directed=directed, name=name)


# The builders of the scenario files' [topology] kinds, by kind, each called as
# ``builder(n, **arguments)`` (but "paper", which takes none); "adjacency" (an
# explicit A and b) goes through from_adjacency. A new kind is a builder above
# plus its line here; :func:`make` and the scenario files then know it.
BUILDERS = {
    "paper": paper,
    "chain": chain,
    "ring": ring,
    "star": star,
    "complete": complete,
    "random": random_connected,
    "edges": from_edges,
}


#: Every ``[topology] kind`` of the scenario files.
KINDS = (*BUILDERS, "adjacency")


def make(kind: str, n: int, *, where: str = "topology", **arguments: Any) -> Topology:
    """The graph of ``[topology] kind`` for ``n`` agents, from that kind's arguments.

    ``kind`` is one of :data:`KINDS`: a :data:`BUILDERS` entry (called as
    ``builder(n, **arguments)``; ``"paper"`` takes none) or ``"adjacency"``
    (arguments ``adjacency``, n x n, and ``leader_weights``, n). ``where`` names
    the config location in errors. ValueError when the graph has not ``n`` agents.
    """
    V.check_choice(kind, f"{where}.kind", sorted(KINDS))
    per = f"one per agent, n_agents = {n}"
    try:
        if kind == "paper":
            if arguments:
                raise ValueError(f"kind 'paper' takes no arguments, got {sorted(arguments)}")
            topo = paper()
        elif kind == "adjacency":
            V.check_table(arguments, where, {"adjacency", "leader_weights"})
            topo = from_adjacency(
                V.check_array(arguments["adjacency"], f"{where}.adjacency", (n, n), describe=per),
                V.check_array(
                    arguments["leader_weights"], f"{where}.leader_weights", (n,), describe=per
                ),
            )
        elif kind == "edges":
            topo = from_edges(n, arguments.pop("edges"), **arguments)
        else:
            topo = BUILDERS[kind](n, **arguments)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where} (kind {kind!r}, n_agents = {n}): {exc}") from None
    except KeyError as exc:
        raise ValueError(f"{where} (kind {kind!r}): missing key {exc.args[0]!r}") from None
    if topo.n_agents != n:
        raise ValueError(f"{where}: kind {kind!r} has {topo.n_agents} agents but n_agents = {n}")
    return topo
