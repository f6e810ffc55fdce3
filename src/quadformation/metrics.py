"""Pure metrics over logged rollouts (arrays over time)."""

from __future__ import annotations

import numpy as np

from ._types import FloatArray

# A run counts as diverged when it crashed, went non-finite, or its steady-state
# error (RMS of max(E_f, E_c) over the final window) exceeds this, in metres.
DIVERGENCE_ERROR = 1.0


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


def min_separation(positions: FloatArray) -> float:
    """Smallest distance between any two agents over time, m. positions (T, n, 3)."""
    n = positions.shape[1]
    if n < 2:
        return float("inf")
    best = np.inf
    for i in range(n - 1):  # O(T·n²) memory-light loop
        d = np.linalg.norm(positions[:, i + 1 :] - positions[:, i : i + 1], axis=-1)
        best = min(best, float(np.min(d)))
    return best


def adjacent_distances(positions: FloatArray, edges: np.ndarray) -> FloatArray:
    """Distances ‖p_i − p_j‖ over time for each edge, (T, E)."""
    return np.linalg.norm(positions[:, edges[:, 0]] - positions[:, edges[:, 1]], axis=-1)
