"""The benchmark's statistics: which per-episode metrics a row aggregates, and how.

:data:`METRICS` names the per-episode metrics of a benchmark row;
:func:`summarize` turns one metric's values over the episodes into a mean and a
95 % Student-t interval (:func:`t_quantile_975`: scipy's quantile if installed,
else a table for df 1…30 and 1.96 beyond), and :func:`curve_mean` averages the
error curves over the episodes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

#: The per-episode metrics of a benchmark row (``quadformation.studies.benchmark``'s docstring
#: defines each), each aggregated over the episodes by :func:`summarize`.
METRICS = (
    "return",
    "convergence_time",
    "converged_fraction",
    "formation_error_rms",
    "centroid_error_rms",
    "formation_error_rms_final",
    "centroid_error_rms_final",
    "control_effort",
    "peak_thrust",
    "min_separation",
    "crashed",
    "diverged",
)


# Two-sided 95 % Student t quantiles t(0.975, df), df = 1..30.
_T975 = (
    12.706205, 4.302653, 3.182446, 2.776445, 2.570582, 2.446912, 2.364624, 2.306004,
    2.262157, 2.228139, 2.200985, 2.178813, 2.160369, 2.144787, 2.131450, 2.119905,
    2.109816, 2.100922, 2.093024, 2.085963, 2.079614, 2.073873, 2.068658, 2.063899,
    2.059539, 2.055529, 2.051831, 2.048407, 2.045230, 2.042272,
)  # fmt: skip


def t_quantile_975(df: int) -> float:
    """t(0.975, df): scipy if installed, else the table (df ≤ 30) or 1.96."""
    if df < 1:
        raise ValueError(f"df={df!r}: expected a whole number >= 1")
    try:
        from scipy import stats
    except ImportError:
        return _T975[df - 1] if df <= len(_T975) else 1.96
    return float(stats.t.ppf(0.975, df))


def summarize(values: Iterable[float | None]) -> dict[str, Any]:
    """``{"mean", "ci95": [lo, hi]}`` over the m values that are not None:
    ``mean ± t(0.975, m−1)·s/√m`` (s the sample standard deviation); with one value
    the interval is ``[mean, mean]``, with none mean and interval are None."""
    v = np.array([x for x in values if x is not None], dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "ci95": [None, None]}
    mean = float(v.mean())
    if v.size == 1:
        return {"mean": mean, "ci95": [mean, mean]}
    half = t_quantile_975(v.size - 1) * float(v.std(ddof=1)) / math.sqrt(v.size)
    return {"mean": mean, "ci95": [mean - half, mean + half]}


def curve_mean(x: np.ndarray) -> np.ndarray:
    """Mean over episodes (axis 1) of the finite entries; NaN where there are none."""
    ok = np.isfinite(x)
    total = np.where(ok, x, 0.0).sum(axis=1)
    count = ok.sum(axis=1)
    return np.divide(total, count, out=np.full(total.shape, np.nan), where=count > 0)


__all__ = ["METRICS", "curve_mean", "summarize", "t_quantile_975"]
