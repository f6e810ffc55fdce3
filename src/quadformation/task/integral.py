"""A leaky integral of each agent's observed position error: the memory a
memoryless policy needs to cancel a constant disturbance.

An actor that maps the current observation to an action, and is 0 where the
errors are 0, can only hold a constant disturbance (a mass error, a steady
wind) against a standing error: it has no integral action. This module gives it
one, computed from the local observation alone, so it is as local as the
observation itself. Per agent (one row)::

    ξ = b_i·leader_error + Σ_k mask_k·a_ik·position_error_k          (m)
    z ← exp(−Δt/τ)·z + Δt·ξ      at every control period, z = 0 at reset  (m·s)

``ξ`` is the consensus form of the agent's position error (the leader error and
each heard neighbour's relative position error, as the observation carries
them, weighted by b_i and a_ij); ``τ`` is the leak time constant
(``leak_seconds``): with a leak, ``z`` stays bounded under a bounded error
(|z| <= τ·max|ξ|), so a large start does not wind it up without limit, at the
price of a standing error of ``z/τ`` where a pure integral would have none.

:class:`ErrorIntegral` holds ``z`` for a set of rows; the SB3 wrapper
(:class:`~quadformation.envs.integral.ErrorIntegralVecEnv`) and a loaded policy
whose metadata asks for it (``error_integral`` in the model's JSON) both append
``z`` (3 entries) after the observation.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _obs_layout as L
from .observation import ObsLayout

#: Entries appended to each row's observation.
WIDTH = 3


def check_leak_seconds(value: object, where: str) -> float:
    """``leak_seconds`` as a finite float > 0, or a ValueError naming ``where``."""
    bad = isinstance(value, bool) or not isinstance(value, int | float | np.floating)
    if bad or not (0.0 < float(value) < math.inf):  # type: ignore[arg-type]
        raise ValueError(f"{where}={value!r}: must be a finite number of seconds > 0")
    return float(value)  # type: ignore[arg-type]


class ErrorIntegral:
    """``z`` (rows, 3) of the module docstring for ``rows`` observations of ``layout``.

    ``period``: the control period Δt (s). :meth:`reset` zeroes rows (a new
    episode), :meth:`update` integrates one period's observations, and
    :meth:`append` returns the observations with ``z`` after them.
    """

    def __init__(self, layout: ObsLayout, rows: int, period: float, leak_seconds: float) -> None:
        self.leak_seconds = check_leak_seconds(leak_seconds, "error_integral leak_seconds")
        if not (0.0 < period < math.inf):
            raise ValueError(f"control period={period!r}: must be a finite number > 0")
        self.period = float(period)
        self.decay = math.exp(-self.period / self.leak_seconds)
        parts = layout.parts()
        self._b = parts["leader_weight"].start
        self._lead = parts["leader_error"]
        base = layout.neighbours + L.SLOT * np.arange(layout.max_in_degree)
        self._mask, self._weight = base + L.SLOT_MASK, base + L.SLOT_WEIGHT
        self._pos = base[:, None] + L.SLOT_POSITION + np.arange(3)  # (K, 3)
        self.size = layout.size
        self.z = np.zeros((rows, WIDTH), np.float64)

    def error(self, obs: np.ndarray) -> np.ndarray:
        """ξ (rows, 3) of observations (rows, size), m."""
        o = np.asarray(obs, dtype=np.float64)
        xi = o[:, self._b, None] * o[:, self._lead]
        if self._pos.size:
            gain = o[:, self._mask] * o[:, self._weight]  # (rows, K)
            xi = xi + np.einsum("rk,rkj->rj", gain, o[:, self._pos])
        return xi

    def reset(self, rows: np.ndarray | None = None) -> None:
        self.z[slice(None) if rows is None else rows] = 0.0

    def update(self, obs: np.ndarray) -> None:
        """One control period: ``z ← decay·z + Δt·ξ(obs)`` on every row."""
        self._check(obs)
        self.z *= self.decay
        self.z += self.period * self.error(obs)

    def append(self, obs: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """``obs`` (rows, m) with ``z`` (of ``rows``, default all) after it, float32
        (``obs`` may be a leading part of the observation, as a model reads it)."""
        z = self.z if rows is None else self.z[rows]
        if np.ndim(obs) != 2 or np.shape(obs)[0] != z.shape[0]:
            raise ValueError(
                f"error integral: observations of shape {np.shape(obs)}; expected ({z.shape[0]}, m)"
            )
        return np.concatenate([np.asarray(obs, np.float32), z.astype(np.float32)], axis=1)

    def _check(self, obs: np.ndarray) -> None:
        expected = (self.z.shape[0], self.size)
        if np.shape(obs) != expected:
            raise ValueError(
                f"error integral: observations of shape {np.shape(obs)}; expected {expected}"
            )


__all__ = ["WIDTH", "ErrorIntegral", "check_leak_seconds"]
