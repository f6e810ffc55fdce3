"""The one family of validators for configuration values and builder arguments.

Every check takes the value and where it came from, and returns the value in
its canonical form (``bool``, ``int``, ``float``, a tuple of floats, a float64
array) or raises an error that names the key, shows the value and says what is
allowed. Two ways of naming the key, one per caller:

* a configuration path, ``where="vehicle.mass"``:
  ``vehicle.mass=0.0; allowed 0 < mass <= 10000 kg``;
* a builder argument, ``where="polygon", field="radius"``:
  ``polygon: radius = -1.0; allowed 0 < radius <= 10000 m``.

A value of the wrong type raises :class:`ConfigTypeError`, which is both a
``TypeError`` and a ``ValueError`` (the scenario's documented error), so either
``except`` catches it. Booleans are never numbers and numbers never booleans:
``"false"``, ``0`` and ``1.0`` are not booleans, ``True`` is not a number.
NumPy integer and floating scalars are accepted wherever ints or floats are
(``np.bool_`` where booleans are).

The physical limits below bound what a scenario may declare; they keep the
simulation's observations inside the env's ±1e9 observation box and a step's
cost bounded (see each constant).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

#: Most agents in one scenario.
MAX_AGENTS = 10_000
#: m: formation offsets, radii and spacings, reference points, radii and
#: amplitudes, initial positions, termination distances, vehicle lengths.
MAX_LENGTH = 1e4
#: m/s: reference speeds (peak over the trajectory) and velocity noise.
MAX_SPEED = 1e3
#: rad/s: reference and disturbance angular frequencies, rate noise.
MAX_RATE = 1e3
#: rad: attitudes, yaw set-point, disturbance phases, attitude noise (the
#: compiled sine's range reduction is accurate far beyond this).
MAX_ANGLE = 1e3
#: m/s², rad/s² or N·m: disturbance values, amplitudes and gust sigmas.
MAX_DISTURBANCE = 1e4
#: Controller and observer gains (the defaults reach 400).
MAX_GAIN = 1e6
#: Edge weights a_ij and leader weights b_i (observed directly by the agents).
MAX_WEIGHT = 1e3
#: kg, kg·m², m/s², N·m, and the thrust limit as a multiple of m°g.
MAX_MASS = 1e4
MAX_INERTIA = 1e4
MAX_GRAVITY = 100.0
MAX_TORQUE = 1e4
MAX_THRUST_RATIO = 1e3
#: Relative errors and randomisation ranges: the true value stays within
#: 1 % … 11 × the nominal one.
MIN_RELATIVE = -0.99
MAX_RELATIVE = 10.0
#: s: the physics step (a step of 1e-9 s made one control period take minutes),
#: the control period, and the episode duration (reference positions after it
#: stay far inside the observation box).
MIN_PHYSICS_STEP = 1e-6
MAX_PHYSICS_STEP = 1.0
MAX_CONTROL_PERIOD = 10.0
MAX_DURATION = 1e5
#: Physics steps per control period (10 000 cost about 0.1 s per step for 3 agents).
MAX_SUBSTEPS = 10_000

_SHOWN = 80  # longest value representation in a message


class ConfigTypeError(TypeError, ValueError):
    """A configuration value of the wrong type (a ``TypeError`` and a ``ValueError``)."""


def show(value: Any) -> str:
    """A short representation of ``value`` for messages (NumPy scalars as Python ones)."""
    if isinstance(value, np.generic):
        value = value.item()
    text = repr(value)
    return text if len(text) <= _SHOWN else text[: _SHOWN - 4] + " ..."


def _fmt(x: float) -> str:
    if isinstance(x, int):
        return str(x)
    text = f"{x:g}"
    return text.replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")


def _said(value: Any, where: str, field: str | None) -> str:
    if field is None:
        return f"{where}={show(value)}"
    return f"{where}: {field} = {show(value)}"


def _var(where: str, field: str | None) -> str:
    return field if field is not None else where.rsplit(".", 1)[-1]


def _wrong_type(value: Any, where: str, field: str | None, expected: str) -> ConfigTypeError:
    return ConfigTypeError(
        f"{_said(value, where, field)} is a {type(value).__name__}; expected {expected}"
    )


def allowed(
    name: str,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
) -> str:
    """``"0 < name <= 1e4 m"`` or ``"name >= 3"``: the allowed range, for messages."""
    text = name
    if low is not None and high is None:
        text = f"{text} {'>' if low_open else '>='} {_fmt(low)}"
    elif low is not None:
        text = f"{_fmt(low)} {'<' if low_open else '<='} {text}"
    if high is not None:
        text = f"{text} {'<' if high_open else '<='} {_fmt(high)}"
    return f"{text} {unit}".rstrip()


def check_bool(value: Any, where: str, field: str | None = None) -> bool:
    """``value`` if it is a bool (or ``np.bool_``); strings and numbers are refused."""
    if isinstance(value, bool | np.bool_):
        return bool(value)
    raise _wrong_type(value, where, field, "true or false (a boolean)")


def check_int(
    value: Any,
    where: str,
    field: str | None = None,
    *,
    low: int | None = None,
    high: int | None = None,
) -> int:
    """A whole number (Python or NumPy integer, not a bool) within ``[low, high]``."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise _wrong_type(value, where, field, "a whole number")
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        raise ValueError(
            f"{_said(value, where, field)}; allowed {allowed(_var(where, field), low, high)}"
        )
    return v


def check_agent_count(n: Any, who: str, minimum: int = 1) -> int:
    """A builder's number of agents ``n``: a whole number >= ``minimum``."""
    return check_int(n, who, "n", low=minimum)


def check_agent_index(value: Any, n: int, who: str, field: str) -> int:
    """An agent index in 0..n-1 (a whole number, not a bool)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise ConfigTypeError(
            f"{who}: {field} = {show(value)} is a {type(value).__name__}; "
            f"expected an agent index 0..{n - 1}"
        )
    if not 0 <= value < n:
        raise ValueError(f"{who}: {field} = {value}; allowed agent indices 0..{n - 1}")
    return int(value)


def _in_range(
    v: float,
    low: float | None,
    high: float | None,
    low_open: bool,
    high_open: bool,
) -> bool:
    if low is not None and (v <= low if low_open else v < low):
        return False
    return not (high is not None and (v >= high if high_open else v > high))


def check_real(
    value: Any,
    where: str,
    field: str | None = None,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
) -> float:
    """A finite real number (Python or NumPy int/float, not a bool) within the bounds."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise _wrong_type(value, where, field, "a number")
    rng = allowed(_var(where, field), low, high, low_open=low_open, high_open=high_open, unit=unit)
    try:
        v = float(value)
    except (OverflowError, ValueError):
        v = math.inf
    if not math.isfinite(v):
        raise ValueError(f"{_said(value, where, field)}; allowed a finite number, {rng}")
    if not _in_range(v, low, high, low_open, high_open):
        raise ValueError(f"{_said(value, where, field)}; allowed {rng}")
    return v


def _first_non_real(value: Any, path: str) -> tuple[str, Any] | None:
    """The first leaf of nested lists/tuples that is not a real number (bools are not)."""
    if isinstance(value, list | tuple):
        for k, item in enumerate(value):
            bad = _first_non_real(item, f"{path}[{k}]")
            if bad is not None:
                return bad
        return None
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        return path, value
    return None


def check_array(
    value: Any,
    where: str,
    shape: tuple[int | None, ...],
    field: str | None = None,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    unit: str = "",
    describe: str = "",
) -> np.ndarray:
    """A new float64 array of ``shape`` (``None``: any length) of finite reals within bounds.

    Accepts nested lists/tuples of numbers and real NumPy arrays; the first
    offending entry is named (``where[i][j]=nan``).
    """
    label = where if field is None else f"{where}: {field}"
    dims = ", ".join("n" if d is None else str(d) for d in shape)
    want = f"shape ({dims}{',' if len(shape) == 1 else ''})"
    want += f" ({describe})" if describe else " of numbers"
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise ConfigTypeError(f"{label} has dtype {value.dtype}; expected {want}")
        arr = value.astype(np.float64, copy=True)
    elif isinstance(value, list | tuple):
        bad = _first_non_real(value, label)
        if bad is not None:
            raise ConfigTypeError(
                f"{bad[0]}={show(bad[1])} is a {type(bad[1]).__name__}; "
                f"expected a number ({label}: {want})"
            )
        try:
            arr = np.array(value, dtype=np.float64)
        except OverflowError:
            raise ValueError(f"{_said(value, where, field)}: a number past float range") from None
        except ValueError:
            raise ValueError(f"{_said(value, where, field)}: expected {want} (ragged)") from None
    else:
        raise _wrong_type(value, where, field, want)
    if arr.ndim != len(shape) or any(
        d is not None and d != a for d, a in zip(shape, arr.shape, strict=False)
    ):
        raise ValueError(f"{_said(value, where, field)}: expected {want}, got shape {arr.shape}")
    ok = np.isfinite(arr)
    if low is not None:
        ok &= arr > low if low_open else arr >= low
    if high is not None:
        ok &= arr <= high
    if not ok.all():
        idx = np.unravel_index(int(np.flatnonzero(~ok.reshape(-1))[0]), arr.shape)
        entry = label + "".join(f"[{int(i)}]" for i in idx)
        rng = allowed("entry", low, high, low_open=low_open, unit=unit)
        kind = "finite numbers" if low is None and high is None else f"finite numbers, {rng}"
        raise ValueError(f"{entry}={show(float(arr[idx]))}; allowed {kind}")
    return arr


def check_vec3(
    value: Any,
    where: str,
    field: str | None = None,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    unit: str = "",
    scalar: bool = True,
) -> tuple[float, float, float]:
    """A 3-vector of finite reals within bounds; with ``scalar`` a number stands for all three."""
    what = "a number or a list of 3 numbers" if scalar else "a list of 3 numbers"
    if scalar and isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]  # a 0-d array: its scalar
    if scalar and not isinstance(value, list | tuple | np.ndarray):
        v = check_real(value, where, field, low=low, high=high, low_open=low_open, unit=unit)
        return (v, v, v)
    arr = check_array(
        value, where, (3,), field, low=low, high=high, low_open=low_open, unit=unit, describe=what
    )
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def check_choice(value: Any, where: str, choices: Iterable[str], field: str | None = None) -> str:
    """``value`` if it is one of the strings ``choices``."""
    options = list(choices)
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"{_said(value, where, field)} is not one of {options}")
    return value


def check_str(value: Any, where: str, field: str | None = None) -> str:
    """``value`` if it is a string."""
    if not isinstance(value, str):
        raise _wrong_type(value, where, field, "a string")
    return value


def check_table(d: Any, where: str, allowed_keys: Iterable[str] | None = None) -> Mapping[str, Any]:
    """``d`` if it is a mapping with string keys (among ``allowed_keys`` when given)."""
    if not isinstance(d, Mapping):
        raise ConfigTypeError(f"{where}: expected a table, got {show(d)}")
    keys = None if allowed_keys is None else set(allowed_keys)
    extra = [k for k in d if not isinstance(k, str) or (keys is not None and k not in keys)]
    if extra:
        hint = f"; allowed: {sorted(keys)}" if keys is not None else "; keys must be strings"
        raise ValueError(f"{where}: unknown key(s) {sorted(extra, key=repr)}{hint}")
    return d
