"""Local observations: what agent i would be told by its graph neighbours.

Each agent's observation is one flat float32 vector with this layout
(``ObsLayout`` gives the slices; ``ObsLayout.split`` names the parts)::

    own_velocity      (3)  v_i, m/s (world frame)
    own_attitude      (3)  Φ_i = (φ, θ, ψ), rad
    own_rates         (3)  Φ̇_i, rad/s
    realised_control  (3)  (10) over the last period, mean of T_i/m°·n̂(Φ_i) − g·e_z, m/s²
    reference_accel   (3)  χ̈_d(t), broadcast to all agents (needed by (23)), m/s²
    leader_weight     (1)  b_i
    leader_error      (3)  p_i − χ_d − Δ_i + mean_j Δ_j, m        (zeros when b_i = 0)
    leader_velocity   (3)  v_i − χ̇_d, m/s                         (zeros when b_i = 0)
    previous_action   (A)  the action applied in the last step (zeros after reset)
    neighbours        (8K) per in-neighbour slot k (padded to the max in-degree K):
                           [mask, a_ij, p_i − p_j − (Δ_i − Δ_j) (3), v_i − v_j (3)]
    absolute          (9)  optional: p_i, χ_d, χ̇_d
    neighbour_age     (K)  with [comms]: age of each slot's data, s (0 where padded)
    leader_age        (1)  with [comms]: age of the leader data, s (0 when b_i = 0)

With ``[comms]`` (:mod:`quadformation.sim.comms`), p_j, v_j and χ_d, χ̇_d are the
last values received (``Received``), and the mask, a_ij and b_i those of the
graph in force; K is the largest in-degree over the graphs. Without it they are
the live values of the ``[topology]``.

Sensor noise (``Scenario.sensor_noise``) adds white Gaussian noise per entry:
position std on the position errors, velocity std on velocities and velocity
errors, attitude std on angles, rate std on rates. Padded neighbour slots and
the leader terms of an agent without a leader link stay exactly 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import prange

from .. import _obs_layout as L
from .._compile import PARALLEL_BATCH, serial_and_threaded
from .._types import Float32Array, FloatArray
from ..scenario import Scenario
from ..sim.comms import CommsModel, Received

_PARTS_FIXED = L.FIXED
SLOT = L.SLOT


@dataclass(frozen=True)
class ObsLayout:
    """Offsets of each part of an agent's observation vector."""

    max_in_degree: int
    action_dim: int
    absolute: bool
    comms: bool = False

    @property
    def prev_action(self) -> int:
        return L.PREVIOUS_ACTION

    @property
    def neighbours(self) -> int:
        return L.PREVIOUS_ACTION + self.action_dim

    @property
    def absolute_start(self) -> int:
        return self.neighbours + SLOT * self.max_in_degree

    @property
    def comms_start(self) -> int:
        return self.absolute_start + (L.ABSOLUTE if self.absolute else 0)

    @property
    def size(self) -> int:
        return self.comms_start + (self.max_in_degree + 1 if self.comms else 0)

    def parts(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, width in _PARTS_FIXED:
            out[name] = slice(start, start + width)
            start += width
        out["previous_action"] = slice(self.prev_action, self.neighbours)
        out["neighbours"] = slice(self.neighbours, self.absolute_start)
        if self.absolute:
            out["absolute"] = slice(self.absolute_start, self.comms_start)
        if self.comms:
            ages = self.comms_start + self.max_in_degree
            out["neighbour_age"] = slice(self.comms_start, ages)
            out["leader_age"] = slice(ages, ages + 1)
        return out

    def split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Name the parts of an observation (..., size); neighbours become (..., K, 8)."""
        obs = np.asarray(obs)
        if obs.shape[-1] != self.size:
            raise ValueError(
                f"observation has {obs.shape[-1]} entries; this layout has {self.size}"
            )
        out = {k: obs[..., s] for k, s in self.parts().items()}
        out["neighbours"] = out["neighbours"].reshape(*obs.shape[:-1], self.max_in_degree, SLOT)
        return out

    def weighted_slot_errors(self, obs: np.ndarray, slots: np.ndarray | None = None) -> np.ndarray:
        """mask_k·a_ik·(position_error_k, velocity_error_k) of each neighbour slot k of
        observations (..., size), in their dtype: (..., K, 6) (m, then m/s).
        ``slots``: (..., K) bool, the others set to 0 (None: all)."""
        view = self.split(obs)["neighbours"]  # (..., K, SLOT)
        gain = view[..., L.SLOT_MASK] * view[..., L.SLOT_WEIGHT]
        if slots is not None:
            gain = np.where(slots, gain, 0)
        return gain[..., None] * view[..., L.SLOT_POSITION : L.SLOT]

    def consensus_errors(self, obs: np.ndarray, slots: np.ndarray | None = None) -> np.ndarray:
        """Σ_k of :meth:`weighted_slot_errors`: (..., 6), the neighbour part of the
        agent's consensus errors (m, then m/s). ``slots``: sum only those (None: all)."""
        return self.weighted_slot_errors(obs, slots).sum(axis=-2)

    def noise_std(self, noise: object) -> FloatArray:
        """Per-entry noise standard deviation (size,) for a ``SensorNoise``."""
        std = np.zeros(self.size)
        p = self.parts()
        std[p["own_velocity"]] = noise.velocity  # type: ignore[attr-defined]
        std[p["own_attitude"]] = noise.attitude  # type: ignore[attr-defined]
        std[p["own_rates"]] = noise.rate  # type: ignore[attr-defined]
        std[p["leader_error"]] = noise.position  # type: ignore[attr-defined]
        std[p["leader_velocity"]] = noise.velocity  # type: ignore[attr-defined]
        for k in range(self.max_in_degree):
            base = self.neighbours + SLOT * k
            pos, vel = base + L.SLOT_POSITION, base + L.SLOT_VELOCITY
            std[pos : pos + 3] = noise.position  # type: ignore[attr-defined]
            std[vel : vel + 3] = noise.velocity  # type: ignore[attr-defined]
        return std


def _observe(
    x,
    pd,
    vd,
    ad,
    offsets,
    mean_offset,
    graph,
    neighbors,
    weights,
    mask,
    leader,
    nsrc,
    nidx,
    lsrc,
    alive,
    u_real,
    prev,
    absolute,
    out,
):
    # Graph g = graph[b] is in force in env b: neighbors, weights, mask (G, n, K) and
    # leader (G, n). Neighbour slot s of agent i reads nsrc[b, nidx[g, i, s], 0:6]
    # (p_j, v_j); agent i's leader terms read lsrc[b, i, 0:6] (χ_d, χ̇_d as held).
    # Without [comms]: one graph, nsrc = x and nidx = neighbors (the live state), and
    # the leader terms read χ_d, χ̇_d (pd, vd) themselves. A neighbour that has left
    # the team (alive[b, j] False, [[failures]]) is not heard: its slot reads as padded.
    nb, na = x.shape[0], x.shape[1]
    K = neighbors.shape[2]
    A = prev.shape[2]
    base_n = L.PREVIOUS_ACTION + A
    size = out.shape[2]
    # Without [comms] and [[failures]], graph, lsrc and alive are None: numba compiles
    # the code that reads them out, and this is the live-state observation.
    for b in prange(nb):
        g = 0 if graph is None else graph[b]
        for i in range(na):
            o = out[b, i]
            y = x[b, i]
            for k in range(3):
                o[L.OWN_VELOCITY + k] = y[3 + k]
                o[L.OWN_ATTITUDE + k] = y[6 + k]
                o[L.OWN_RATES + k] = y[9 + k]
                o[L.REALISED_CONTROL + k] = u_real[b, i, k]
                o[L.REFERENCE_ACCEL + k] = ad[b, k]
            bi = leader[g, i]
            o[L.LEADER_WEIGHT] = bi
            for k in range(3):
                if bi > 0.0:
                    lp = pd[b, k] if lsrc is None else lsrc[b, i, k]
                    lv = vd[b, k] if lsrc is None else lsrc[b, i, 3 + k]
                    o[L.LEADER_ERROR + k] = y[k] - lp - offsets[i, k] + mean_offset[k]  # (13)
                    o[L.LEADER_VELOCITY + k] = y[3 + k] - lv
                else:
                    o[L.LEADER_ERROR + k] = 0.0
                    o[L.LEADER_VELOCITY + k] = 0.0
            for a in range(A):
                o[L.PREVIOUS_ACTION + a] = prev[b, i, a]
            for s in range(K):
                base = base_n + L.SLOT * s
                j = neighbors[g, i, s]
                if mask[g, i, s] and (alive is None or alive[b, j]):
                    yj = nsrc[b, nidx[g, i, s]]
                    o[base + L.SLOT_MASK] = 1.0
                    o[base + L.SLOT_WEIGHT] = weights[g, i, s]
                    for k in range(3):
                        o[base + L.SLOT_POSITION + k] = (
                            y[k] - yj[k] - (offsets[i, k] - offsets[j, k])
                        )
                        o[base + L.SLOT_VELOCITY + k] = y[3 + k] - yj[3 + k]
                else:
                    for k in range(L.SLOT):
                        o[base + k] = 0.0
            if absolute:
                ab = base_n + L.SLOT * K
                for k in range(3):
                    o[ab + k] = y[k]
                    o[ab + 3 + k] = pd[b, k]
                    o[ab + 6 + k] = vd[b, k]
            # A diverged plant (NaN or inf in the state, or a value past float32's
            # range) gives 0 here: the env terminates it (reason "non_finite", or
            # "out_of_bounds" for a finite runaway), and learners' buffers stay
            # finite. In this pass, not in a second one over the whole batch. First
            # a test (loads only), then the fix where one fails: a loop that stores
            # an entry's own value back or 0 becomes masked stores (VMASKMOVPS), which
            # cost several plain ones on AMD Zen 3.
            bad = False
            for k in range(size):
                bad |= not math.isfinite(o[k])
            if bad:
                for k in range(size):
                    if not math.isfinite(o[k]):
                        o[k] = 0.0


# Serial and threaded builds, the threaded one for batches of PARALLEL_BATCH envs
# or more (as the step kernel).
_OBSERVE = serial_and_threaded(_observe)


class Observer:
    """Builds observations for a scenario and layout (a new array per call, float32 by
    default; ``dtype=np.float64`` keeps the values as computed, for control studies).

    ``comms``: the scenario's :class:`~quadformation.sim.comms.CommsModel` when it has
    communication faults (then every call passes what the receivers hold).
    """

    def __init__(
        self,
        scenario: Scenario,
        layout: ObsLayout,
        comms: CommsModel | None = None,
        dtype: type = np.float32,
    ) -> None:
        topo = scenario.topology
        self.layout = layout
        self.dtype = np.dtype(dtype)
        self.comms = comms
        self._offsets = np.ascontiguousarray(scenario.offsets, dtype=np.float64)
        self._mean_offset = self._offsets.mean(axis=0)
        if comms is None:
            self._neighbors = np.ascontiguousarray(topo.neighbors[None], dtype=np.int64)
            self._weights = np.ascontiguousarray(topo.weights[None], dtype=np.float64)
            self._mask = np.ascontiguousarray(topo.mask[None], dtype=np.bool_)
            self._leader = np.ascontiguousarray(topo.leader[None], dtype=np.float64)
            self._source_index = self._neighbors
        else:
            self._neighbors, self._weights = comms.neighbors, comms.weights
            self._mask, self._leader = comms.mask, comms.leader
            self._source_index = np.ascontiguousarray(comms.source_index)
        self._reference = scenario.reference
        std = layout.noise_std(scenario.sensor_noise)
        self._noise = std if np.any(std > 0) else None

    def __call__(
        self,
        x: FloatArray,
        t: FloatArray,
        u_real: FloatArray,
        prev_action: Float32Array,
        rngs: Sequence[np.random.Generator] | None = None,
        reference: tuple[FloatArray, FloatArray, FloatArray] | None = None,
        received: Received | None = None,
        ages: tuple[FloatArray, FloatArray] | None = None,
        alive: np.ndarray | None = None,
    ) -> Float32Array:
        """Observations (B, n, size) float32 for plant state ``x`` at times ``t``; every
        entry finite (a non-finite one, as a diverged plant gives, is 0).

        ``reference`` is χ_d(t), χ̇_d(t), χ̈_d(t) if the caller has evaluated it.
        With comms faults, ``received`` is what the receivers hold and ``ages`` the
        per-slot (B, n, K) and leader (B, n) data ages, s. ``alive`` (B, n): the agents
        still in the team ([[failures]]); a departed agent's observation is all 0 and
        its neighbours no longer hear it. None: everyone.
        """
        pd, vd, ad = self._reference(t) if reference is None else reference
        B = x.shape[0]
        out = np.empty((*x.shape[:2], self.layout.size), dtype=self.dtype)
        if self.comms is None:
            graph, nsrc, lsrc = None, x, None
        else:
            if received is None or ages is None:
                raise ValueError("this scenario has comms faults: pass what the agents received")
            graph, nsrc, lsrc = received.graph, received.neighbours, received.leader
        _OBSERVE[B >= PARALLEL_BATCH](
            x,
            pd,
            vd,
            ad,
            self._offsets,
            self._mean_offset,
            graph,
            self._neighbors,
            self._weights,
            self._mask,
            self._leader,
            nsrc,
            self._source_index,
            lsrc,
            alive,
            u_real,
            prev_action,
            self.layout.absolute,
            out,
        )
        if self.comms is not None:
            parts = self.layout.parts()
            out[..., parts["neighbour_age"]] = ages[0]
            out[..., parts["leader_age"]] = ages[1][..., None]
        if self._noise is not None:
            if rngs is None:
                raise ValueError("this scenario has sensor noise: pass the envs' generators")
            draws = np.stack([rng.standard_normal(out.shape[1:]) for rng in rngs])
            out += (self._noise * draws).astype(self.dtype)
            # Noise is finite, but float32 can overflow near its limit.
            np.nan_to_num(out, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
            self._zero_absent(out)
        if alive is not None:
            out[~alive] = 0.0
        return out

    def _zero_absent(self, out: Float32Array) -> None:
        """Padded neighbour slots and absent leader terms back to 0 after the noise.

        Their flags carry no noise (mask, a_ij and b_i have std 0), so the
        observation's own flags say which entries are absent.
        """
        lay = self.layout
        K = lay.max_in_degree
        slots = out[..., lay.neighbours : lay.neighbours + SLOT * K].reshape(
            *out.shape[:2], K, SLOT
        )
        slots[slots[..., L.SLOT_MASK] == 0.0] = 0.0
        p = lay.parts()
        lead = out[..., p["leader_error"].start : p["leader_velocity"].stop]
        lead[out[..., p["leader_weight"].start] == 0.0] = 0.0
