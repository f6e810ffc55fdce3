"""Pure metrics over logged rollouts (arrays over time)."""

from __future__ import annotations

import numpy as np

from .._types import FloatArray

# A run counts as diverged when it crashed, went non-finite, or its steady-state
# error (RMS of max(E_f, E_c) over the final window) exceeds this, in metres.
DIVERGENCE_ERROR = 1.0
#: T*: the first time after which max(E_f, E_c) stays below this, m (the benchmark's
#: convergence_time, the reproduction's convergence_time_5cm).
CONVERGENCE_THRESHOLD = 0.05
#: The reproduction's tighter T* (convergence_time_1cm), m.
FINE_CONVERGENCE_THRESHOLD = 0.01
#: The "final window" of the steady-state metrics: the last this many seconds.
FINAL_WINDOW = 10.0


def diverged(crashed: bool, steady_error: float) -> bool:
    """The one rule for "diverged": the run crashed (or went non-finite), or its
    steady-state error (RMS of max(E_f, E_c) over the final window, m) is not
    below :data:`DIVERGENCE_ERROR` (NaN counts as not below)."""
    return bool(crashed or not steady_error < DIVERGENCE_ERROR)


def thrust_axes(attitude: FloatArray) -> FloatArray:
    """Unit thrust directions in the world frame, the paper's (2), for ``(..., 3)`` Euler
    angles (φ, θ, ψ) in rad: ``(cφ sθ cψ + sφ sψ, cφ sθ sψ − sφ cψ, cφ cθ)``.

    The numpy twin of the kernels' ``dynamics.thrust_direction`` (a test holds them equal).
    """
    att = np.asarray(attitude, dtype=np.float64)
    phi, theta, psi = att[..., 0], att[..., 1], att[..., 2]
    cph, sph = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    cps, sps = np.cos(psi), np.sin(psi)
    return np.stack([cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth], axis=-1)


def tilt(attitude: FloatArray) -> FloatArray:
    """Angle of the thrust axis from vertical, rad, for ``(..., 3)`` Euler angles:
    ``acos(cφ·cθ)`` (the z component of (2)'s axis)."""
    att = np.asarray(attitude, dtype=np.float64)
    return np.arccos(np.clip(np.cos(att[..., 0]) * np.cos(att[..., 1]), -1.0, 1.0))


def convergence_time(t: FloatArray, error: FloatArray, threshold: float) -> float | None:
    """First time after which ``error`` stays below ``threshold`` to the end (s).

    Returns None if the error is at or above the threshold at the last sample
    (or is non-finite anywhere after the last crossing).
    """
    bad = ~(np.asarray(error) < threshold)
    if bad[-1]:
        return None
    idx = np.flatnonzero(bad)
    return float(t[0]) if idx.size == 0 else float(t[idx[-1] + 1])


def final_window(t: FloatArray, window: float) -> np.ndarray:
    """Boolean mask of the samples in the last ``window`` seconds."""
    return t >= t[-1] - window + 1e-12


def rms(x: FloatArray, mask: np.ndarray | None = None) -> float:
    """Root mean square over time of a (T,) error or (T, ...) vectors (norm over the rest)."""
    x = np.asarray(x, dtype=np.float64)
    if mask is not None:
        x = x[mask]
    sq = x**2 if x.ndim == 1 else np.sum(x.reshape(x.shape[0], -1) ** 2, axis=1)
    return float(np.sqrt(np.mean(sq))) if sq.size else float("nan")


def all_pairs(n: int) -> np.ndarray:
    """Every pair (i, j), i < j, of n agents, (n(n−1)/2, 2)."""
    return np.stack(np.triu_indices(n, 1), axis=1).astype(np.int64).reshape(-1, 2)


def min_pair_distance(positions: FloatArray, pairs: np.ndarray) -> FloatArray:
    """Per row, the smallest ‖p_i − p_j‖ over ``pairs`` (P, 2), for positions (R, n, 3):
    (R,) m (inf when there is no pair)."""
    if len(pairs) == 0:
        return np.full(positions.shape[0], np.inf)
    d = positions[:, pairs[:, 0]] - positions[:, pairs[:, 1]]
    return np.sqrt(np.einsum("rpk,rpk->rp", d, d).min(axis=1))


def min_separation(positions: FloatArray) -> float:
    """Smallest distance between any two agents over time, m. positions (T, n, 3).

    :func:`min_pair_distance` over every pair, a few hundred samples at a time
    (about 32 MB of differences at most, whatever n and T)."""
    pairs = all_pairs(positions.shape[1])
    rows = max(1, 2**22 // max(1, 3 * len(pairs)))
    best = np.inf
    for t0 in range(0, positions.shape[0], rows):
        best = min(best, float(min_pair_distance(positions[t0 : t0 + rows], pairs).min()))
    return best


def adjacent_distances(positions: FloatArray, edges: np.ndarray) -> FloatArray:
    """Distances ‖p_i − p_j‖ over time for each edge, (T, E)."""
    return np.linalg.norm(positions[:, edges[:, 0]] - positions[:, edges[:, 1]], axis=-1)
