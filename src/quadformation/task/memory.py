"""Memory for a memoryless policy: per-agent features that integrate the local
observation over time, appended after it.

A policy that maps the current observation to an action, and is 0 where the
errors are 0, can only hold a constant disturbance (a mass error, a steady
wind) against a standing error: it has neither integral action nor a
disturbance observer. Two features give it either, computed from the agent's
own observation alone, so they are as local as the observation. Per agent
(one row), at every control period Δt:

* :class:`ErrorIntegral`, ``z`` (m·s), a leaky integral of the agent's
  consensus position error::

      ξ = b_i·leader_error + Σ_k mask_k·a_ik·position_error_k          (m)
      z ← exp(−Δt/τ)·z + Δt·ξ

  ξ is built from the leader error and each heard neighbour's relative
  position error as the observation carries them, weighted by b_i and a_ij.
  The leak τ (``leak_seconds``) keeps ``z`` bounded under a bounded error
  (|z| <= τ·max|ξ|), so a far start does not wind it up without limit, at
  the price of a standing error of ``z/τ`` where a pure integral would leave
  none.
* :class:`DisturbanceEstimate`, ``d̂`` (m/s²), a low-pass filter of the
  acceleration the agent's velocity shows beyond what its thrust should give::

      a = (v − v_prev)/Δt − realised_control
      d̂ ← d̂ + (1 − exp(−Δt/τ_d))·(a − d̂)

  ``realised_control`` is the period's nominal acceleration (T/m°·n̂ − g), so
  ``a`` is the lumped disturbance of the period (a mass error included): a
  linear disturbance observer with time constant τ_d (``filter_seconds``).

Both are 0 on an episode's first observation (the first one ``update``
sees after ``reset``) and move from the next. :class:`Memory` holds the
features a model reads, in that order; the SB3 wrapper
(:class:`~quadformation.envs.memory.MemoryVecEnv`) and a loaded policy whose
metadata names them (``error_integral``, ``disturbance_estimate`` in the
model's JSON) both append them after the observation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .observation import ObsLayout

#: Entries each feature appends to a row's observation.
WIDTH = 3


def check_seconds(value: object, where: str) -> float:
    """A time constant as a finite float > 0, or a ValueError naming ``where``."""
    bad = isinstance(value, bool) or not isinstance(value, int | float | np.floating)
    if bad or not (0.0 < float(value) < math.inf):  # type: ignore[arg-type]
        raise ValueError(f"{where}={value!r}: must be a finite number of seconds > 0")
    return float(value)  # type: ignore[arg-type]


class _Feature:
    """``value`` (rows, 3) per row of observations of ``layout``; one control period
    ``period`` (s) per :meth:`update`."""

    def __init__(self, layout: ObsLayout, rows: int, period: float) -> None:
        if not (0.0 < period < math.inf):
            raise ValueError(f"control period={period!r}: must be a finite number > 0")
        self.period = float(period)
        self.size = layout.size
        self.value = np.zeros((rows, WIDTH), np.float64)
        self._fresh = np.ones(rows, np.bool_)

    def reset(self, rows: np.ndarray | Sequence[int] | None = None) -> None:
        """A new episode for ``rows`` (default all): 0, and its next observation is the first."""
        at = slice(None) if rows is None else rows
        self.value[at] = 0.0
        self._fresh[at] = True

    def update(self, obs: np.ndarray, rows: np.ndarray | Sequence[int] | None = None) -> None:
        """One control period of ``obs`` (of ``rows``, default all)."""
        at = np.arange(self.value.shape[0]) if rows is None else np.asarray(rows, np.int64)
        expected = (len(at), self.size)
        if np.shape(obs) != expected:
            raise ValueError(
                f"{type(self).__name__}: observations of shape {np.shape(obs)}; expected {expected}"
            )
        o = np.asarray(obs, dtype=np.float64)
        fresh = self._fresh[at]
        self._advance(o, at, fresh)
        self.value[at[fresh]] = 0.0
        self._fresh[at] = False

    def _advance(self, obs: np.ndarray, at: np.ndarray, fresh: np.ndarray) -> None:
        raise NotImplementedError


class ErrorIntegral(_Feature):
    """``z`` of the module docstring, leak ``leak_seconds`` (τ)."""

    def __init__(self, layout: ObsLayout, rows: int, period: float, leak_seconds: float) -> None:
        super().__init__(layout, rows, period)
        self.leak_seconds = check_seconds(leak_seconds, "error_integral leak_seconds")
        self.decay = math.exp(-self.period / self.leak_seconds)
        self._layout = layout

    def error(self, obs: np.ndarray) -> np.ndarray:
        """ξ (rows, 3) of observations (rows, size), m."""
        obs = np.asarray(obs, dtype=np.float64)
        parts = self._layout.split(obs)
        lead = parts["leader_weight"] * parts["leader_error"]
        return lead + self._layout.consensus_errors(obs)[:, :3]

    def _advance(self, obs: np.ndarray, at: np.ndarray, fresh: np.ndarray) -> None:
        self.value[at] = self.decay * self.value[at] + self.period * self.error(obs)


class DisturbanceEstimate(_Feature):
    """``d̂`` of the module docstring, filter time constant ``filter_seconds`` (τ_d)."""

    def __init__(self, layout: ObsLayout, rows: int, period: float, filter_seconds: float) -> None:
        super().__init__(layout, rows, period)
        self.filter_seconds = check_seconds(filter_seconds, "disturbance_estimate filter_seconds")
        self.gain = 1.0 - math.exp(-self.period / self.filter_seconds)
        parts = layout.parts()
        self._v, self._a = parts["own_velocity"], parts["realised_control"]
        self._v_prev = np.zeros((rows, 3), np.float64)

    def _advance(self, obs: np.ndarray, at: np.ndarray, fresh: np.ndarray) -> None:
        v = obs[:, self._v]
        accel = (v - self._v_prev[at]) / self.period - obs[:, self._a]
        self.value[at] += self.gain * (accel - self.value[at])
        self._v_prev[at] = v


class Memory:
    """The features a model reads, in order: the error integral (``leak_seconds``),
    then the disturbance estimate (``filter_seconds``); None leaves one out."""

    def __init__(
        self,
        layout: ObsLayout,
        rows: int,
        period: float,
        leak_seconds: float | None = None,
        filter_seconds: float | None = None,
    ) -> None:
        self.features: list[_Feature] = []
        if leak_seconds is not None:
            self.features.append(ErrorIntegral(layout, rows, period, leak_seconds))
        if filter_seconds is not None:
            self.features.append(DisturbanceEstimate(layout, rows, period, filter_seconds))
        if not self.features:
            raise ValueError("Memory needs leak_seconds or filter_seconds (or both)")
        self.width = WIDTH * len(self.features)

    def reset(self, rows: np.ndarray | Sequence[int] | None = None) -> None:
        for f in self.features:
            f.reset(rows)

    def update(self, obs: np.ndarray, rows: np.ndarray | Sequence[int] | None = None) -> None:
        for f in self.features:
            f.update(obs, rows)

    def values(self, rows: np.ndarray | Sequence[int] | None = None) -> np.ndarray:
        """(rows, width): every feature's value, in order."""
        at = slice(None) if rows is None else rows
        return np.concatenate([f.value[at] for f in self.features], axis=1)

    def append(self, obs: np.ndarray, rows: np.ndarray | Sequence[int] | None = None) -> np.ndarray:
        """``obs`` (rows, m) with the features (of ``rows``, default all) after it,
        float32 (``obs`` may be a leading part of the observation, as a model reads it)."""
        v = self.values(rows)
        if np.ndim(obs) != 2 or np.shape(obs)[0] != v.shape[0]:
            raise ValueError(
                f"memory: observations of shape {np.shape(obs)}; expected ({v.shape[0]}, m)"
            )
        return np.concatenate([np.asarray(obs, np.float32), v.astype(np.float32)], axis=1)


__all__ = ["WIDTH", "DisturbanceEstimate", "ErrorIntegral", "Memory", "check_seconds"]
