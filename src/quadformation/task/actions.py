"""The one place where normalised actions in [-1, 1] become physical commands.

* ``acceleration`` (and its ideal-plant variant): ``u = acceleration_scale · a``,
  m/s² per axis (a ∈ [-1, 1]³).
* ``thrust_torque``: ``T = T_min + (a0 + 1)/2 · (T_max − T_min)`` (N) and
  ``τ_k = τ_max,k · a_k`` (a ∈ [-1, 1]⁴), from the scenario's actuator limits.

Actions outside the box or non-finite raise; nothing is clipped here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from .._modes import COMMAND_DIM, MODE_THRUST_TORQUE, MODES
from .._types import FloatArray
from ..scenario import Scenario

DEFAULT_ACCELERATION_SCALE = 40.0  # m/s²; see docs/env.md for how it was chosen


@dataclass(frozen=True, eq=False)
class ActionScale:
    """Affine map between the normalised action box and physical commands."""

    mode: str
    offset: FloatArray  # (A,)
    scale: FloatArray  # (A,)

    @classmethod
    def for_scenario(
        cls, scenario: Scenario, mode: str, acceleration_scale: float = DEFAULT_ACCELERATION_SCALE
    ) -> ActionScale:
        if mode not in MODES:
            raise ValueError(f"action_mode={mode!r} is not one of {sorted(MODES)}")
        real = isinstance(acceleration_scale, int | float | np.integer | np.floating)
        if isinstance(acceleration_scale, bool | np.bool_) or not (
            real and np.isfinite(acceleration_scale) and acceleration_scale > 0
        ):
            raise ValueError(f"acceleration_scale={acceleration_scale!r}: must be finite and > 0")
        if MODES[mode] == MODE_THRUST_TORQUE:
            t_lo, t_hi = scenario.actuator.thrust_min, scenario.thrust_max
            offset = np.array([0.5 * (t_lo + t_hi), 0.0, 0.0, 0.0])
            scale = np.array([0.5 * (t_hi - t_lo), *scenario.actuator.torque_max])
        else:
            offset = np.zeros(3)
            scale = np.full(3, float(acceleration_scale))
        return cls(mode, offset, scale)

    @property
    def dim(self) -> int:
        return COMMAND_DIM[MODES[self.mode]]

    def to_physical(self, action: np.ndarray) -> FloatArray:
        """Physical command (float64) for normalised actions (..., A)."""
        a = np.asarray(action)
        if a.ndim == 0 or a.shape[-1] != self.dim:
            raise ValueError(
                f"actions have shape {a.shape}; expected (..., {self.dim}) for {self.mode!r}"
            )
        if a.dtype not in (np.float32, np.float64):
            a = a.astype(np.float64)
        out = np.empty(a.shape)
        _affine(np.ascontiguousarray(a), self.offset, self.scale, out)
        return out

    def to_normalized(self, command: np.ndarray) -> FloatArray:
        """Inverse of :meth:`to_physical` (no clipping)."""
        return (np.asarray(command, dtype=np.float64) - self.offset) / self.scale


@njit(cache=True, inline="always")
def _affine_rows(a: np.ndarray, offset: FloatArray, scale: FloatArray, o: FloatArray, dim: int):
    for r in range(a.shape[0] // dim):
        for k in range(dim):
            o[r * dim + k] = offset[k] + scale[k] * np.float64(a[r * dim + k])


@njit(cache=True)
def _affine(action: np.ndarray, offset: FloatArray, scale: FloatArray, out: FloatArray) -> None:
    """``out = offset + scale · action`` over the last axis, in float64.

    The same operations and rounding as numpy's broadcast expression, whose
    inner loop over a last axis of 3 or 4 values cost about 0.2 ms for
    B = 4096 × 3 (this loop: about 15 µs on a 2-core AMD EPYC). The action dims,
    3 and 4, are constants of the inlined loop: with the width known only at run
    time the loop stayed scalar (about 50 µs)."""
    dim = offset.shape[0]
    a, o = action.reshape(-1), out.reshape(-1)
    if dim == 3:
        _affine_rows(a, offset, scale, o, 3)
    elif dim == 4:
        _affine_rows(a, offset, scale, o, 4)
    else:
        _affine_rows(a, offset, scale, o, dim)


def as_real_array(value: object, where: str = "actions") -> np.ndarray:
    """``value`` as an array of real numbers (a float or int dtype), values untouched.

    TypeError for what is not an array of real numbers, named by ``where``:
    ``None``, strings, mappings, complex values (numpy would keep only their real
    part), booleans, object arrays, and masked arrays (their mask would be
    silently ignored). ValueError for ragged sequences.
    """
    if type(value) is np.ndarray and value.dtype.kind in "fiu":
        return value  # the common case, checked in about 0.1 µs
    if isinstance(value, np.ma.MaskedArray):
        raise TypeError(
            f"{where}: got a masked array; its mask would be ignored. Pass a plain array "
            "with every entry set (e.g. np.ma.filled(a, 0.0))"
        )
    if value is None or isinstance(value, (str, bytes, dict, set, frozenset)):
        raise TypeError(
            f"{where}: expected an array or sequence of real numbers, got {type(value).__name__}"
        )
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: cannot be read as an array of numbers ({exc})") from None
    kind = arr.dtype.kind
    if kind == "c":
        raise TypeError(
            f"{where}: got complex values (dtype {arr.dtype}); actions are real numbers "
            "(numpy would silently drop the imaginary part)"
        )
    if kind not in "fiu":
        raise TypeError(
            f"{where}: expected real numbers (a float or int dtype), got "
            f"{type(value).__name__} of dtype {arr.dtype}"
        )
    return arr


@njit(cache=True)
def _first_outside(flat: np.ndarray) -> int:  # pragma: no cover - compiled
    """Index of the first entry that is not a number in [-1, 1] (NaN fails both tests), or -1.

    About 0.3 µs for a ParallelEnv's batch, where numpy's isfinite/abs/any
    passes cost about 4 µs, a tenth of a step."""
    for i in range(flat.shape[0]):
        v = flat[i]
        if not (v >= -1.0 and v <= 1.0):
            return i
    return -1


def _default_index(where: str, idx: tuple[int, ...]) -> str:
    return f"{where}[{', '.join(str(i) for i in idx)}]"


def check_actions(
    actions: np.ndarray,
    where: str = "actions",
    name: Callable[[tuple[int, ...]], str] | None = None,
) -> None:
    """Raise ValueError naming the first non-finite or out-of-box entry.

    The entry is named ``where[i, j, ...]`` in the array's own indices, or by
    ``name(index)`` when given (e.g. the agent and component)."""
    a = np.asarray(actions)
    if a.ndim and a.dtype in (np.float32, np.float64) and _first_outside(a.reshape(-1)) < 0:
        return  # the common case, one compiled pass; otherwise find and name the entry
    label = name if name is not None else (lambda idx: _default_index(where, idx))
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a)
        if bad.any():
            idx = tuple(int(v) for v in np.argwhere(bad)[0])
            raise ValueError(f"{label(idx)} = {a[idx].item()!r}: actions must be finite numbers")
    # Compare, not abs(): abs of the most negative int overflows to itself.
    out = (a < -1) | (a > 1)
    if out.any():
        idx = tuple(int(v) for v in np.argwhere(out)[0])
        raise ValueError(f"{label(idx)} = {a[idx].item()!r}: outside the action box [-1, 1]")
