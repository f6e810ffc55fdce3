"""External disturbance models behind one interface, composed by name.

A disturbance *channel* (position δ in m/s², or attitude d) is a sum of
components. Every component reduces to one of four array forms the compiled
physics evaluates at each integration stage::

    d(t) = bias + Σ_k a_k·sin(ω_k·t + φ_k) + Σ_s [t ≥ t_s]·v_s

where ``bias`` holds the constant parts plus the current value of the
Ornstein-Uhlenbeck gust process (advanced once per control period by
:func:`advance_gusts` with the env's generator). The true value at any time is
therefore known and logged, so observers can be judged against it.

Attitude disturbances carry an explicit unit (``ATTITUDE_UNITS``): an angular
acceleration (rad/s², the reading under which the paper's figures are
consistent) or a torque (N·m, divided by the true inertia). docs/reproduction.md,
section 7, runs the torque reading: both presets tumble.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import _validate as V
from .. import _vmath as vm
from .._compile import calls_helpers, inlined
from .._types import FloatArray

ATTITUDE_UNITS = ("angular_acceleration", "torque")


# Limits of component parameters (see ``_validate``): values, amplitudes and gust
# sigmas in m/s² (position) or rad/s² / N·m (attitude), frequencies in rad/s,
# phases in rad, times in s.
_LIMITS = {
    "value": (-V.MAX_DISTURBANCE, V.MAX_DISTURBANCE, "m/s², rad/s² or N m"),
    "amplitude": (-V.MAX_DISTURBANCE, V.MAX_DISTURBANCE, "m/s², rad/s² or N m"),
    "sigma": (0.0, V.MAX_DISTURBANCE, "m/s², rad/s² or N m"),
    "frequency": (-V.MAX_RATE, V.MAX_RATE, "rad/s"),
    "phase": (-V.MAX_ANGLE, V.MAX_ANGLE, "rad"),
}


def _vec3(value: Any, where: str, key: str) -> tuple[float, float, float]:
    """Component parameter ``key``: a number (all three axes) or a list of 3, within its limits."""
    low, high, unit = _LIMITS[key]
    return V.check_vec3(value, f"{where}.{key}", low=low, high=high, unit=unit)


# The four array forms the compiled physics evaluates (see the module docstring).
# Each component class names the one it lowers to in ``FORM``; ``Channel.compile``
# groups components by it. A new component lowers to one of these, or the kernel's
# ``channel_value`` and ``series_*`` grow a term (and this tuple a form).
FORMS = ("bias", "sinusoid", "step", "gust")


@dataclass(frozen=True)
class Constant:
    """Constant disturbance (e.g. steady wind as an acceleration, m/s²)."""

    FORM = "bias"
    value: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Sinusoid:
    """``amplitude·sin(frequency·t + phase)`` per axis; frequency in rad/s, phase in rad.

    ``random_phase=True`` draws each phase uniformly in [0, 2π) per env and
    agent at reset, from the env's generator.
    """

    FORM = "sinusoid"
    amplitude: tuple[float, float, float]
    frequency: tuple[float, float, float]
    phase: tuple[float, float, float] = (0.0, 0.0, 0.0)
    random_phase: bool = False


@dataclass(frozen=True)
class Step:
    """A step of ``value`` switched on at ``time`` (s)."""

    FORM = "step"
    time: float
    value: tuple[float, float, float]


@dataclass(frozen=True)
class Gust:
    """Ornstein-Uhlenbeck gusts: stationary std ``sigma`` per axis, correlation time ``tau`` (s).

    Independent per env and agent; the initial value is drawn from the
    stationary distribution at reset. It lowers to the bias form: its current
    value is added to the constant part once per control period.
    """

    FORM = "gust"
    sigma: tuple[float, float, float]
    tau: float


Component = Constant | Sinusoid | Step | Gust

# Table 1 of the paper. cos(x) is written as sin(x + π/2).
_HALF_PI = 0.5 * math.pi
PAPER_POSITION = Sinusoid(
    amplitude=(0.002, 0.002, 0.003), frequency=(1.0, 2.0, 3.0), phase=(5.0, 3.0 + _HALF_PI, 2.0)
)
PAPER_ATTITUDE = Sinusoid(
    amplitude=(0.8, 1.0, 0.5), frequency=(0.4, 0.3, 0.3), phase=(5.0, 3.0 + _HALF_PI, 2.0)
)

#: ``build(spec, channel, where)``: the components of one validated spec.
Builder = Callable[[Mapping[str, Any], str, str], tuple[Component, ...]]


@dataclass(frozen=True)
class DisturbanceType:
    """A ``type`` of the scenario files' disturbance tables: its keys and its builder.

    ``required`` keys must be given, ``optional`` ones may be; ``build`` gets the
    spec with only those keys (and ``"type"``) and returns its components.
    """

    required: frozenset[str]
    optional: frozenset[str]
    build: Builder

    @property
    def keys(self) -> frozenset[str]:
        return self.required | self.optional


#: The registry of disturbance types, in the order the docs list them.
TYPES: dict[str, DisturbanceType] = {}


def register(
    name: str, required: Sequence[str] = (), optional: Sequence[str] = ()
) -> Callable[[Builder], Builder]:
    """Register a disturbance ``type``: ``@register("name", required=..., optional=...)``
    over its builder. Its keys then need a row in ``docs/hooks.py``."""

    def add(build: Builder) -> Builder:
        if name in TYPES:
            raise ValueError(f"disturbance type {name!r} is already registered")
        TYPES[name] = DisturbanceType(frozenset(required), frozenset(optional), build)
        return build

    return add


@register("paper")
def _paper(spec: Mapping[str, Any], channel: str, where: str) -> tuple[Component, ...]:
    """That channel's Table 1 entry."""
    return (PAPER_POSITION if channel == "position" else PAPER_ATTITUDE,)


@register("none")
def _none(spec: Mapping[str, Any], channel: str, where: str) -> tuple[Component, ...]:
    return ()


@register("wind", required=("value",))  # (decorators apply bottom up: "constant" first)
@register("constant", required=("value",))
def _constant(spec: Mapping[str, Any], channel: str, where: str) -> tuple[Component, ...]:
    return (Constant(_vec3(spec["value"], where, "value")),)


@register("sinusoid", required=("amplitude", "frequency"), optional=("phase", "random_phase"))
def _sinusoid(spec: Mapping[str, Any], channel: str, where: str) -> tuple[Component, ...]:
    return (
        Sinusoid(
            _vec3(spec["amplitude"], where, "amplitude"),
            _vec3(spec["frequency"], where, "frequency"),
            _vec3(spec.get("phase", 0.0), where, "phase"),
            V.check_bool(spec.get("random_phase", False), f"{where}.random_phase"),
        ),
    )


@register("step", required=("time", "value"))
def _step(spec: Mapping[str, Any], channel: str, where: str) -> tuple[Component, ...]:
    t = V.check_real(spec["time"], f"{where}.time", low=0.0, high=V.MAX_DURATION, unit="s")
    return (Step(t, _vec3(spec["value"], where, "value")),)


@register("gust", required=("sigma", "tau"))
def _gust(spec: Mapping[str, Any], channel: str, where: str) -> tuple[Component, ...]:
    sigma = _vec3(spec["sigma"], where, "sigma")
    tau = spec["tau"]
    try:
        tau = V.check_real(
            tau, f"{where}.tau", low=0.0, low_open=True, high=V.MAX_DURATION, unit="s"
        )
    except V.ConfigTypeError:
        raise
    except ValueError:
        raise ValueError(
            f"{where}.tau={V.show(tau)}: a gust needs a finite tau > 0 s "
            f"(at most {V.MAX_DURATION:g} s)"
        ) from None
    return (Gust(sigma, tau),)


#: The shipped types' names (the registry itself is :data:`TYPES`).
DISTURBANCE_TYPES = tuple(TYPES)


def make_component(spec: Mapping[str, Any], *, channel: str, where: str) -> tuple[Component, ...]:
    """Build components from a ``{"type": ..., **params}`` mapping, through :data:`TYPES`.

    ``channel`` is ``"position"`` or ``"attitude"`` (``type = "paper"`` means that
    channel's Table 1 entry). ``where`` names the config location for errors.
    """
    names = tuple(TYPES)  # at call time: types registered after import count too
    if not isinstance(spec, Mapping) or "type" not in spec:
        raise ValueError(f"{where}: each disturbance needs a 'type' (one of {names})")
    kind = V.check_choice(spec["type"], f"{where}.type", names)
    dtype = TYPES[kind]
    extra = set(spec) - dtype.keys - {"type"}
    if extra:
        raise ValueError(
            f"{where}: unknown key(s) {sorted(extra, key=repr)} for type {kind!r}; "
            f"allowed: {sorted(dtype.keys)}"
        )
    missing = sorted(dtype.required - set(spec))
    if missing:
        raise ValueError(f"{where}: type {kind!r} needs key {missing[0]!r}")
    return dtype.build(spec, channel, where)


@dataclass(frozen=True)
class Channel:
    """A composed disturbance channel: the sum of its components."""

    components: tuple[Component, ...] = ()

    def of_form(self, form: str) -> list[Any]:
        """The components that lower to array form ``form`` (one of :data:`FORMS`), in order."""
        return [c for c in self.components if c.FORM == form]

    @property
    def gusts(self) -> tuple[Gust, ...]:
        return tuple(self.of_form("gust"))

    def compile(self, n_agents: int, rngs: Sequence[np.random.Generator]) -> ChannelArrays:
        """Array form for ``len(rngs)`` envs; env b draws its randomness from ``rngs[b]``."""
        batch = len(rngs)
        sins, steps = self.of_form("sinusoid"), self.of_form("step")
        const = np.zeros(3)
        for c in self.of_form("bias"):
            const += c.value
        sin = np.zeros((batch, n_agents, len(sins), 3, 3))
        for k, s in enumerate(sins):
            sin[:, :, k, 0] = s.amplitude
            sin[:, :, k, 1] = s.frequency
            sin[:, :, k, 2] = s.phase
            if s.random_phase:
                for b, rng in enumerate(rngs):
                    sin[b, :, k, 2] = rng.uniform(0.0, 2.0 * math.pi, size=(n_agents, 3))
        stp = np.zeros((batch, n_agents, len(steps), 4))
        for k, s in enumerate(steps):
            stp[:, :, k, 0] = s.time
            stp[:, :, k, 1:] = s.value
        gust_sigma = np.array([g.sigma for g in self.gusts]).reshape(-1, 3)
        gust_tau = np.array([g.tau for g in self.gusts])
        gust_state = np.zeros((len(gust_tau), batch, n_agents, 3))
        if len(gust_tau):
            for b, rng in enumerate(rngs):
                gust_state[:, b] = rng.standard_normal((len(gust_tau), n_agents, 3))
            gust_state *= gust_sigma[:, None, None, :]
        arrays = ChannelArrays(
            constant=np.broadcast_to(const, (batch, n_agents, 3)).copy(),
            bias=np.zeros((batch, n_agents, 3)),
            sinusoids=sin,
            steps=stp,
            gust_sigma=gust_sigma,
            gust_tau=gust_tau,
            gust_state=gust_state,
        )
        arrays.refresh_bias()
        return arrays


@dataclass(eq=False)
class ChannelArrays:
    """Array form of a channel for a batch (mutable: the gust state evolves).

    Fields: ``constant`` (B, n, 3); ``bias`` (B, n, 3) = constant + Σ gusts;
    ``sinusoids`` (B, n, K, 3, 3) with [amplitude, ω, phase] rows; ``steps``
    (B, n, S, 4) with [t_s, vx, vy, vz]; gust parameters (G, 3), (G,) and
    state (G, B, n, 3).
    """

    constant: FloatArray
    bias: FloatArray
    sinusoids: FloatArray
    steps: FloatArray
    gust_sigma: FloatArray
    gust_tau: FloatArray
    gust_state: FloatArray

    def refresh_bias(self) -> None:
        np.copyto(self.bias, self.constant)
        if self.gust_tau.size:
            self.bias += self.gust_state.sum(axis=0)

    def advance_gusts(self, dt: float, rngs: Sequence[np.random.Generator]) -> None:
        """Exact OU transition of every gust state over ``dt`` s; env b draws from ``rngs[b]``."""
        if not self.gust_tau.size:
            return
        decay = np.exp(-dt / self.gust_tau)[:, None, None, None]
        spread = (self.gust_sigma * np.sqrt(1.0 - decay[:, :, 0, 0] ** 2))[:, None, None, :]
        g, _, n, _ = self.gust_state.shape
        noise = np.stack([rng.standard_normal((g, n, 3)) for rng in rngs], axis=1)
        self.gust_state *= decay
        self.gust_state += spread * noise
        self.refresh_bias()

    def value(self, t: FloatArray) -> FloatArray:
        """True channel value (B, n, 3) at times ``t`` (B,), evaluated in numpy for logging."""
        out = np.array(self.bias)
        _channel_batch(self.bias, self.sinusoids, self.steps, np.asarray(t, np.float64), out)
        return out

    def reset_rows(self, rows: np.ndarray, fresh: ChannelArrays) -> None:
        """Overwrite env rows ``rows`` with a channel compiled for ``len(rows)`` envs."""
        self.constant[rows] = fresh.constant
        self.sinusoids[rows] = fresh.sinusoids
        self.steps[rows] = fresh.steps
        self.gust_state[:, rows] = fresh.gust_state
        self.refresh_bias()


@inlined
def channel_value(
    bias: FloatArray, sinusoids: FloatArray, steps: FloatArray, b: int, i: int, k: int, t: float
) -> float:
    """Axis ``k`` of the channel for env ``b``, agent ``i`` at time ``t``."""
    v = bias[b, i, k]
    for s in range(sinusoids.shape[2]):
        v += sinusoids[b, i, s, 0, k] * vm.sin(
            sinusoids[b, i, s, 1, k] * t + sinusoids[b, i, s, 2, k]
        )
    for s in range(steps.shape[2]):
        if t >= steps[b, i, s, 0]:
            v += steps[b, i, s, 1 + k]
    return v


# A channel's series state for a block of rows (series_start, series_points): the
# bias, then per sinusoid these 5 fields, each 3·width values (axis-major: axis k
# of row r at k·width + r).
SERIES_FIELDS = 5


@inlined
def series_size(sinusoids: FloatArray) -> int:
    """Fields of a channel's series state (each 3·width values) for its sinusoid array."""
    return 1 + SERIES_FIELDS * sinusoids.shape[2]


@inlined
def _sinusoid_fields(at: int, s: int, width: int) -> tuple[int, int, int, int, int]:
    """Where sinusoid ``s``'s 5 fields start in a series state at ``at``, as unsigned
    offsets: numba wraps a negative signed index around, and the check for it
    (offsets known only at run time) keeps LLVM from vectorising the loops."""
    n3 = np.uint64(3 * width)
    f0 = np.uint64(at + (1 + SERIES_FIELDS * s) * 3 * width)
    f1 = f0 + n3
    f2 = f1 + n3
    f3 = f2 + n3
    return f0, f1, f2, f3, f3 + n3


@inlined
def series_start(
    bias: FloatArray,
    sinusoids: FloatArray,
    env: np.ndarray,
    agent: np.ndarray,
    t: FloatArray,
    dt: float,
    w: FloatArray,
    at: int,
    width: int,
) -> None:
    """Start the series of :func:`channel_value` (3 axes) of agents ``(env[r], agent[r])``,
    r < ``width``, at point 0, their env's ``t``, with points ``dt`` apart: the physics
    kernel's RK4 stage times (dt = h/2) for a block of rows.

    Writes the state into ``w[at + (3·f + k)·width + r]`` (:func:`series_size` fields
    f): the bias, then per sinusoid its amplitude, the ``sincos`` of its phase at t
    and the ``sincos`` of ω·dt. One ``sincos`` per sinusoid for the phase and one
    for the step; :func:`series_points` rotates the pair by the angle-addition
    formulas (4 products per point instead of a sine).
    """
    n3 = np.uint64(3 * width)  # unsigned offsets (see _sinusoid_fields)
    for k in range(3):
        for r in range(width):
            w[np.uint64(at + k * width + r)] = bias[env[r], agent[r], k]
    for s in range(sinusoids.shape[2]):
        f0, f1, f2, f3, f4 = _sinusoid_fields(at, s, width)
        for k in range(3):
            for r in range(width):
                b, i = env[r], agent[r]
                omega = sinusoids[b, i, s, 1, k]
                q = np.uint64(k * width + r)
                w[f0 + q] = sinusoids[b, i, s, 0, k]
                w[f1 + q] = omega * t[b] + sinusoids[b, i, s, 2, k]
                w[f3 + q] = omega * dt
        for q in range(n3):
            sn, cs = vm.sincos(w[f1 + q])
            sd, cd = vm.sincos(w[f3 + q])
            w[f1 + q], w[f2 + q] = sn, cs
            w[f3 + q], w[f4 + q] = sd, cd


@inlined
def series_points(
    sinusoids: FloatArray,
    steps: FloatArray,
    env: np.ndarray,
    agent: np.ndarray,
    t: FloatArray,
    dt: float,
    j: int,
    w: FloatArray,
    at: int,
    out: int,
    stride: int,
    width: int,
) -> None:
    """Points j, j + 1, j + 2 (times ``t + j·dt``: an RK4 substep's start, middle and
    end) of the series started by :func:`series_start` at ``w[at:]``, axis k of row
    r at point j + m into ``w[out + m·stride + k·width + r]``. The state ends at
    point j + 2, the next substep's first: the caller asks for j = 0, 2, 4, ...

    Each loop runs over the 3·width (axis, row) pairs, whose recurrences are
    independent, so it vectorises. Compiled with the same flags, point 0 equals
    :func:`channel_value` exactly (the kernel's FMA contraction moves both at
    rounding level); each rotation adds a few ulps of the amplitude
    (``tests/test_disturbances.py``).
    """
    n3 = np.uint64(3 * width)  # unsigned offsets (see _sinusoid_fields)
    o0 = np.uint64(out)
    o1 = o0 + np.uint64(stride)
    o2 = o1 + np.uint64(stride)
    a0 = np.uint64(at)
    for q in range(n3):
        bias = w[a0 + q]
        w[o0 + q], w[o1 + q], w[o2 + q] = bias, bias, bias
    for s in range(sinusoids.shape[2]):
        f0, f1, f2, f3, f4 = _sinusoid_fields(at, s, width)
        for q in range(n3):
            amp, sn, cs, sd, cd = w[f0 + q], w[f1 + q], w[f2 + q], w[f3 + q], w[f4 + q]
            w[o0 + q] += amp * sn
            sn, cs = sn * cd + cs * sd, cs * cd - sn * sd
            w[o1 + q] += amp * sn
            sn, cs = sn * cd + cs * sd, cs * cd - sn * sd
            w[o2 + q] += amp * sn
            w[f1 + q], w[f2 + q] = sn, cs
    for s in range(steps.shape[2]):
        for k in range(3):
            for r in range(width):
                b, i = env[r], agent[r]
                for m in range(3):
                    if t[b] + (j + m) * dt >= steps[b, i, s, 0]:
                        w[np.uint64(out + m * stride + k * width + r)] += steps[b, i, s, 1 + k]


@calls_helpers
def _channel_batch(
    bias: FloatArray, sinusoids: FloatArray, steps: FloatArray, t: FloatArray, out: FloatArray
) -> None:
    for b in range(bias.shape[0]):
        for i in range(bias.shape[1]):
            for k in range(3):
                out[b, i, k] = channel_value(bias, sinusoids, steps, b, i, k, t[b])


def channel_from_specs(specs: Sequence[Mapping[str, Any]], *, channel: str, where: str) -> Channel:
    """Compose a channel from a list of component specs (the scenario file form)."""
    if not isinstance(specs, list | tuple):
        raise V.ConfigTypeError(
            f"{where}: expected a list of disturbance tables, got {V.show(specs)}"
        )
    comps: list[Component] = []
    for k, spec in enumerate(specs):
        comps.extend(make_component(spec, channel=channel, where=f"{where}[{k}]"))
    return Channel(tuple(comps))
