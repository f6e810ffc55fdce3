"""What the benchmark and the studies call a policy: ``reset(rows=None)`` and ``act(obs_rows)``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np


class BatchPolicy(Protocol):
    """What the harness drives: rows (B·n, obs_dim) in, actions (B·n, A) out."""

    def reset(self, rows: np.ndarray | None = None) -> None: ...

    def act(self, obs: np.ndarray) -> np.ndarray: ...


class CallablePolicy:
    """A stateless callable ``obs_rows -> action_rows`` as a :class:`BatchPolicy`."""

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray]) -> None:
        self.fn = fn

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Stateless."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.fn(obs), dtype=np.float32)
