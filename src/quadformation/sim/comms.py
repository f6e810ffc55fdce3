"""Communication faults: lost packets, delays and switching graphs (``[comms]``).

What agent i knows of neighbour j is j's last *message*: j's position and
velocity ``(p_j, v_j)`` at the control period it was sent. Each period every
agent broadcasts one, and so does the leader (χ_d, χ̇_d). A directed link j → i
with delay d periods delivers, at period k, the message j sent at period
k − d, unless the link drops it (probability ``packet_loss``; ``leader_loss``
for leader links) or is absent from the graph in force. Otherwise the receiver
keeps what it last got, one period older. At reset every receiver holds the
initial message of each of its links, of age 0.

The graph in force (``[comms.switching]``) decides which links exist, their
weights a_ij and the leader weights b_i in the observation. Errors and rewards
are measured on the scenario's ``[topology]`` whatever graph is in force: the
task does not change when the communication does.

All state is batched over (env, agent, link) and drawn from each env's own
generator (env b from ``rngs[b]``), so env b of a batch reproduces a single env
with the same seed. With every fault off the core does not build this model:
the observation is built from the live state, as without ``[comms]``.

Links are held per *union slot*: agent i's in-neighbours over all graphs,
``union[i, u]``. A graph's observation slot s of agent i is union slot
``slot_union[g, i, s]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._types import FloatArray
from ..scenario import Scenario

#: Entries of a message: p (3), v (3).
MESSAGE = 6


@dataclass(frozen=True)
class Received:
    """What the receivers hold, as the observation kernel reads it.

    ``graph`` (B,) int64: the graph in force per env; ``neighbours`` (B, n·KU, 6):
    held messages, union slot u of agent i at row ``i·KU + u``; ``leader`` (B, n, 6):
    the held leader message (χ_d, χ̇_d) per agent.
    """

    graph: np.ndarray
    neighbours: FloatArray
    leader: FloatArray

    def rows(self, rows: np.ndarray) -> Received:
        return Received(self.graph[rows], self.neighbours[rows], self.leader[rows])


class CommsModel:
    """The static part: graphs in padded form, union slots, delays' ranges."""

    def __init__(self, scenario: Scenario) -> None:
        c = scenario.comms
        period = scenario.time.control_period
        graphs = c.switching.graphs if c.switching is not None else (scenario.topology,)
        n = scenario.n_agents
        G = len(graphs)
        K = max(g.max_in_degree for g in graphs)
        self.n_agents, self.n_graphs, self.max_in_degree = n, G, K
        self.period = period
        union = [
            sorted({int(j) for g in graphs for j in g.neighbors[i][g.mask[i]]}) for i in range(n)
        ]
        KU = max(1, max(len(u) for u in union))
        self.union_size = KU
        self.union = np.zeros((n, KU), np.int64)
        self.union_mask = np.zeros((n, KU), bool)
        for i, u in enumerate(union):
            self.union[i, : len(u)] = u
            self.union_mask[i, : len(u)] = True
        self.neighbors = np.zeros((G, n, K), np.int64)
        self.weights = np.zeros((G, n, K))
        self.mask = np.zeros((G, n, K), bool)
        self.leader = np.zeros((G, n))
        self.slot_union = np.zeros((G, n, K), np.int64)
        self.active = np.zeros((G, n, KU), bool)  # union link in force in graph g
        for gi, g in enumerate(graphs):
            k = g.max_in_degree
            self.neighbors[gi, :, :k] = g.neighbors
            self.weights[gi, :, :k] = g.weights
            self.mask[gi, :, :k] = g.mask
            self.leader[gi] = g.leader
            for i in range(n):
                for s in range(k):
                    if g.mask[i, s]:
                        u = union[i].index(int(g.neighbors[i, s]))
                        self.slot_union[gi, i, s] = u
                        self.active[gi, i, u] = True
        # Kernel index of slot s of agent i in Received.neighbours.
        self.source_index = np.arange(n)[None, :, None] * KU + self.slot_union
        self.packet_loss = float(c.packet_loss)
        self.leader_loss = float(c.leader_loss)
        self.delay = tuple(round(x / period) for x in c.delay)
        self.leader_delay = tuple(round(x / period) for x in c.leader_delay)
        self.history = max(self.delay[1], self.leader_delay[1]) + 1
        sw = c.switching
        self.schedule = None if sw is None or sw.schedule is None else sw.schedule
        self.transition = None
        if sw is not None and sw.transition is not None:
            self.transition = np.cumsum(sw.transition, axis=1)
            self.transition[:, -1] = 1.0  # a row's last bin takes what rounding leaves
        if self.schedule is not None:
            self._times = np.array([t for t, _ in self.schedule])
            self._graphs = np.array([g for _, g in self.schedule], np.int64)

    def scheduled(self, t: FloatArray) -> np.ndarray:
        """The graph a schedule puts in force at times ``t`` (B,)."""
        assert self.schedule is not None
        # A small tolerance: t is a sum of control periods, a switch time a decimal.
        k = np.searchsorted(self._times, np.asarray(t) + 1e-9 * self.period, side="right") - 1
        return self._graphs[k]


class CommsState:
    """The batched part: each receiver's held messages, their ages, the graph in force."""

    def __init__(self, model: CommsModel, batch: int) -> None:
        m = model
        n, KU, H = m.n_agents, m.union_size, m.history
        self.model = m
        self.graph = np.zeros(batch, np.int64)
        self.link_delay = np.zeros((batch, n, KU), np.int64)
        self.leader_delay = np.zeros((batch, n), np.int64)
        self.sent = np.zeros((batch, H, n, MESSAGE))  # ring of broadcasts, period k at k % H
        self.leader_sent = np.zeros((batch, H, MESSAGE))
        self.held = np.zeros((batch, n, KU, MESSAGE))
        self.age = np.zeros((batch, n, KU), np.int64)  # control periods
        self.up = np.zeros((batch, n, KU), bool)  # delivered in the last period
        self.leader_held = np.zeros((batch, n, MESSAGE))
        self.leader_age = np.zeros((batch, n), np.int64)
        self.leader_up = np.zeros((batch, n), bool)

    # -- reset -------------------------------------------------------------------------------
    def reset_rows(
        self,
        rows: np.ndarray,
        x: FloatArray,
        leader: FloatArray,
        t: FloatArray,
        rngs: Sequence[np.random.Generator],
    ) -> None:
        """Envs ``rows`` start over from plant states ``x`` (R, n, 12) and leader
        messages ``leader`` (R, 6); ``rngs`` are those envs' generators (delays drawn
        there, after the env's own reset draws)."""
        m = self.model
        msg = x[:, :, 0:MESSAGE]
        self.graph[rows] = m.scheduled(t) if m.schedule is not None else 0
        self.sent[rows] = msg[:, None]
        self.leader_sent[rows] = leader[:, None]
        self.held[rows] = msg[:, m.union]  # (R, n, KU, 6): union slot u of i holds union[i, u]
        self.leader_held[rows] = leader[:, None, :]
        self.age[rows] = 0
        self.leader_age[rows] = 0
        self.up[rows] = m.active[self.graph[rows]]
        self.leader_up[rows] = m.leader[self.graph[rows]] > 0
        n, KU = m.n_agents, m.union_size
        for r, rng in zip(rows, rngs, strict=True):
            if m.delay[1] > m.delay[0]:
                self.link_delay[r] = rng.integers(m.delay[0], m.delay[1] + 1, size=(n, KU))
            else:
                self.link_delay[r] = m.delay[0]
            if m.leader_delay[1] > m.leader_delay[0]:
                self.leader_delay[r] = rng.integers(
                    m.leader_delay[0], m.leader_delay[1] + 1, size=n
                )
            else:
                self.leader_delay[r] = m.leader_delay[0]

    # -- one control period ------------------------------------------------------------------
    def advance(
        self,
        steps: np.ndarray,
        x: FloatArray,
        leader: FloatArray,
        t: FloatArray,
        rngs: Sequence[np.random.Generator],
        alive: np.ndarray | None = None,
    ) -> None:
        """Period ``steps`` (B,) has just been reached: switch graphs, broadcast, deliver.

        ``x`` (B, n, 12) is the plant state and ``leader`` (B, 6) χ_d, χ̇_d at the
        envs' times ``t``; env b draws its losses and switches from ``rngs[b]``.
        ``alive`` (B, n), with ``[[failures]]``: a drone that has left the team sends
        nothing, so its links deliver nothing and their data age.
        """
        m = self.model
        B = len(steps)
        n, KU, H = m.n_agents, m.union_size, m.history
        if m.schedule is not None:
            self.graph[:] = m.scheduled(t)
        elif m.transition is not None:
            u = np.array([rng.random() for rng in rngs])
            rows = m.transition[self.graph]  # (B, G) cumulative
            self.graph[:] = np.minimum((u[:, None] >= rows).sum(axis=1), m.n_graphs - 1)
        b = np.arange(B)
        slot = steps % H
        self.sent[b, slot] = x[:, :, 0:MESSAGE]
        self.leader_sent[b, slot] = leader

        # Neighbour links: the message sent `delay` periods ago, if it exists, the
        # link is in force and it is not dropped.
        active = m.active[self.graph] & m.union_mask  # (B, n, KU)
        sent_at = steps[:, None, None] - self.link_delay
        ok = active & (sent_at >= 0)
        if alive is not None:
            ok &= alive[b[:, None, None], m.union[None, :, :]]
        if m.packet_loss > 0:
            keep = np.stack([rng.random((n, KU)) for rng in rngs]) >= m.packet_loss
            ok &= keep
        src = self.sent[
            b[:, None, None], np.maximum(sent_at, 0) % H, m.union[None, :, :]
        ]  # (B, n, KU, 6)
        self.held = np.where(ok[..., None], src, self.held)
        self.age = np.where(ok, self.link_delay, self.age + 1)
        self.up = ok

        lead = m.leader[self.graph] > 0  # (B, n)
        lsent_at = steps[:, None] - self.leader_delay
        lok = lead & (lsent_at >= 0)
        if m.leader_loss > 0:
            lok &= np.stack([rng.random(n) for rng in rngs]) >= m.leader_loss
        lsrc = self.leader_sent[b[:, None], np.maximum(lsent_at, 0) % H]  # (B, n, 6)
        self.leader_held = np.where(lok[..., None], lsrc, self.leader_held)
        self.leader_age = np.where(lok, self.leader_delay, self.leader_age + 1)
        self.leader_up = lok

    # -- views -------------------------------------------------------------------------------
    def received(self) -> Received:
        B = self.held.shape[0]
        m = self.model
        return Received(
            self.graph,
            self.held.reshape(B, m.n_agents * m.union_size, MESSAGE),
            self.leader_held,
        )

    def slot_view(self) -> tuple[np.ndarray, FloatArray, np.ndarray, FloatArray]:
        """Per observation slot (B, n, K): link delivered in the last period, data age
        (s); per agent (B, n): leader link delivered, leader data age (s). Padded
        slots and agents without a leader link in force read False and 0."""
        m = self.model
        B = self.graph.shape[0]
        g = self.graph
        mask = m.mask[g]  # (B, n, K)
        u = m.slot_union[g]  # (B, n, K)
        b = np.arange(B)[:, None, None]
        i = np.arange(m.n_agents)[None, :, None]
        up = self.up[b, i, u] & mask
        age = np.where(mask, self.age[b, i, u] * m.period, 0.0)
        lead = m.leader[g] > 0
        return up, age, self.leader_up & lead, np.where(lead, self.leader_age * m.period, 0.0)
