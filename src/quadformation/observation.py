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

Sensor noise (``Scenario.sensor_noise``) adds white Gaussian noise per entry:
position std on the position errors, velocity std on velocities and velocity
errors, attitude std on angles, rate std on rates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import prange

from ._compile import serial_and_threaded
from ._types import Float32Array, FloatArray
from .scenario import Scenario
from .world import PARALLEL_BATCH

SLOT = 8
_PARTS_FIXED = (
    ("own_velocity", 3),
    ("own_attitude", 3),
    ("own_rates", 3),
    ("realised_control", 3),
    ("reference_accel", 3),
    ("leader_weight", 1),
    ("leader_error", 3),
    ("leader_velocity", 3),
)


@dataclass(frozen=True)
class ObsLayout:
    """Offsets of each part of an agent's observation vector."""

    max_in_degree: int
    action_dim: int
    absolute: bool

    @property
    def prev_action(self) -> int:
        return 22

    @property
    def neighbours(self) -> int:
        return 22 + self.action_dim

    @property
    def absolute_start(self) -> int:
        return self.neighbours + SLOT * self.max_in_degree

    @property
    def size(self) -> int:
        return self.absolute_start + (9 if self.absolute else 0)

    def parts(self) -> dict[str, slice]:
        out, start = {}, 0
        for name, width in _PARTS_FIXED:
            out[name] = slice(start, start + width)
            start += width
        out["previous_action"] = slice(self.prev_action, self.neighbours)
        out["neighbours"] = slice(self.neighbours, self.absolute_start)
        if self.absolute:
            out["absolute"] = slice(self.absolute_start, self.size)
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
            std[base + 2 : base + 5] = noise.position  # type: ignore[attr-defined]
            std[base + 5 : base + 8] = noise.velocity  # type: ignore[attr-defined]
        return std


def _observe(
    x,
    pd,
    vd,
    ad,
    offsets,
    mean_offset,
    neighbors,
    weights,
    mask,
    leader,
    u_real,
    prev,
    absolute,
    out,
):
    nb, na = x.shape[0], x.shape[1]
    K = neighbors.shape[1]
    A = prev.shape[2]
    base_n = 22 + A
    size = out.shape[2]
    for b in prange(nb):
        for i in range(na):
            o = out[b, i]
            y = x[b, i]
            for k in range(3):
                o[k] = y[3 + k]
                o[3 + k] = y[6 + k]
                o[6 + k] = y[9 + k]
                o[9 + k] = u_real[b, i, k]
                o[12 + k] = ad[b, k]
            bi = leader[i]
            o[15] = bi
            for k in range(3):
                if bi > 0.0:
                    o[16 + k] = y[k] - pd[b, k] - offsets[i, k] + mean_offset[k]  # (13)
                    o[19 + k] = y[3 + k] - vd[b, k]
                else:
                    o[16 + k] = 0.0
                    o[19 + k] = 0.0
            for a in range(A):
                o[22 + a] = prev[b, i, a]
            for s in range(K):
                base = base_n + 8 * s
                if mask[i, s]:
                    j = neighbors[i, s]
                    yj = x[b, j]
                    o[base] = 1.0
                    o[base + 1] = weights[i, s]
                    for k in range(3):
                        o[base + 2 + k] = y[k] - yj[k] - (offsets[i, k] - offsets[j, k])
                        o[base + 5 + k] = y[3 + k] - yj[3 + k]
                else:
                    for k in range(8):
                        o[base + k] = 0.0
            if absolute:
                ab = base_n + 8 * K
                for k in range(3):
                    o[ab + k] = y[k]
                    o[ab + 3 + k] = pd[b, k]
                    o[ab + 6 + k] = vd[b, k]
            # A diverged plant (NaN or inf in the state, or a value past float32's
            # range) gives 0 here: the env terminates it (reason "non_finite", or
            # "out_of_bounds" for a finite runaway), and learners' buffers stay
            # finite. In this pass, not in a second one over the whole batch.
            for k in range(size):
                if not math.isfinite(o[k]):
                    o[k] = 0.0


# Serial and threaded builds, the threaded one for batches of PARALLEL_BATCH envs
# or more (as the step kernel).
_OBSERVE = serial_and_threaded(_observe)


class Observer:
    """Builds observations for a scenario and layout (a new float32 array per call)."""

    def __init__(self, scenario: Scenario, layout: ObsLayout) -> None:
        topo = scenario.topology
        self.layout = layout
        self._offsets = np.ascontiguousarray(scenario.offsets, dtype=np.float64)
        self._mean_offset = self._offsets.mean(axis=0)
        self._neighbors = np.ascontiguousarray(topo.neighbors, dtype=np.int64)
        self._weights = np.ascontiguousarray(topo.weights, dtype=np.float64)
        self._mask = np.ascontiguousarray(topo.mask, dtype=np.bool_)
        self._leader = np.ascontiguousarray(topo.leader, dtype=np.float64)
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
    ) -> Float32Array:
        """Observations (B, n, size) float32 for plant state ``x`` at times ``t``; every
        entry finite (a non-finite one, as a diverged plant gives, is 0).

        ``reference`` is χ_d(t), χ̇_d(t), χ̈_d(t) if the caller has evaluated it.
        """
        pd, vd, ad = self._reference(t) if reference is None else reference
        out = np.empty((*x.shape[:2], self.layout.size), dtype=np.float32)
        _OBSERVE[x.shape[0] >= PARALLEL_BATCH](
            x,
            pd,
            vd,
            ad,
            self._offsets,
            self._mean_offset,
            self._neighbors,
            self._weights,
            self._mask,
            self._leader,
            u_real,
            prev_action,
            self.layout.absolute,
            out,
        )
        if self._noise is not None:
            if rngs is None:
                raise ValueError("this scenario has sensor noise: pass the envs' generators")
            draws = np.stack([rng.standard_normal(out.shape[1:]) for rng in rngs])
            out += (self._noise * draws).astype(np.float32)
            # Noise is finite, but float32 can overflow near its limit.
            np.nan_to_num(out, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        return out
