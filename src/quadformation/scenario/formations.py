"""Formation offsets ``Delta_i``: where each agent sits relative to the leader.

An offset array has shape ``(n, 3)``, float64, in metres, world frame with z
up; row ``i`` is ``Delta_i``.  Agent ``i`` tracks ``chi_d(t) + Delta_i``, so
the formation's centroid tracks the leader reference only when the offsets
have zero mean.  Every built-in shape below is therefore centred on its
centroid (documented per function); :func:`from_array` returns user offsets as
given, and :func:`centered` is available to re-centre them explicitly.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .. import _validate as V
from .._validate import MAX_LENGTH

__all__ = [
    "FORMATIONS",
    "centered",
    "from_array",
    "grid",
    "line",
    "make",
    "paper_triangle",
    "polygon",
    "tilted_circle",
    "wedge",
]


def _check_real(value: object, who: str, field: str, *, positive: bool = False) -> float:
    """A finite real; ``positive``: a length in (0, MAX_LENGTH] m."""
    if positive:
        return V.check_real(value, who, field, low=0.0, low_open=True, high=MAX_LENGTH, unit="m")
    return V.check_real(value, who, field)


def _check_extent(offsets: np.ndarray, who: str) -> np.ndarray:
    """``offsets`` if every entry is within ±MAX_LENGTH m."""
    far = np.abs(offsets) > MAX_LENGTH
    if far.any():
        i, k = (int(v[0]) for v in np.nonzero(far))
        raise ValueError(
            f"{who}: offsets[{i}][{k}] = {offsets[i, k]:g} m; allowed |offset| <= "
            f"{MAX_LENGTH:g} m per axis (fewer agents, or a smaller spacing or radius)"
        )
    return offsets


def _centroid_zero(offsets: np.ndarray) -> np.ndarray:
    return offsets - offsets.mean(axis=0)


def centered(offsets: np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
    """Return ``offsets`` shifted so their centroid is the origin.

    Args:
        offsets: ``(n, 3)`` metres, finite, n >= 1.

    Returns:
        New ``(n, 3)`` float64 array with zero mean over agents.
    """
    arr = np.asarray(offsets)
    if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] != 3:
        raise ValueError(f"centered: offsets must have shape (n, 3) with n >= 1, got {arr.shape}")
    return _centroid_zero(from_array(arr, arr.shape[0]))


def from_array(offsets: np.ndarray | Sequence[Sequence[float]], n_agents: int) -> np.ndarray:
    """Validate user offsets and return them as a new float64 array (not re-centred).

    Args:
        offsets: ``(n_agents, 3)`` metres, finite.
        n_agents: expected number of agents (>= 1).
    """
    n = V.check_agent_count(n_agents, "from_array")
    arr = np.asarray(offsets)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"from_array: offsets must hold real numbers, got dtype {arr.dtype}")
    if arr.shape != (n, 3):
        raise ValueError(
            f"from_array: offsets has shape {arr.shape}; expected ({n}, 3) for n_agents = {n}"
        )
    arr = arr.astype(np.float64, copy=True)
    if not np.isfinite(arr).all():
        i = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise ValueError(f"from_array: offsets[{i}] = {arr[i].tolist()} is not finite")
    return _check_extent(arr, "from_array")


def paper_triangle() -> np.ndarray:
    """The paper's eq. (36): equilateral triangle, circumradius 1 m, side sqrt(3) m.

    Vertices at 90, 210 and 330 degrees in the x-y plane, written exactly
    (rather than via cos/sin) so ``Delta_1 == (0, 1, 0)`` bit for bit.

    Returns:
        ``(3, 3)`` metres; centroid at the origin.
    """
    h = math.sqrt(3.0) / 2.0
    return np.array([[0.0, 1.0, 0.0], [-h, -0.5, 0.0], [h, -0.5, 0.0]])


def polygon(n: int, *, radius: float = 1.0, phase_deg: float = 90.0) -> np.ndarray:
    """Regular n-gon in the x-y plane, agent k at angle ``phase_deg + 360 k / n``.

    Args:
        n: number of vertices, >= 2 (one vertex would not be a polygon and
            could not be centred on its circumcircle).
        radius: circumradius in metres, > 0.
        phase_deg: angle of agent 0 in degrees (90 puts it on +y).

    Returns:
        ``(n, 3)`` metres; centroid at the origin.
    """
    n = V.check_agent_count(n, "polygon", minimum=2)
    radius = _check_real(radius, "polygon", "radius", positive=True)
    phase = math.radians(_check_real(phase_deg, "polygon", "phase_deg"))
    theta = phase + 2.0 * np.pi * np.arange(n) / n
    return np.stack([radius * np.cos(theta), radius * np.sin(theta), np.zeros(n)], axis=1)


def line(
    n: int, *, spacing: float = 1.0, axis: Sequence[float] | np.ndarray = (1.0, 0.0, 0.0)
) -> np.ndarray:
    """Agents evenly spaced along ``axis``, centred at the origin.

    Args:
        n: number of agents, >= 1.
        spacing: distance between neighbours in metres, > 0.
        axis: direction 3-vector, finite and non-zero; it is normalised, so
            only its direction matters.

    Returns:
        ``(n, 3)`` metres; agent 0 at the ``-axis`` end.
    """
    n = V.check_agent_count(n, "line")
    spacing = _check_real(spacing, "line", "spacing", positive=True)
    a = np.array(V.check_vec3(axis, "line", "axis", scalar=False))
    if not a.any():
        raise ValueError(f"line: axis = {a.tolist()}; allowed a finite non-zero 3-vector")
    norm = float(np.linalg.norm(a))
    if not 0.0 < norm < math.inf:  # a huge or tiny axis: normalise its scale first
        a = a / np.abs(a).max()
        norm = float(np.linalg.norm(a))
    s = (np.arange(n) - (n - 1) / 2.0) * spacing
    return s[:, None] * (a / norm)[None, :]


def grid(n: int, *, spacing: float = 1.0, columns: int | None = None) -> np.ndarray:
    """Near-square grid in the x-y plane, filled row by row.

    Agent k sits in column ``k % columns`` (+x) and row ``k // columns``
    (rows advance in -y); the last row may be partial.

    Args:
        n: number of agents, >= 1.
        spacing: grid pitch in metres, > 0.
        columns: agents per row, >= 1; default ``ceil(sqrt(n))``.

    Returns:
        ``(n, 3)`` metres; centroid at the origin (for a partial last row
        this differs from the bounding-box centre).
    """
    n = V.check_agent_count(n, "grid")
    spacing = _check_real(spacing, "grid", "spacing", positive=True)
    if columns is None:
        cols = math.isqrt(n - 1) + 1  # ceil(sqrt(n)) without float rounding
    else:
        cols = V.check_int(columns, "grid", "columns", low=1)
    k = np.arange(n)
    pts = np.stack([(k % cols) * spacing, -(k // cols) * spacing, np.zeros(n)], axis=1)
    return _centroid_zero(pts.astype(np.float64))


def wedge(n: int, *, spacing: float = 1.0, angle_deg: float = 60.0) -> np.ndarray:
    """V formation: agent 0 is the apex, the arms trail behind it in -x.

    Odd agents 1, 3, 5, ... go on the +y arm and even agents 2, 4, ... on the
    -y arm; agent k sits ``ceil(k / 2) * spacing`` from the apex.

    Args:
        n: number of agents, >= 1.
        spacing: distance between consecutive agents on an arm, metres, > 0.
        angle_deg: full opening angle between the arms, in (0, 180] degrees.

    Returns:
        ``(n, 3)`` metres; centroid at the origin.
    """
    n = V.check_agent_count(n, "wedge")
    spacing = _check_real(spacing, "wedge", "spacing", positive=True)
    angle = _check_real(angle_deg, "wedge", "angle_deg")
    if not 0.0 < angle <= 180.0:
        raise ValueError(f"wedge: angle_deg = {angle_deg}; allowed 0 < angle_deg <= 180")
    half = math.radians(angle) / 2.0
    k = np.arange(n)
    rank = (k + 1) // 2
    side = np.where(k % 2 == 1, 1.0, -1.0)
    pts = np.stack(
        [-rank * spacing * math.cos(half), side * rank * spacing * math.sin(half), np.zeros(n)],
        axis=1,
    )
    return _centroid_zero(pts)


def tilted_circle(n: int, *, radius: float = 1.0, tilt_deg: float = 30.0) -> np.ndarray:
    """Regular n-gon (agent 0 at +y) rotated by ``tilt_deg`` about the x axis.

    The rotation lifts the +y side upward, giving a 3-D shape with z extent
    ``2 * radius * sin(tilt)``.

    Args:
        n: number of agents, >= 2.
        radius: circle radius in metres, > 0.
        tilt_deg: rotation about +x in degrees, finite.

    Returns:
        ``(n, 3)`` metres; centroid at the origin.
    """
    # Validate here so errors name this function rather than polygon().
    n = V.check_agent_count(n, "tilted_circle", minimum=2)
    radius = _check_real(radius, "tilted_circle", "radius", positive=True)
    tilt = math.radians(_check_real(tilt_deg, "tilted_circle", "tilt_deg"))
    flat = polygon(n, radius=radius)
    y = flat[:, 1]
    return np.stack([flat[:, 0], y * math.cos(tilt), y * math.sin(tilt)], axis=1)


def _paper(n: int) -> np.ndarray:
    if n != 3:
        raise ValueError(
            f"make: formation 'paper' is the paper's 3-agent triangle; n = {n}, allowed n = 3 "
            "(use 'polygon' for other agent counts)"
        )
    return paper_triangle()


_BUILDERS: dict[str, Callable[..., np.ndarray]] = {
    "paper": _paper,
    "polygon": polygon,
    "line": line,
    "grid": grid,
    "wedge": wedge,
    "tilted_circle": tilted_circle,
}

FORMATIONS: tuple[str, ...] = tuple(_BUILDERS)


def make(name: str, n: int, **kwargs: Any) -> np.ndarray:
    """Build the named formation for ``n`` agents.

    Args:
        name: one of :data:`FORMATIONS`.
        n: number of agents.
        **kwargs: keyword arguments of the named builder.

    Returns:
        ``(n, 3)`` offsets in metres.

    Raises:
        ValueError: unknown ``name`` or invalid parameters.
        TypeError: keyword arguments the builder does not accept.
    """
    if not isinstance(name, str) or name not in _BUILDERS:
        raise ValueError(f"make: unknown formation {name!r}; allowed {list(FORMATIONS)}")
    builder = _BUILDERS[name]
    allowed = [
        p.name
        for p in inspect.signature(builder).parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    ]
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise TypeError(
            f"make: formation {name!r} got unknown keyword arguments {unknown}; allowed {allowed}"
        )
    return _check_extent(builder(n, **kwargs), f"make: formation {name!r} for n = {n}")
