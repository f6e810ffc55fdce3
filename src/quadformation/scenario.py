"""The scenario: one frozen, validated configuration tree.

A scenario is declared once as a nested mapping (a TOML file under ``envs/``,
a named preset, or a dict), validated once by :meth:`Scenario.from_dict`, and
frozen. Unknown keys, wrong types and impossible values raise a ``ValueError``
that names the key. Overrides go through the same path
(:meth:`Scenario.replace`), so a derived scenario is validated like any other.

Sections (all optional except ``n_agents``; defaults are the paper's)::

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
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from . import formations, references, topology
from .control.gains import Gains, get_gains
from .disturbances import ATTITUDE_UNITS, Channel, channel_from_specs
from .dynamics import INTEGRATORS

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]


def _check_keys(d: Mapping[str, Any], allowed: set[str], where: str) -> None:
    if not isinstance(d, Mapping):
        raise ValueError(f"{where}: expected a table, got {d!r}")
    extra = set(d) - allowed
    if extra:
        raise ValueError(f"{where}: unknown key(s) {sorted(extra)}; allowed: {sorted(allowed)}")


def _num(v: Any, where: str, *, low: float | None = None, strict: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{where}={v!r}: expected a finite number")
    if low is not None and (v <= low if strict else v < low):
        raise ValueError(f"{where}={v!r}: must be {'>' if strict else '>='} {low}")
    return float(v)


def _vec(v: Any, where: str, *, positive: bool = False) -> tuple[float, float, float]:
    arr = np.asarray(v, dtype=np.float64) if not isinstance(v, str) else None
    if arr is None or arr.shape not in ((), (3,)) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}={v!r}: expected a finite number or a list of 3 numbers")
    arr = np.broadcast_to(arr, (3,))
    if positive and np.any(arr <= 0):
        raise ValueError(f"{where}={v!r}: every entry must be > 0")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _range(v: Any, where: str) -> tuple[float, float]:
    arr = np.asarray(v, dtype=np.float64) if not isinstance(v, str) else None
    if arr is None or arr.shape != (2,) or not np.all(np.isfinite(arr)) or arr[0] > arr[1]:
        raise ValueError(f"{where}={v!r}: expected [low, high] with low <= high")
    if arr[0] <= -1.0:
        raise ValueError(f"{where}={v!r}: a relative error must stay above -1 (-100 %)")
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
    thrust_max_ratio: float = 4.0  # T_max = ratio · m° g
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


def _bool(v: Any, where: str) -> bool:
    if not isinstance(v, bool):
        raise ValueError(f"{where}={v!r}: expected true or false")
    return v


def _points(v: Any, n: int, where: str) -> tuple[tuple[float, float, float], ...]:
    try:
        arr = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected {n} points [x, y, z], got {v!r}") from None
    if arr.shape != (n, 3) or not np.all(np.isfinite(arr)):
        raise ValueError(
            f"{where}: expected shape ({n}, 3) of finite numbers, got shape {arr.shape}"
        )
    return tuple(tuple(float(x) for x in row) for row in arr)  # type: ignore[return-value]


def _build_topology(d: Mapping[str, Any], n: int) -> topology.Topology:
    where = "topology"
    _check_keys(
        d,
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
        },
        where,
    )
    kind = d.get("kind", "chain")
    args = {k: v for k, v in d.items() if k != "kind"}
    if isinstance(args.get("leader"), list):
        args["leader"] = list(args["leader"])
    builders = {
        "paper": topology.paper,
        "chain": topology.chain,
        "ring": topology.ring,
        "star": topology.star,
        "complete": topology.complete,
        "random": topology.random_connected,
        "edges": topology.from_edges,
        "adjacency": None,
    }
    if kind not in builders:
        raise ValueError(f"topology.kind={kind!r} is not one of {sorted(builders)}")
    try:
        if kind == "paper":
            if args:
                raise ValueError(f"topology: kind 'paper' takes no arguments, got {sorted(args)}")
            topo = topology.paper()
        elif kind == "adjacency":
            _check_keys(args, {"adjacency", "leader_weights"}, where)
            topo = topology.from_adjacency(
                np.asarray(args["adjacency"], dtype=np.float64),
                np.asarray(args["leader_weights"], dtype=np.float64),
            )
        elif kind == "edges":
            topo = topology.from_edges(n, args.pop("edges"), **args)
        else:
            topo = builders[kind](n, **args)
    except TypeError as exc:
        raise ValueError(f"topology (kind {kind!r}): {exc}") from None
    except KeyError as exc:
        raise ValueError(f"topology (kind {kind!r}): missing key {exc.args[0]!r}") from None
    if topo.n_agents != n:
        raise ValueError(f"topology: kind {kind!r} has {topo.n_agents} agents but n_agents = {n}")
    return topo


def _build_formation(d: Mapping[str, Any], n: int) -> tuple[np.ndarray, str]:
    d = dict(d)
    if "offsets" in d:
        _check_keys(d, {"offsets", "kind"}, "formation")
        return formations.from_array(np.asarray(d["offsets"], dtype=np.float64), n), "custom"
    kind = d.pop("kind", "polygon")
    try:
        return formations.make(kind, n, **d), kind
    except (TypeError, ValueError) as exc:
        raise ValueError(f"formation: {exc}") from None


def _build_reference(d: Mapping[str, Any]) -> Any:
    d = dict(d)
    kind = d.pop("kind", "helix")
    try:
        return references.make(kind, **d)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"reference: {exc}") from None


def _build(spec: Mapping[str, Any]) -> Scenario:
    _check_keys(spec, SECTIONS, "scenario")
    spec = copy.deepcopy(dict(spec))
    if "n_agents" not in spec:
        raise ValueError("scenario: 'n_agents' is required (a whole number >= 1)")
    n = spec["n_agents"]
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"scenario.n_agents={n!r}: expected a whole number >= 1")
    name = spec.get("name", "custom")
    desc = spec.get("description", "")
    if not isinstance(name, str) or not isinstance(desc, str):
        raise ValueError("scenario.name and scenario.description must be strings")
    expert_solves = _bool(spec.get("expert_solves", True), "scenario.expert_solves")

    time = _dataclass_section(
        TimeConfig,
        spec.get("time", {}),
        "time",
        {
            "physics_step": lambda v, w: _num(v, w, low=0.0, strict=True),
            "control_period": lambda v, w: _num(v, w, low=0.0, strict=True),
            "duration": lambda v, w: _num(v, w, low=0.0, strict=True),
        },
    )
    if time.integrator not in INTEGRATORS:
        raise ValueError(f"time.integrator={time.integrator!r} is not one of {sorted(INTEGRATORS)}")
    ratio = time.control_period / time.physics_step
    if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise ValueError(
            f"time.control_period={time.control_period} must be a whole multiple (>= 1) "
            f"of time.physics_step={time.physics_step}"
        )
    if time.max_cycles < 1:
        raise ValueError(f"time.duration={time.duration} is shorter than one control period")

    topo = _build_topology(spec.get("topology", {"kind": "chain"}), n)
    offsets, formation_name = _build_formation(spec.get("formation", {"kind": "polygon"}), n)
    reference = _build_reference(spec.get("reference", {"kind": "helix"}))

    rng_keys = (
        "randomize_mass",
        "randomize_inertia",
        "randomize_arm_length",
        "randomize_moment_factor",
    )
    vconv: dict[str, Any] = {
        "mass": lambda v, w: _num(v, w, low=0.0, strict=True),
        "inertia": lambda v, w: _vec(v, w, positive=True),
        "inertia_error": _vec,
        "mass_error": lambda v, w: _num(v, w, low=-1.0, strict=True),
        "arm_length": lambda v, w: _num(v, w, low=0.0, strict=True),
        "moment_factor": lambda v, w: _num(v, w, low=0.0, strict=True),
        "gravity": lambda v, w: _num(v, w, low=0.0),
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
            "thrust_min": lambda v, w: _num(v, w, low=0.0),
            "thrust_max_ratio": lambda v, w: _num(v, w, low=0.0, strict=True),
            "torque_max": lambda v, w: _vec(v, w, positive=True),
            "enforce": _bool,
        },
    )
    if actuator.thrust_min >= actuator.thrust_max_ratio * vehicle.hover_thrust:
        raise ValueError(
            f"actuator.thrust_min={actuator.thrust_min} N must be below thrust_max_ratio·m°g"
        )

    ini = spec.get("initial", {})
    _check_keys(ini, {"positions", "attitudes", "region"}, "initial")
    if "positions" in ini and "region" in ini:
        raise ValueError("initial: give either 'positions' or 'region', not both")
    if "positions" not in ini and "region" not in ini:
        raise ValueError("initial: needs 'positions' (n x 3) or 'region' [[low], [high]]")
    region = None
    if "region" in ini:
        r = _points(ini["region"], 2, "initial.region")
        if any(lo > hi for lo, hi in zip(r[0], r[1], strict=True)):
            raise ValueError(f"initial.region={ini['region']!r}: low must not exceed high")
        region = r
    initial = Initial(
        positions=_points(ini["positions"], n, "initial.positions") if "positions" in ini else None,
        attitudes=_points(ini["attitudes"], n, "initial.attitudes") if "attitudes" in ini else None,
        region=region,
    )

    dist = spec.get("disturbance", {})
    _check_keys(dist, {"attitude_unit", "position", "attitude"}, "disturbance")
    unit = dist.get("attitude_unit", "angular_acceleration")
    if unit not in ATTITUDE_UNITS:
        raise ValueError(f"disturbance.attitude_unit={unit!r} is not one of {ATTITUDE_UNITS}")
    pos_dist = channel_from_specs(
        dist.get("position", []), channel="position", where="disturbance.position"
    )
    att_dist = channel_from_specs(
        dist.get("attitude", []), channel="attitude", where="disturbance.attitude"
    )

    ctrl = dict(spec.get("controller", {}))
    preset = ctrl.pop("gains", "default")
    try:
        gains = get_gains(preset).replace(**ctrl)
    except TypeError as exc:
        raise ValueError(f"controller: {exc}") from None

    noise = _dataclass_section(
        SensorNoise,
        spec.get("sensor_noise", {}),
        "sensor_noise",
        {
            k: (lambda v, w: _num(v, w, low=0.0))
            for k in ("position", "velocity", "attitude", "rate")
        },
    )
    opt_pos = lambda v, w: None if v is None else _num(v, w, low=0.0, strict=True)  # noqa: E731
    term = _dataclass_section(
        Termination,
        spec.get("termination", {}),
        "termination",
        {
            "tilt_limit_deg": lambda v, w: _num(v, w, low=0.0, strict=True),
            "bound_radius": lambda v, w: _num(v, w, low=0.0, strict=True),
            "ground_height": lambda v, w: None if v is None else _num(v, w),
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
        spec=spec,
        expert_solves=expert_solves,
    )


def _scenario_dirs() -> list[Path]:
    here = Path(__file__).resolve().parent
    # Installed wheel: files copied into the package; source checkout: top-level envs/.
    return [p for p in (here / "scenarios", here.parents[1] / "envs") if p.is_dir()]


def list_scenarios() -> list[str]:
    """Names of the presets and of the scenario files shipped in ``envs/``."""
    names = set(PRESETS)
    for d in _scenario_dirs():
        names.update(p.stem for p in d.glob("*.toml"))
    return sorted(names)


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
            if (d / f"{key}.toml").is_file():
                path = d / f"{key}.toml"
                break
        else:
            raise ValueError(f"scenario={key!r} is not one of {list_scenarios()} nor a file path")
    if not path.is_file():
        raise ValueError(f"scenario file {str(path)!r} does not exist")
    try:
        with path.open("rb") as fh:
            spec = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"scenario file {str(path)!r} is not valid TOML: {exc}") from None
    spec.setdefault("name", path.stem)
    try:
        return Scenario.from_dict(_merge(spec, overrides))
    except ValueError as exc:
        raise ValueError(f"scenario file {str(path)!r}: {exc}") from None
