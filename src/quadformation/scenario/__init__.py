"""The scenario: one frozen, validated configuration tree.

A scenario is declared once as a nested mapping (a TOML file under ``envs/``,
a named preset, or a dict), validated once by :meth:`Scenario.from_dict`, and
frozen. Unknown keys, wrong types and impossible values raise a ``ValueError``
that names the key. Overrides go through the same path
(:meth:`Scenario.replace`), so a derived scenario is validated like any other.

The full schema (every key with its unit, default and allowed values, the
valid kinds, and a worked example file) is docs/scenarios.md. In short,
``n_agents`` and ``[initial]`` are required and every other key has a default.
The defaults are not the paper's setup: without a ``[disturbance]`` section a
scenario has no disturbances, and the controller uses the ``default`` gains::

    name, description, n_agents, expert_solves (bool: the default expert is
                  expected to solve it; tests hold shipped files to it)
    [time]        physics_step (s), control_period (s), duration (s), integrator
    [topology]    kind + builder arguments (topology.py)
    [formation]   kind + builder arguments, or offsets = [[x, y, z], ...] (m)
    [reference]   kind + trajectory arguments (references.py)
    [vehicle]     nominal mass/inertia/arm/moment factor, errors, randomisation
    [actuator]    thrust and torque limits, enforce
    [initial]     positions / attitudes, or a random region
    [disturbance] attitude_unit, position = [...], attitude = [...]
    [controller]  gains preset and overrides of the attitude/position laws
    [sensor_noise] position/velocity/attitude/rate standard deviations
    [termination] tilt limit, bound radius, ground, collision radius
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from .. import _validate as V
from ..control.gains import Gains, get_gains
from ..sim.disturbances import ATTITUDE_UNITS, Channel, channel_from_specs
from ..sim.dynamics import INTEGRATORS
from . import formations, references, topology

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]


def _check_keys(d: Any, allowed: set[str], where: str) -> None:
    V.check_table(d, where, allowed)


def _num(
    v: Any,
    where: str,
    *,
    low: float | None = None,
    strict: bool = False,
    high: float | None = None,
    unit: str = "",
) -> float:
    return V.check_real(v, where, low=low, low_open=strict, high=high, unit=unit)


def _range(v: Any, where: str) -> tuple[float, float]:
    lo, hi = V.MIN_RELATIVE, V.MAX_RELATIVE
    arr = V.check_array(
        v, where, (2,), low=lo, high=hi, describe=f"[low, high] with {lo} <= low <= high <= {hi}"
    )
    if arr[0] > arr[1]:
        raise ValueError(f"{where}={V.show(v)}: expected [low, high] with low <= high")
    return (float(arr[0]), float(arr[1]))


@dataclass(frozen=True)
class TimeConfig:
    """Time settings. ``control_period`` must be a whole multiple of ``physics_step``."""

    physics_step: float = 0.001  # s
    control_period: float = 0.01  # s
    duration: float = 40.0  # s
    integrator: str = "rk4"

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return round(self.control_period / self.physics_step)

    @property
    def max_cycles(self) -> int:
        """Control periods per episode."""
        return round(self.duration / self.control_period)


@dataclass(frozen=True)
class Vehicle:
    """Quadrotor parameters. Nominal values are what controllers know (Table 1).

    True values: m = m°(1 + mass_error), J = J° + inertia_error (absolute, kg·m²,
    Table 1's ΔJ), l = l°, c = c°; each then scaled by (1 + U(range)) drawn per
    env and agent at reset from the ``randomize_*`` ranges (relative).
    """

    mass: float = 0.468  # kg, nominal m°
    inertia: tuple[float, float, float] = (0.0020, 0.0022, 0.0030)  # kg m², nominal J°
    inertia_error: tuple[float, float, float] = (0.0003, 0.0002, -0.0004)  # kg m², ΔJ
    mass_error: float = 0.0  # relative
    arm_length: float = 0.225  # m, l (not given by the paper)
    moment_factor: float = 0.05  # m, c (not given by the paper)
    gravity: float = 9.81  # m/s²
    randomize_mass: tuple[float, float] = (0.0, 0.0)
    randomize_inertia: tuple[float, float] = (0.0, 0.0)
    randomize_arm_length: tuple[float, float] = (0.0, 0.0)
    randomize_moment_factor: tuple[float, float] = (0.0, 0.0)

    @property
    def hover_thrust(self) -> float:
        """Nominal hover thrust m°·g (N)."""
        return self.mass * self.gravity


@dataclass(frozen=True)
class Actuator:
    """Actuator limits. ``enforce=False`` leaves the plant unlimited (the paper);
    the limits still scale the ``thrust_torque`` action box. Saturation, when
    enforced, is reported per step (``infos["saturated"]``)."""

    thrust_min: float = 0.0  # N
    thrust_max_ratio: float = 4.0  # T_max = ratio·m°·g (m°·g: nominal hover thrust)
    torque_max: tuple[float, float, float] = (5.0, 5.0, 5.0)  # τ bounds (N, N, N)
    enforce: bool = False


@dataclass(frozen=True)
class Initial:
    """Initial conditions. Either fixed ``positions`` (n, 3) or a uniform ``region``
    [[low xyz], [high xyz]] (m) drawn per reset; velocities, rates and observer
    states start at zero."""

    positions: tuple[tuple[float, float, float], ...] | None = None
    attitudes: tuple[tuple[float, float, float], ...] | None = None
    region: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of white Gaussian noise on observations."""

    position: float = 0.0  # m, on relative position errors
    velocity: float = 0.0  # m/s
    attitude: float = 0.0  # rad
    rate: float = 0.0  # rad/s

    @property
    def active(self) -> bool:
        return any(getattr(self, f.name) > 0 for f in fields(self))


@dataclass(frozen=True)
class Termination:
    """Crash conditions that end an episode (reason reported in infos)."""

    tilt_limit_deg: float = 85.0
    bound_radius: float = 100.0  # m, distance from the leader's reference
    ground_height: float | None = None  # m, crash if any agent's z falls below
    collision_radius: float | None = None  # m, crash if two agents come closer


@dataclass(frozen=True)
class Switching:
    """A schedule or a Markov chain over communication graphs (``[comms.switching]``).

    ``graphs[0]`` is the scenario's ``[topology]``, ``graphs[1:]`` the tables of
    ``comms.switching.graphs``. Either ``schedule`` holds ``(time s, graph index)``
    pairs, the first at time 0, each graph in force from its time on; or
    ``transition`` is a row-stochastic (G, G) matrix: each control period, env b
    moves from graph g to graph h with probability ``transition[g, h]``, starting
    from graph 0 at reset.
    """

    graphs: tuple[topology.Topology, ...]
    schedule: tuple[tuple[float, int], ...] | None = None
    transition: np.ndarray | None = None

    @property
    def max_in_degree(self) -> int:
        return max(g.max_in_degree for g in self.graphs)


@dataclass(frozen=True)
class Comms:
    """Communication faults (``[comms]``); all off by default.

    ``packet_loss`` and ``leader_loss``: the probability that a directed
    neighbour link j → i, or a leader link, delivers nothing in a control
    period; the receiver then holds the last message it got, and knows its age.
    ``delay`` and ``leader_delay``: ``(low, high)`` seconds, whole multiples of
    the control period; each link's delay is drawn uniformly from the multiples
    in [low, high] at reset (fixed when low == high). ``switching``: graphs that
    change over time (None: the ``[topology]`` throughout).
    """

    packet_loss: float = 0.0
    delay: tuple[float, float] = (0.0, 0.0)
    leader_loss: float = 0.0
    leader_delay: tuple[float, float] = (0.0, 0.0)
    switching: Switching | None = None

    @property
    def active(self) -> bool:
        return bool(
            self.packet_loss > 0
            or self.leader_loss > 0
            or self.delay[1] > 0
            or self.leader_delay[1] > 0
            or self.switching is not None
        )


@dataclass(frozen=True)
class Failure:
    """One ``[[failures]]`` entry: agent ``agent`` fails at ``time`` s.

    ``kind = "motor_out"``: from then on its thrust is at most ``fraction`` of
    T_max (the ``[actuator]``'s thrust_max_ratio · m°g), whatever its command;
    it stays in the team. ``kind = "drop_out"``: it leaves the team. A failed
    drone that would crash leaves the team instead of ending the episode.
    """

    agent: int
    time: float
    kind: str
    fraction: float = 0.5


FAILURE_KINDS = ("motor_out", "drop_out")
FAILURE_KEYS = frozenset({"agent", "time", "kind", "fraction"})


# A delay of more control periods than this is refused: the receivers keep that
# many past messages per agent and env.
MAX_DELAY_PERIODS = 1000
COMMS_KEYS = frozenset({"packet_loss", "delay", "leader_loss", "leader_delay", "switching"})
SWITCHING_KEYS = frozenset({"graphs", "schedule", "transition"})


_PAPER_POSITIONS = ((-3.0, 5.0, 0.0), (1.0, -4.0, 0.0), (2.0, 3.0, 0.0))

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {
        "name": "paper",
        "description": "Section 4 of the paper: 3 quadrotors, triangle, helix, Table 1.",
        "n_agents": 3,
        "topology": {"kind": "paper"},
        "formation": {"kind": "paper"},
        "reference": {"kind": "helix"},
        "initial": {"positions": [list(p) for p in _PAPER_POSITIONS]},
        "disturbance": {
            "attitude_unit": "angular_acceleration",
            "position": [{"type": "paper"}],
            "attitude": [{"type": "paper"}],
        },
    },
}


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated, frozen scenario. Build with :func:`load_scenario` or :meth:`from_dict`."""

    name: str
    description: str
    n_agents: int
    time: TimeConfig
    topology: topology.Topology
    offsets: np.ndarray  # (n, 3) m, formation offsets Δ_i
    formation_name: str
    reference: Any  # a references.* trajectory: t -> (p, v, a)
    vehicle: Vehicle
    actuator: Actuator
    initial: Initial
    position_disturbance: Channel
    attitude_disturbance: Channel
    attitude_unit: str
    gains: Gains
    sensor_noise: SensorNoise
    termination: Termination
    comms: Comms
    failures: tuple[Failure, ...]
    spec: Mapping[str, Any]  # the validated source mapping, for replace() and saving
    # Whether the default expert is expected to solve it (tests hold shipped files to it).
    expert_solves: bool = True

    @property
    def agents(self) -> list[str]:
        return [f"drone_{i}" for i in range(self.n_agents)]

    @property
    def thrust_max(self) -> float:
        return self.actuator.thrust_max_ratio * self.vehicle.hover_thrust

    def replace(self, **overrides: Any) -> Scenario:
        """A new scenario with top-level keys or whole sections overridden.

        Section values are merged key by key, e.g.
        ``scenario.replace(time={"control_period": 0.005})``.
        """
        return Scenario.from_dict(_merge(self.spec, overrides))

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any]) -> Scenario:
        return _build(spec)


#: Top-level keys of a scenario mapping.
SECTIONS = {
    "expert_solves",
    "name",
    "description",
    "n_agents",
    "time",
    "topology",
    "formation",
    "reference",
    "vehicle",
    "actuator",
    "initial",
    "disturbance",
    "controller",
    "sensor_noise",
    "termination",
    "comms",
    "failures",
}


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(dict(base))
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _dataclass_section(cls: type, d: Mapping[str, Any], where: str, convert: dict) -> Any:
    _check_keys(d, {f.name for f in fields(cls)}, where)
    kwargs = {}
    for k, v in d.items():
        kwargs[k] = convert[k](v, f"{where}.{k}") if k in convert else v
    return cls(**kwargs)


def _per(n: int, sep: str = "") -> str:
    return f"{sep}one per agent, n_agents = {n}"


def _points(
    v: Any, n: int, where: str, limit: float = V.MAX_LENGTH, unit: str = "m", per: str = ""
) -> tuple[tuple[float, float, float], ...]:
    arr = V.check_array(
        v, where, (n, 3), low=-limit, high=limit, unit=unit, describe=f"{n} rows [x, y, z]{per}"
    )
    return tuple(tuple(float(x) for x in row) for row in arr)  # type: ignore[return-value]


# The keys a [topology] table may hold: "kind" and the arguments of its kinds.
TOPOLOGY_KEYS = frozenset(
    {
        "kind",
        "directed",
        "leader",
        "weight",
        "edge_probability",
        "seed",
        "edges",
        "weights",
        "adjacency",
        "leader_weights",
        "hub",
    }
)


def _build_topology(d: Mapping[str, Any], n: int, where: str = "topology") -> topology.Topology:
    _check_keys(d, set(TOPOLOGY_KEYS), where)
    args = {k: v for k, v in d.items() if k != "kind"}
    return topology.make(d.get("kind", "chain"), n, where=where, **args)


def _delay_range(v: Any, where: str, period: float) -> tuple[float, float]:
    """A delay (s) or [low, high] (s): whole multiples of the control period."""
    if isinstance(v, list | tuple):
        if len(v) != 2:
            raise ValueError(f"{where}={v!r}: expected a number of seconds or [low, high]")
        lo, hi = (_num(x, f"{where}[{k}]", low=0.0, unit="s") for k, x in enumerate(v))
        if lo > hi:
            raise ValueError(f"{where}={v!r}: low must not exceed high")
    else:
        lo = hi = _num(v, where, low=0.0, unit="s")
    for x in (lo, hi):
        steps = x / period
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ValueError(
                f"{where}={v!r}: a delay must be a whole multiple of time.control_period="
                f"{period:g} s (got {x:g} s = {steps:g} periods)"
            )
        if round(steps) > MAX_DELAY_PERIODS:
            raise ValueError(
                f"{where}={v!r}: {x:g} s is {round(steps)} control periods; allowed at most "
                f"{MAX_DELAY_PERIODS}"
            )
    return float(lo), float(hi)


def _build_switching(d: Any, n: int, base: topology.Topology) -> Switching:
    where = "comms.switching"
    d = V.check_table(d, where)
    _check_keys(d, set(SWITCHING_KEYS), where)
    tables = d.get("graphs")
    if not isinstance(tables, list | tuple) or not tables:
        raise ValueError(
            f"{where}.graphs={tables!r}: expected a list of one or more [topology] tables "
            "(graph 0 is the scenario's [topology]; these are graphs 1, 2, ...)"
        )
    more = (
        _build_topology(V.check_table(t, f"{where}.graphs[{k}]"), n, f"{where}.graphs[{k}]")
        for k, t in enumerate(tables)
    )
    graphs = (base, *more)
    G = len(graphs)
    if ("schedule" in d) == ("transition" in d):
        raise ValueError(f"{where}: give either 'schedule' or 'transition', not both or neither")
    if "schedule" in d:
        rows = d["schedule"]
        if not isinstance(rows, list | tuple) or not rows:
            raise ValueError(f"{where}.schedule={rows!r}: expected a list of [time s, graph]")
        schedule = []
        for k, row in enumerate(rows):
            w = f"{where}.schedule[{k}]"
            if not isinstance(row, list | tuple) or len(row) != 2:
                raise ValueError(f"{w}={row!r}: expected [time s, graph index]")
            t = _num(row[0], f"{w}[0]", low=0.0, high=V.MAX_DURATION, unit="s")
            g = V.check_int(row[1], f"{w}[1]", low=0, high=G - 1)
            if schedule and t <= schedule[-1][0]:
                raise ValueError(
                    f"{w}: times must increase (got {t:g} s after {schedule[-1][0]:g} s)"
                )
            schedule.append((t, g))
        if schedule[0][0] != 0.0:
            raise ValueError(
                f"{where}.schedule: the first entry must be at time 0 (got {schedule[0][0]:g} s)"
            )
        return Switching(graphs, schedule=tuple(schedule))
    p = V.check_array(
        d["transition"],
        f"{where}.transition",
        (G, G),
        low=0.0,
        high=1.0,
        describe=f"row-stochastic over the {G} graphs ([topology] and graphs)",
    )
    sums = p.sum(axis=1)
    bad = np.flatnonzero(np.abs(sums - 1.0) > 1e-9)
    if bad.size:
        raise ValueError(
            f"{where}.transition: row {int(bad[0])} sums to {sums[bad[0]]:g}; "
            "every row must sum to 1"
        )
    p = np.array(p, dtype=np.float64)
    p.setflags(write=False)
    return Switching(graphs, transition=p)


def _build_comms(d: Any, n: int, base: topology.Topology, period: float) -> Comms:
    d = V.check_table(d, "comms")
    _check_keys(d, set(COMMS_KEYS), "comms")
    prob = {"low": 0.0, "high": 1.0}
    return Comms(
        packet_loss=_num(d.get("packet_loss", 0.0), "comms.packet_loss", **prob),
        delay=_delay_range(d.get("delay", 0.0), "comms.delay", period),
        leader_loss=_num(d.get("leader_loss", 0.0), "comms.leader_loss", **prob),
        leader_delay=_delay_range(d.get("leader_delay", 0.0), "comms.leader_delay", period),
        switching=_build_switching(d["switching"], n, base) if "switching" in d else None,
    )


def _build_failures(entries: Any, n: int) -> tuple[Failure, ...]:
    where = "failures"
    if not isinstance(entries, list | tuple):
        raise ValueError(
            f"{where}={entries!r}: expected a list of tables ([[failures]] entries) "
            "with keys agent, time, kind (and fraction for motor_out)"
        )
    out = []
    for k, e in enumerate(entries):
        w = f"{where}[{k}]"
        e = V.check_table(e, w)
        _check_keys(e, set(FAILURE_KEYS), w)
        for key in ("agent", "time", "kind"):
            if key not in e:
                raise ValueError(f"{w}: '{key}' is required")
        kind = V.check_choice(e["kind"], f"{w}.kind", FAILURE_KINDS)
        if kind == "drop_out" and "fraction" in e:
            raise ValueError(f"{w}: 'fraction' is for kind 'motor_out' only")
        out.append(
            Failure(
                agent=V.check_int(e["agent"], f"{w}.agent", low=0, high=n - 1),
                # Past the episode's end is allowed (it never happens): a shortened
                # duration keeps a scenario file valid.
                time=_num(e["time"], f"{w}.time", low=0.0, high=V.MAX_DURATION, unit="s"),
                kind=kind,
                fraction=_num(e.get("fraction", 0.5), f"{w}.fraction", low=0.0, high=1.0),
            )
        )
    agents = [f.agent for f in out]
    twice = sorted({a for a in agents if agents.count(a) > 1})
    if twice:
        raise ValueError(f"{where}: agent(s) {twice} fail more than once; give one entry each")
    return tuple(out)


def _build_formation(d: Mapping[str, Any], n: int) -> tuple[np.ndarray, str]:
    d = dict(V.check_table(d, "formation"))
    if "offsets" in d:
        _check_keys(d, {"offsets", "kind"}, "formation")
        lim = V.MAX_LENGTH
        offsets = V.check_array(
            d["offsets"],
            "formation.offsets",
            (n, 3),
            low=-lim,
            high=lim,
            unit="m",
            describe=_per(n),
        )
        return formations.from_array(offsets, n), "custom"
    kind = V.check_choice(d.pop("kind", "polygon"), "formation.kind", formations.FORMATIONS)
    try:
        return formations.make(kind, n, **d), kind
    except (TypeError, ValueError) as exc:
        raise ValueError(f"formation (kind {kind!r}, n_agents = {n}): {exc}") from None


def _build_reference(d: Mapping[str, Any]) -> Any:
    d = dict(V.check_table(d, "reference"))
    kind = V.check_choice(d.pop("kind", "helix"), "reference.kind", references.REFERENCES)
    try:
        return references.make(kind, **d)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"reference: {exc}") from None


def _build(spec: Mapping[str, Any]) -> Scenario:
    _check_keys(spec, SECTIONS, "scenario")
    spec = copy.deepcopy(dict(spec))
    if "n_agents" not in spec:
        raise ValueError("scenario: 'n_agents' is required (a whole number >= 1)")
    n = V.check_int(spec["n_agents"], "scenario.n_agents", low=1, high=V.MAX_AGENTS)
    spec["n_agents"] = n
    name = V.check_str(spec.get("name", "custom"), "scenario.name")
    desc = V.check_str(spec.get("description", ""), "scenario.description")
    expert_solves = V.check_bool(spec.get("expert_solves", True), "scenario.expert_solves")

    time = _dataclass_section(
        TimeConfig,
        spec.get("time", {}),
        "time",
        {
            "physics_step": lambda v, w: _num(
                v, w, low=V.MIN_PHYSICS_STEP, high=V.MAX_PHYSICS_STEP, unit="s"
            ),
            "control_period": lambda v, w: _num(
                v, w, low=0.0, strict=True, high=V.MAX_CONTROL_PERIOD, unit="s"
            ),
            "duration": lambda v, w: _num(
                v, w, low=0.0, strict=True, high=V.MAX_DURATION, unit="s"
            ),
            "integrator": lambda v, w: V.check_choice(v, w, sorted(INTEGRATORS)),
        },
    )
    ratio = time.control_period / time.physics_step
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise ValueError(
            f"time.control_period={time.control_period} must be a whole multiple (>= 1) "
            f"of time.physics_step={time.physics_step}"
        )
    if time.substeps > V.MAX_SUBSTEPS:
        raise ValueError(
            f"time.control_period={time.control_period} / time.physics_step="
            f"{time.physics_step} = {time.substeps} physics steps per control period; "
            f"allowed at most {V.MAX_SUBSTEPS} (raise physics_step)"
        )
    if time.max_cycles < 1:
        raise ValueError(f"time.duration={time.duration} is shorter than one control period")

    topo = _build_topology(spec.get("topology", {"kind": "chain"}), n)
    comms = _build_comms(spec.get("comms", {}), n, topo, time.control_period)
    failures = _build_failures(spec.get("failures", []), n)
    offsets, formation_name = _build_formation(spec.get("formation", {"kind": "polygon"}), n)
    reference = _build_reference(spec.get("reference", {"kind": "helix"}))

    rng_keys = (
        "randomize_mass",
        "randomize_inertia",
        "randomize_arm_length",
        "randomize_moment_factor",
    )
    pos = {"low": 0.0, "strict": True}
    vconv: dict[str, Any] = {
        "mass": lambda v, w: _num(v, w, **pos, high=V.MAX_MASS, unit="kg"),
        "inertia": lambda v, w: V.check_vec3(
            v, w, low=0.0, low_open=True, high=V.MAX_INERTIA, unit="kg m²"
        ),
        "inertia_error": lambda v, w: V.check_vec3(
            v, w, low=-V.MAX_INERTIA, high=V.MAX_INERTIA, unit="kg m²"
        ),
        "mass_error": lambda v, w: _num(v, w, low=V.MIN_RELATIVE, high=V.MAX_RELATIVE),
        "arm_length": lambda v, w: _num(v, w, **pos, high=V.MAX_LENGTH, unit="m"),
        "moment_factor": lambda v, w: _num(v, w, **pos, high=V.MAX_LENGTH, unit="m"),
        # > 0: the thrust limits and the hover command are multiples of m°g.
        "gravity": lambda v, w: _num(v, w, **pos, high=V.MAX_GRAVITY, unit="m/s²"),
    }
    vconv.update({k: _range for k in rng_keys})
    vehicle = _dataclass_section(Vehicle, spec.get("vehicle", {}), "vehicle", vconv)
    if any(j + e <= 0 for j, e in zip(vehicle.inertia, vehicle.inertia_error, strict=True)):
        raise ValueError(
            f"vehicle: inertia {vehicle.inertia} + inertia_error {vehicle.inertia_error} "
            "must stay > 0 on every axis"
        )

    actuator = _dataclass_section(
        Actuator,
        spec.get("actuator", {}),
        "actuator",
        {
            "thrust_min": lambda v, w: _num(v, w, low=0.0, unit="N"),
            "thrust_max_ratio": lambda v, w: _num(v, w, **pos, high=V.MAX_THRUST_RATIO),
            "torque_max": lambda v, w: V.check_vec3(
                v, w, low=0.0, low_open=True, high=V.MAX_TORQUE, unit="N m"
            ),
            "enforce": V.check_bool,
        },
    )
    t_max = actuator.thrust_max_ratio * vehicle.hover_thrust
    if actuator.thrust_min >= t_max:
        raise ValueError(
            f"actuator.thrust_min={actuator.thrust_min} N must be below thrust_max_ratio·m°g "
            f"= {actuator.thrust_max_ratio:g} · {vehicle.mass:g} kg · {vehicle.gravity:g} m/s² "
            f"= {t_max:g} N"
        )

    ini = spec.get("initial", {})
    _check_keys(ini, {"positions", "attitudes", "region"}, "initial")
    angles = {"limit": V.MAX_ANGLE, "unit": "rad"}
    if "positions" in ini and "region" in ini:
        raise ValueError("initial: give either 'positions' or 'region', not both")
    if "positions" not in ini and "region" not in ini:
        raise ValueError("initial: needs 'positions' (n x 3) or 'region' [[low], [high]]")
    region = None
    if "region" in ini:
        r = _points(ini["region"], 2, "initial.region", per=": [low x, y, z], [high x, y, z]")
        if any(lo > hi for lo, hi in zip(r[0], r[1], strict=True)):
            raise ValueError(f"initial.region={ini['region']!r}: low must not exceed high")
        region = r
    initial = Initial(
        positions=_points(ini["positions"], n, "initial.positions", per=_per(n, ", "))
        if "positions" in ini
        else None,
        attitudes=_points(ini["attitudes"], n, "initial.attitudes", **angles, per=_per(n, ", "))
        if "attitudes" in ini
        else None,
        region=region,
    )

    dist = spec.get("disturbance", {})
    _check_keys(dist, {"attitude_unit", "position", "attitude"}, "disturbance")
    unit = dist.get("attitude_unit", "angular_acceleration")
    V.check_choice(unit, "disturbance.attitude_unit", ATTITUDE_UNITS)
    pos_dist = channel_from_specs(
        dist.get("position", []), channel="position", where="disturbance.position"
    )
    att_dist = channel_from_specs(
        dist.get("attitude", []), channel="attitude", where="disturbance.attitude"
    )

    ctrl = dict(V.check_table(spec.get("controller", {}), "controller"))
    preset = ctrl.pop("gains", "default")
    try:
        gains = get_gains(preset, "controller.gains").replace(**ctrl)
    except TypeError as exc:
        raise ValueError(f"controller: {exc}") from None

    noise = _dataclass_section(
        SensorNoise,
        spec.get("sensor_noise", {}),
        "sensor_noise",
        {
            k: (lambda v, w, hi=hi, u=u: _num(v, w, low=0.0, high=hi, unit=u))
            for k, hi, u in (
                ("position", V.MAX_LENGTH, "m"),
                ("velocity", V.MAX_SPEED, "m/s"),
                ("attitude", V.MAX_ANGLE, "rad"),
                ("rate", V.MAX_RATE, "rad/s"),
            )
        },
    )
    length = {"high": V.MAX_LENGTH, "unit": "m"}
    opt_pos = lambda v, w: None if v is None else _num(v, w, **pos, **length)  # noqa: E731
    term = _dataclass_section(
        Termination,
        spec.get("termination", {}),
        "termination",
        {
            "tilt_limit_deg": lambda v, w: _num(v, w, **pos, high=360.0, unit="deg"),
            "bound_radius": lambda v, w: _num(v, w, **pos, **length),
            "ground_height": lambda v, w: (
                None if v is None else _num(v, w, low=-V.MAX_LENGTH, **length)
            ),
            "collision_radius": opt_pos,
        },
    )

    return Scenario(
        name=name,
        description=desc,
        n_agents=n,
        time=time,
        topology=topo,
        offsets=offsets,
        formation_name=formation_name,
        reference=reference,
        vehicle=vehicle,
        actuator=actuator,
        initial=initial,
        position_disturbance=pos_dist,
        attitude_disturbance=att_dist,
        attitude_unit=unit,
        gains=gains,
        sensor_noise=noise,
        termination=term,
        comms=comms,
        failures=failures,
        spec=spec,
        expert_solves=expert_solves,
    )


def _scenario_dirs() -> list[Path]:
    package = Path(__file__).resolve().parents[1]  # the installed package, or src/quadformation
    # Installed wheel: files copied into the package; source checkout: top-level envs/.
    return [p for p in (package / "scenarios", package.parents[1] / "envs") if p.is_dir()]


def list_scenarios() -> list[str]:
    """Names of the presets and of the scenario files shipped in ``envs/``."""
    names = set(PRESETS)
    for d in _scenario_dirs():
        names.update(p.stem for p in d.glob("*.toml"))
    return sorted(names)


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except (OSError, ValueError):  # a name too long, or with a NUL byte
        return False


def _is_dir(path: Path) -> bool:
    try:
        return path.is_dir()
    except (OSError, ValueError):
        return False


def _read_toml(path: Path) -> dict[str, Any]:
    """The table of a UTF-8 TOML file; any failure is a ValueError naming the path."""
    where = f"scenario file {str(path)!r}"
    try:
        if path.is_dir():
            raise ValueError(f"{where} is a directory; expected a TOML file")
        if not path.exists():
            raise ValueError(f"{where} does not exist")
        data = path.read_bytes()
    except (OSError, ValueError) as exc:
        if isinstance(exc, ValueError) and str(exc).startswith(where):
            raise
        raise ValueError(f"{where} cannot be read: {exc}") from None
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ValueError(f"{where} is UTF-16 text; TOML files must be UTF-8")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{where} is not UTF-8 text (byte {data[exc.start]:#04x} at offset {exc.start}); "
            "TOML files must be UTF-8"
        ) from None
    if "\x00" in text:
        raise ValueError(
            f"{where} holds NUL bytes at offset {data.index(0)} (UTF-16 text or a binary "
            "file?); TOML files must be UTF-8 text"
        )
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{where} is not valid TOML: {exc}") from None


def load_scenario(
    name_or_path: str | Path | Scenario | Mapping[str, Any], **overrides: Any
) -> Scenario:
    """Load a scenario by preset name, shipped file name, path to a TOML file, or mapping.

    Keyword overrides are merged into the spec (see :meth:`Scenario.replace`).
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path.replace(**overrides) if overrides else name_or_path
    if isinstance(name_or_path, Mapping):
        return Scenario.from_dict(_merge(name_or_path, overrides))
    if not isinstance(name_or_path, str | Path):
        raise TypeError(
            f"scenario={name_or_path!r}: expected a name, a path, a mapping or a Scenario"
        )
    key = str(name_or_path)
    if key in PRESETS:
        return Scenario.from_dict(_merge(PRESETS[key], overrides))
    path = Path(key)
    if not path.suffix:
        for d in _scenario_dirs():
            if _is_file(d / f"{key}.toml"):
                path = d / f"{key}.toml"
                break
        else:
            # An existing file without a suffix is read below, like any other path.
            if _is_dir(path):
                raise ValueError(
                    f"scenario={key!r} is a directory; expected a TOML file or one of "
                    f"{list_scenarios()}"
                )
            if not _is_file(path):
                raise ValueError(
                    f"scenario={key!r} is not one of {list_scenarios()} nor a file path"
                )
    spec = _read_toml(path)
    spec.setdefault("name", path.stem)
    try:
        return Scenario.from_dict(_merge(spec, overrides))
    except ValueError as exc:
        raise ValueError(f"scenario file {str(path)!r}: {exc}") from None
