"""Leader reference trajectories ``chi_d(t)`` with analytic derivatives.

Every reference is a frozen dataclass whose :meth:`Reference.evaluate` (also
available as ``ref(t)``) maps times ``t`` in seconds, of any array shape ``S``
(a Python float gives ``S = ()``), to

* position ``(S + (3,))`` in m,
* velocity ``(S + (3,))`` in m/s,
* acceleration ``(S + (3,))`` in m/s^2,

all float64 in the world frame with z up.  Derivatives are analytic, not
finite differences, because the controller feeds them forward.
3-vector parameters (``center``, ``point``, ...) are stored as tuples of
floats so instances stay hashable and immutable.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from .. import _validate as V
from .._validate import MAX_LENGTH, MAX_RATE, MAX_SPEED

__all__ = [
    "REFERENCES",
    "Callable",
    "Circle",
    "FigureEight",
    "Helix",
    "Hover",
    "Line",
    "Reference",
    "make",
]

Vec3 = tuple[float, float, float]
Triple = tuple[np.ndarray, np.ndarray, np.ndarray]


def _times(t: np.ndarray | float, who: str) -> np.ndarray:
    arr = np.asarray(t)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{who}: t must be real seconds, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        raise ValueError(f"{who}: t contains non-finite values; allowed finite seconds")
    return arr


def _vec3(obj: object, field: str, limit: float = MAX_LENGTH, unit: str = "m") -> None:
    """Validate ``obj.field`` as a real 3-vector with entries in ±``limit`` and store
    it as a float tuple."""
    value = getattr(obj, field)
    if isinstance(value, np.ndarray) and value.dtype.kind not in "iuf":
        # A string or object array: refuse it under the field's name.
        value = value.tolist()
    vec = V.check_vec3(
        value, type(obj).__name__, field, low=-limit, high=limit, unit=unit, scalar=False
    )
    object.__setattr__(obj, field, vec)


def _scalar(
    obj: object, field: str, *, positive: bool = False, limit: float = MAX_RATE, unit: str = ""
) -> None:
    """Validate ``obj.field`` as a real in ±``limit`` (``positive``: a length in
    (0, MAX_LENGTH] m) and store it as a float."""
    who, value = type(obj).__name__, getattr(obj, field)
    if positive:
        v = V.check_real(value, who, field, low=0.0, low_open=True, high=MAX_LENGTH, unit="m")
    else:
        v = V.check_real(value, who, field, low=-limit, high=limit, unit=unit)
    object.__setattr__(obj, field, v)


def _speed(obj: object, peak: float) -> None:
    """Refuse a trajectory whose peak speed ``peak`` (m/s) exceeds MAX_SPEED."""
    if not peak <= MAX_SPEED:
        raise ValueError(
            f"{type(obj).__name__}: peak speed {peak:g} m/s ({obj!r}); allowed <= "
            f"{MAX_SPEED:g} m/s (lower the radius, omega or speed)"
        )


def _const(vec: Vec3, shape: tuple[int, ...]) -> np.ndarray:
    return np.broadcast_to(np.asarray(vec, dtype=np.float64), (*shape, 3)).copy()


# The periodic references are evaluated by small compiled loops: they run once
# per env step, and as a dozen numpy expressions on a handful of times the
# per-call overhead (about 10 µs) was a seventh of a ParallelEnv step.
def _compiled(kernel: Any, t: np.ndarray, *args: float) -> Triple:
    flat = np.ascontiguousarray(t).reshape(-1)
    out = np.empty((3, flat.size, 3))
    kernel(flat, *args, out)
    out = out.reshape((3, *t.shape, 3))
    return out[0], out[1], out[2]


@njit(cache=True)
def _helix(t, r, w, vz, cx, cy, cz, out):  # pragma: no cover - compiled
    for n in range(t.shape[0]):
        s, c = math.sin(w * t[n]), math.cos(w * t[n])
        out[0, n, 0] = r * s + cx
        out[0, n, 1] = r * c + cy
        out[0, n, 2] = vz * t[n] + cz
        out[1, n, 0] = r * w * c
        out[1, n, 1] = -r * w * s
        out[1, n, 2] = vz
        out[2, n, 0] = -r * w * w * s
        out[2, n, 1] = -r * w * w * c
        out[2, n, 2] = 0.0


@njit(cache=True)
def _circle(t, r, w, cx, cy, cz, out):  # pragma: no cover - compiled
    for n in range(t.shape[0]):
        c, s = math.cos(w * t[n]), math.sin(w * t[n])
        out[0, n, 0] = r * c + cx
        out[0, n, 1] = r * s + cy
        out[0, n, 2] = cz
        out[1, n, 0] = -r * w * s
        out[1, n, 1] = r * w * c
        out[1, n, 2] = 0.0
        out[2, n, 0] = -r * w * w * c
        out[2, n, 1] = -r * w * w * s
        out[2, n, 2] = 0.0


@njit(cache=True)
def _figure_eight(t, a, w, cx, cy, cz, out):  # pragma: no cover - compiled
    for n in range(t.shape[0]):
        s1, c1 = math.sin(w * t[n]), math.cos(w * t[n])
        s2, c2 = math.sin(2 * w * t[n]), math.cos(2 * w * t[n])
        out[0, n, 0] = a * s1 + cx
        out[0, n, 1] = 0.5 * a * s2 + cy
        out[0, n, 2] = cz
        out[1, n, 0] = a * w * c1
        out[1, n, 1] = a * w * c2
        out[1, n, 2] = 0.0
        out[2, n, 0] = -a * w * w * s1
        out[2, n, 1] = -2.0 * a * w * w * s2
        out[2, n, 2] = 0.0


@dataclass(frozen=True)
class Reference:
    """Base class: subclasses implement :meth:`evaluate`."""

    def evaluate(self, t: np.ndarray | float) -> Triple:
        """Position (m), velocity (m/s), acceleration (m/s^2), each ``t.shape + (3,)``."""
        raise NotImplementedError(f"{type(self).__name__} does not implement evaluate()")

    def __call__(self, t: np.ndarray | float) -> Triple:
        """Same as :meth:`evaluate`."""
        return self.evaluate(t)


@dataclass(frozen=True)
class Helix(Reference):
    """The paper's eq. (37): ``(r sin(w t), r cos(w t), v_z t) + center``.

    Note x uses sin and y uses cos, so the helix starts at ``(0, r, 0)``.

    Attributes:
        radius: m, > 0.  omega: rad/s, finite.  climb_rate: m/s, finite.
        center: m, 3-vector.
    """

    radius: float = 5.0
    omega: float = 0.2
    climb_rate: float = 0.5
    center: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _scalar(self, "radius", positive=True)
        _scalar(self, "omega", unit="rad/s")
        _scalar(self, "climb_rate", limit=MAX_SPEED, unit="m/s")
        _vec3(self, "center")
        _speed(self, math.hypot(self.radius * self.omega, self.climb_rate))

    def evaluate(self, t: np.ndarray | float) -> Triple:
        """Position (m), velocity (m/s), acceleration (m/s^2), each ``t.shape + (3,)``."""
        t = _times(t, "Helix")
        return _compiled(_helix, t, self.radius, self.omega, self.climb_rate, *self.center)


@dataclass(frozen=True)
class Hover(Reference):
    """Fixed point ``point`` (m); zero velocity and acceleration."""

    point: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _vec3(self, "point")

    def evaluate(self, t: np.ndarray | float) -> Triple:
        """Position (m), velocity (m/s), acceleration (m/s^2), each ``t.shape + (3,)``."""
        t = _times(t, "Hover")
        zeros = np.zeros((*t.shape, 3))
        return _const(self.point, t.shape), zeros, zeros.copy()


@dataclass(frozen=True)
class Circle(Reference):
    """Horizontal circle ``(cx + r cos(w t), cy + r sin(w t), cz)``; altitude is ``center[2]``.

    Attributes:
        radius: m, > 0.  omega: rad/s, finite.  center: m, 3-vector.
    """

    radius: float
    omega: float
    center: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _scalar(self, "radius", positive=True)
        _scalar(self, "omega", unit="rad/s")
        _vec3(self, "center")
        _speed(self, abs(self.radius * self.omega))

    def evaluate(self, t: np.ndarray | float) -> Triple:
        """Position (m), velocity (m/s), acceleration (m/s^2), each ``t.shape + (3,)``."""
        t = _times(t, "Circle")
        return _compiled(_circle, t, self.radius, self.omega, *self.center)


@dataclass(frozen=True)
class FigureEight(Reference):
    """Lissajous figure eight ``(cx + A sin(w t), cy + (A/2) sin(2 w t), cz)``.

    Attributes:
        amplitude: m, > 0.  omega: rad/s, finite.  center: m, 3-vector.
    """

    amplitude: float = 2.0
    omega: float = 0.3
    center: Vec3 = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        _scalar(self, "amplitude", positive=True)
        _scalar(self, "omega", unit="rad/s")
        _vec3(self, "center")
        # |v|² = A²ω²(cos² ωt + cos² 2ωt) <= 2A²ω².
        _speed(self, math.sqrt(2.0) * abs(self.amplitude * self.omega))

    def evaluate(self, t: np.ndarray | float) -> Triple:
        """Position (m), velocity (m/s), acceleration (m/s^2), each ``t.shape + (3,)``."""
        t = _times(t, "FigureEight")
        return _compiled(_figure_eight, t, self.amplitude, self.omega, *self.center)


@dataclass(frozen=True)
class Line(Reference):
    """Constant-velocity straight line ``start + velocity * t``.

    Attributes:
        start: m, 3-vector.  velocity: m/s, 3-vector.
    """

    start: Vec3 = (0.0, 0.0, 0.0)
    velocity: Vec3 = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        _vec3(self, "start")
        _vec3(self, "velocity", limit=MAX_SPEED, unit="m/s")
        _speed(self, math.hypot(*self.velocity))

    def evaluate(self, t: np.ndarray | float) -> Triple:
        """Position (m), velocity (m/s), acceleration (m/s^2), each ``t.shape + (3,)``."""
        t = _times(t, "Line")
        v = np.asarray(self.velocity)
        pos = np.asarray(self.start) + t[..., None] * v
        return pos, _const(self.velocity, t.shape), np.zeros((*t.shape, 3))


@dataclass(frozen=True)
class Callable(Reference):
    """User trajectory: ``fn(t)`` returns the ``(pos, vel, acc)`` triple.

    ``fn`` receives a float64 ndarray ``t`` of any shape ``S`` (0-d for a
    scalar time) and must return three arrays of shape ``S + (3,)``.  It is
    probed at construction with ``np.zeros(2)`` and a 0-d array, and the
    shapes are re-checked on every call (cheap, and user code may treat some
    shapes differently).
    """

    fn: collections.abc.Callable[[np.ndarray], Triple]

    def __post_init__(self) -> None:
        if not callable(self.fn):
            raise TypeError(f"Callable: fn must be callable, got {type(self.fn).__name__}")
        for probe in (np.zeros(2), np.zeros(())):
            out = self._checked(probe)
            for label, arr in zip(("position", "velocity", "acceleration"), out, strict=True):
                if not np.isfinite(arr).all():
                    raise ValueError(
                        f"Callable: fn(t) returned a non-finite {label} for the probe "
                        f"t of shape {probe.shape}"
                    )

    def _checked(self, t: np.ndarray) -> Triple:
        out = self.fn(t)
        if not isinstance(out, tuple) or len(out) != 3:
            raise TypeError(
                "Callable: fn(t) must return a (position, velocity, acceleration) tuple, "
                f"got {type(out).__name__}"
                + (f" of length {len(out)}" if isinstance(out, tuple) else "")
            )
        expected = (*t.shape, 3)
        result = []
        for label, value in zip(("position", "velocity", "acceleration"), out, strict=True):
            arr = np.asarray(value)
            if arr.dtype.kind not in "iuf":
                raise TypeError(f"Callable: fn(t) {label} has dtype {arr.dtype}; expected real")
            if arr.shape != expected:
                raise ValueError(
                    f"Callable: fn(t) returned {label} of shape {arr.shape} for t of shape "
                    f"{t.shape}; expected {expected}"
                )
            result.append(arr.astype(np.float64))
        return result[0], result[1], result[2]

    def evaluate(self, t: np.ndarray | float) -> Triple:
        """Position (m), velocity (m/s), acceleration (m/s^2), each ``t.shape + (3,)``."""
        return self._checked(_times(t, "Callable"))


_CLASSES: dict[str, type[Reference]] = {
    "helix": Helix,
    "hover": Hover,
    "circle": Circle,
    "figure_eight": FigureEight,
    "line": Line,
}

REFERENCES: tuple[str, ...] = tuple(_CLASSES)


def make(name: str, **kwargs: Any) -> Reference:
    """Build the named reference with its dataclass fields as keyword arguments.

    Raises:
        ValueError: unknown ``name`` (lists :data:`REFERENCES`) or bad parameters.
        TypeError: unknown keyword arguments (names them and the allowed ones).
    """
    if not isinstance(name, str) or name not in _CLASSES:
        raise ValueError(f"make: unknown reference {name!r}; allowed {list(REFERENCES)}")
    cls = _CLASSES[name]
    allowed = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise TypeError(
            f"make: reference {name!r} got unknown keyword arguments {unknown}; allowed {allowed}"
        )
    return cls(**kwargs)
