"""MkDocs hook: pages print facts from the live package, so they cannot drift.

``<!-- live:env-spaces -->`` in a page becomes the spaces and observation layout
of freshly built envs; ``<!-- live:scenarios -->`` the table of shipped scenarios;
``<!-- live:scenario-schema -->`` the scenario file schema: every key of every
section with its default read from the code (the scenario dataclasses, the gain
presets, the builders' signatures). Units and meanings are written here; a key
the code has and this file does not describe (or the reverse) stops the build.

The file also holds :class:`SphinxRoles`, a griffe extension that mkdocs.yml
loads for mkdocstrings: the docstrings use Sphinx roles (``:func:`name```),
which the google docstring style does not render; the extension turns each
into plain code (``name``) before the API page is drawn.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import re
from pathlib import Path
from typing import Any

from mkdocs.plugins import event_priority

# ----------------------------------------------------------------- table cells


def _cell(value: Any) -> str:
    """Text for one markdown table cell: a literal ``|`` is escaped, newlines folded."""
    return " ".join(str(value).split("\n")).replace("|", "\\|")


def _row(*cells: Any) -> str:
    return "| " + " | ".join(_cell(c) for c in cells) + " |"


def _head(*cols: str) -> list[str]:
    return [_row(*cols), "|" + "|".join("---" for _ in cols) + "|"]


def _toml(v: Any) -> str:
    """A default value as it would be written in a scenario file."""
    if v is None:
        return "unset"
    if isinstance(v, bool):
        return "`true`" if v else "`false`"
    if isinstance(v, str):
        return f'`"{v}"`'
    if isinstance(v, int | float):
        return f"`{v!r}`"
    if isinstance(v, tuple | list):
        return "`[" + ", ".join(_toml(x).strip("`") for x in v) + "]`"
    return f"`{v}`"


# ----------------------------------------------------------- live page blocks


def _env_spaces() -> str:
    from quadformation import formation_v0

    lines = [
        "| scenario | action_mode | agents | observation space | action space | state space |",
        "|---|---|---|---|---|---|",
    ]
    for scenario in ("paper", "hexagon_ring", "random_50"):
        for mode in ("acceleration", "thrust_torque"):
            env = formation_v0.parallel_env(scenario=scenario, action_mode=mode)
            a = env.possible_agents[0]
            lines.append(
                f"| {scenario} | {mode} | {len(env.possible_agents)} | "
                f"`{env.observation_space(a)}` | `{env.action_space(a)}` | `{env.state_space}` |"
            )
    env = formation_v0.parallel_env(scenario="paper")
    title = "Observation layout of `paper` (acceleration mode), from `env.obs_layout.parts()`:"
    lines += ["", title, "", "| part | slice |", "|---|---|"]
    for name, sl in env.obs_layout.parts().items():
        lines.append(f"| `{name}` | `[{sl.start}:{sl.stop}]` |")
    return "\n".join(lines)


def _scenarios() -> str:
    from quadformation import list_scenarios, load_scenario

    lines = _head("name", "agents", "topology", "formation", "description")
    for name in list_scenarios():
        sc = load_scenario(name)
        lines.append(
            _row(f"`{name}`", sc.n_agents, sc.topology.name, sc.formation_name, sc.description)
        )
    return "\n".join(lines)


# ------------------------------------------------------------ scenario schema
# Units and meanings of every key. Defaults are not written here: they are read
# from the code when the page is built.

_TOP = {
    "n_agents": ("", "**required**: number of quadrotors, a whole number >= 1"),
    "name": ("", "label in reports; a file's default is its stem, a mapping's `\"custom\"`"),
    "description": ("", "one line shown by `quadformation scenarios` and the table below"),
    "expert_solves": (
        "",
        "the default expert is expected to bring the team within 5 cm (the tests hold "
        "shipped files to it)",
    ),
}

_DATACLASS_KEYS: dict[str, dict[str, tuple[str, str]]] = {
    "time": {
        "physics_step": ("s", "physics integration step h, > 0"),
        "control_period": (
            "s",
            "env step and position-loop period Tc, a whole multiple (>= 1) of physics_step",
        ),
        "duration": (
            "s",
            "episode length; an episode is round(duration / control_period) >= 1 steps",
        ),
        "integrator": ("", "physics integrator: {integrators}"),
    },
    "vehicle": {
        "mass": ("kg", "nominal mass m° (what the controllers know), > 0"),
        "inertia": ("kg·m²", "nominal inertia J° per axis, a number or `[x, y, z]`, > 0"),
        "inertia_error": (
            "kg·m²",
            "absolute error ΔJ: true J = J° + ΔJ, which must stay > 0 on every axis",
        ),
        "mass_error": ("relative", "true m = m°·(1 + mass_error), > −1"),
        "arm_length": ("m", "arm length l, > 0 (not given by the paper)"),
        "moment_factor": ("m", "yaw moment factor c, > 0 (not given by the paper)"),
        "gravity": ("m/s²", "g, >= 0"),
        "randomize_mass": (
            "relative",
            "`[low, high]`: the true mass is scaled by 1 + U(low, high), drawn per env and "
            "agent at reset; low > −1",
        ),
        "randomize_inertia": ("relative", "`[low, high]`, as randomize_mass, for J"),
        "randomize_arm_length": ("relative", "`[low, high]`, as randomize_mass, for l"),
        "randomize_moment_factor": ("relative", "`[low, high]`, as randomize_mass, for c"),
    },
    "actuator": {
        "thrust_min": ("N", "lowest thrust, >= 0 and below thrust_max_ratio·m°·g"),
        "thrust_max_ratio": ("", "highest thrust T_max = thrust_max_ratio·m°·g, > 0"),
        "torque_max": (
            "N",
            "bound on each τ of (32) (rotor-force differences), a number or `[x, y, z]`, > 0",
        ),
        "enforce": (
            "",
            "clip the plant's thrust and τ at these limits (`infos['saturated']` reports "
            "it); `false` leaves the plant unlimited, as in the paper. The limits scale "
            "the thrust_torque action box either way",
        ),
    },
    "initial": {
        "positions": ("m", "fixed start positions, n_agents rows of `[x, y, z]`"),
        "region": (
            "m",
            "`[[low x, y, z], [high x, y, z]]`: start positions drawn uniformly per reset",
        ),
        "attitudes": ("rad", "start Euler angles (φ, θ, ψ), n_agents rows; unset: level"),
    },
    "sensor_noise": {
        "position": ("m", "std of white Gaussian noise on relative position errors, >= 0"),
        "velocity": ("m/s", "std on velocities and velocity errors, >= 0"),
        "attitude": ("rad", "std on Euler angles, >= 0"),
        "rate": ("rad/s", "std on Euler rates, >= 0"),
    },
    "termination": {
        "tilt_limit_deg": ("deg", "crash when an agent tilts beyond this, > 0"),
        "bound_radius": ("m", "crash when an agent is farther than this from the reference, > 0"),
        "ground_height": ("m", "crash when an agent's z falls below this; unset: no ground"),
        "collision_radius": (
            "m",
            "crash when two agents come closer than this, > 0; unset: no collisions",
        ),
    },
    "comms": {
        "packet_loss": (
            "",
            "probability, in [0, 1], that a neighbour link j → i delivers nothing in a "
            "control period; the receiver keeps its last message and its age",
        ),
        "delay": (
            "s",
            "delay of every neighbour link: a number, or `[low, high]` to draw each link's "
            "delay at reset from the multiples of control_period in that range; whole "
            "multiples of control_period, at most 1000 periods",
        ),
        "leader_loss": ("", "packet_loss for the leader links (agents with b_i > 0)"),
        "leader_delay": ("s", "delay for the leader links, as `delay`"),
        "switching": ("", "a `[comms.switching]` table (below); unset: `[topology]` throughout"),
    },
}

_FAILURE_KEYS = {
    "agent": "required: the failing agent's index, 0 .. n_agents − 1 (one entry per agent)",
    "time": "required: when it fails (s, within the episode)",
    "kind": (
        "required: {kinds}; `motor_out` caps its thrust at `fraction` of T_max and keeps it "
        "in the team, `drop_out` takes it out of the team (frozen, no longer heard, out of "
        "the errors and rewards). A failed drone that would crash leaves the team instead "
        "of ending the episode"
    ),
    "fraction": "motor_out only: the thrust cap as a fraction of T_max, in [0, 1] (default 0.5)",
}

_SWITCHING_KEYS = {
    "graphs": (
        "required: a list of `[topology]` tables (the same kinds and keys); the scenario's "
        "`[topology]` is graph 0, these are graphs 1, 2, ..."
    ),
    "schedule": (
        "a list of `[time s, graph]` pairs, the first at time 0, times increasing: each "
        "graph is in force from its time on"
    ),
    "transition": (
        "a row-stochastic matrix over the graphs (rows sum to 1): each control period, an "
        "env in graph g moves to graph h with probability `transition[g][h]`; graph 0 at reset"
    ),
}

_GAIN_KEYS = {
    "k_p": ("1/s² at α1 = 1", "position-loop gain of (23), > 0"),
    "k_d": ("1/s at α1 = 1", "position-loop gain of (23), > 0"),
    "alpha1": ("", "exponent α1 of (23) in (0, 1] (1: the linear PD limit); α2 = 2α1/(1 + α1)"),
    "lambda1": ("", "position observer (20) gain λ1, > 0"),
    "lambda2": ("m/s³", "position observer (20) gain λ2, > 0; δ̂ moves ±λ2·Tc per period"),
    "a_p": ("", "attitude-law gain of (32), > 0"),
    "a_d": ("", "attitude-law gain of (32), > 0"),
    "beta1": ("", "exponent β1 of (32) in (0, 1]; β2 = 2β1/(1 + β1)"),
    "rho1": ("", "attitude observer (30) gain ρ1, > 0"),
    "rho2": ("rad/s³", "attitude observer (30) gain ρ2, > 0"),
    "derivative": ("", "source of φ̇_d, φ̈_d (θ, ψ alike) in (32): {derivatives}"),
    "levant_lipschitz": ("rad/s³", "L of the Levant differentiator, > 0"),
    "linear_bandwidth": ("rad/s", "ω of the linear tracking differentiator, > 0"),
    "psi_d": ("rad", "desired yaw ψ_d, any finite number"),
    "tilt_limit_deg": ("deg", "cone limit on the thrust vector of (26) in [0, 90); 0: none"),
    "pitch_formula": (
        "",
        "θ_d of (26): `atan2` (keeps the quadrant) or `arctan`, the paper's printed "
        "arctan(·/(u_r + g)), which differs only without a cone and when u_r + g < 0",
    ),
    "position_observer": ("", "compensate δ̂ in (23); `false`: the no-observer ablation"),
    "consensus_weights": (
        "",
        "weights of (23)'s neighbour and leader terms: `graph` (a_ij, b_i as given, the "
        "paper) or `normalised` (divided by d_i + b_i, the `default` preset's)",
    ),
    "attitude_observer": ("", "compensate d̂' in (32); `false`: the no-observer ablation"),
    "position_observer_layer": (
        "m/s",
        "boundary layer of (20)'s sign, ≥ 0: 0 (every preset) is the printed sign(v − v̂); "
        "> 0 uses sat((v − v̂)/layer), so δ̂ is not held on the ±λ2·Tc lattice",
    ),
}

# Units of builder and trajectory arguments ([topology], [formation], [reference]).
_ARG_UNITS = {
    "directed": "bool",
    "leader": "agent index or list of indices (each gets b_i = 1)",
    "weight": "edge weight a_ij > 0",
    "hub": "agent index",
    "edge_probability": "in [0, 1]",
    "seed": "int",
    "edges": "list of `[src, dst]` (dst hears src)",
    "weights": "list, one per edge",
    "radius": "m",
    "phase_deg": "deg",
    "spacing": "m",
    "axis": "3-vector",
    "columns": "int",
    "angle_deg": "deg",
    "tilt_deg": "deg",
    "omega": "rad/s",
    "climb_rate": "m/s",
    "center": "m",
    "point": "m",
    "amplitude": "m",
    "start": "m",
    "velocity": "m/s",
}

_TOPOLOGY_NOTES = {
    "paper": "the paper's Section 4 graph: path 0 - 1 - 2, b = (1, 0, 0); n_agents = 3",
    "chain": "path 0 - 1 - … - (n−1); directed: i hears i − 1",
    "ring": "cycle, n >= 3; directed: i hears (i − 1) mod n",
    "star": "star around `hub`; directed: leaves hear the hub only; unset leader: the hub",
    "complete": "every pair linked (undirected)",
    "random": "random spanning tree from a leader-linked agent plus each other edge with "
    "probability edge_probability; same seed, same graph",
    "edges": "an explicit edge list",
    "adjacency": "dense `adjacency` (n × n, `adjacency[i][j] > 0`: i hears j) and "
    "`leader_weights` (n), both required; directed when not symmetric",
}

_FORMATION_NOTES = {
    "paper": "the paper's triangle (36), circumradius 1 m; n_agents = 3",
    "polygon": "regular n-gon in the x-y plane, agent k at phase_deg + 360·k/n; n >= 2",
    "line": "evenly spaced along `axis`, centred",
    "grid": "near-square grid in the x-y plane, row by row (columns unset: ceil(√n))",
    "wedge": "V with agent 0 at the apex, arms trailing in −x; angle_deg in (0, 180]",
    "tilted_circle": "polygon rotated tilt_deg about x; n >= 2",
}

_REFERENCE_NOTES = {
    "helix": "the paper's (37): (r·sin ωt, r·cos ωt, climb_rate·t) + center",
    "hover": "fixed point",
    "circle": "horizontal circle (r·cos ωt, r·sin ωt, 0) + center",
    "figure_eight": "(A·sin ωt, (A/2)·sin 2ωt, 0) + center",
    "line": "start + velocity·t",
}

# Disturbance component types: the keys each takes ("name*" required) and meaning.
_DISTURBANCE_TYPES = {
    "paper": ("", "Table 1 of the paper for that channel: {paper}"),
    "none": ("", "nothing (same as leaving the list empty)"),
    "constant": ("value*", "constant value, a number or `[x, y, z]`"),
    "wind": ("value*", "the same as constant (a steady wind as an acceleration)"),
    "sinusoid": (
        "amplitude*, frequency*, phase, random_phase",
        "amplitude·sin(frequency·t + phase) per axis; frequency in rad/s, phase in rad "
        "(default 0); random_phase = true draws each phase in [0, 2π) per env and agent "
        "at reset",
    ),
    "step": ("time*, value*", "value switched on at time (s, >= 0)"),
    "gust": (
        "sigma*, tau*",
        "Ornstein-Uhlenbeck gusts: stationary std sigma (>= 0) per axis, correlation "
        "time tau (s, > 0)",
    ),
}


def _check_documented(have: set[str], documented: set[str], where: str) -> None:
    if have != documented:
        raise RuntimeError(
            f"docs/hooks.py: the scenario schema of {where} is out of date: keys in the "
            f"code but not described here {sorted(have - documented)}, described here but "
            f"not in the code {sorted(documented - have)}"
        )


def _dataclass_table(cls: type, section: str, fmt: dict[str, str]) -> list[str]:
    docs = _DATACLASS_KEYS[section]
    fields = dataclasses.fields(cls)
    _check_documented({f.name for f in fields}, set(docs), f"[{section}]")
    lines = _head("key", "default", "unit", "meaning")
    for f in fields:
        unit, meaning = docs[f.name]
        lines.append(_row(f"`{f.name}`", _toml(f.default), unit, meaning.format(**fmt)))
    return lines


def _arguments(fn: Any, *, skip: tuple[str, ...] = ("n",)) -> str:
    parts = []
    for p in inspect.signature(fn).parameters.values():
        if p.name in skip:
            continue
        if p.name not in _ARG_UNITS:
            raise RuntimeError(f"docs/hooks.py: no unit for argument {p.name!r} of {fn.__name__}")
        default = "required" if p.default is inspect.Parameter.empty else _toml(p.default)
        parts.append(f"`{p.name}` ({_ARG_UNITS[p.name]}) = {default}")
    return "; ".join(parts) if parts else "none"


def _fields_arguments(cls: type) -> str:
    parts = []
    for f in dataclasses.fields(cls):
        if f.name not in _ARG_UNITS:
            raise RuntimeError(f"docs/hooks.py: no unit for field {f.name!r} of {cls.__name__}")
        missing = f.default is dataclasses.MISSING
        parts.append(
            f"`{f.name}` ({_ARG_UNITS[f.name]}) = {'required' if missing else _toml(f.default)}"
        )
    return "; ".join(parts)


def _scenario_schema() -> str:
    from quadformation import scenario as scn
    from quadformation.control import gains as gmod
    from quadformation.control.laws import DERIVATIVE_SOURCES
    from quadformation.scenario import formations, references, topology
    from quadformation.sim import disturbances
    from quadformation.sim.dynamics import INTEGRATORS

    out: list[str] = []

    _check_documented(
        scn.SECTIONS - set(_DATACLASS_KEYS) - {"topology", "formation", "reference"}
        - {"disturbance", "controller", "failures"},
        set(_TOP),
        "the top level",
    )  # fmt: skip
    out += ["### Top-level keys", ""]
    out += _head("key", "default", "meaning")
    top_defaults = {"n_agents": "—", "name": "file stem", "description": '`""`'}
    top_defaults["expert_solves"] = _toml(
        scn.Scenario.__dataclass_fields__["expert_solves"].default
    )
    for key, (_, meaning) in _TOP.items():
        out.append(_row(f"`{key}`", top_defaults[key], meaning))

    out += ["", "### `[time]`", ""]
    out += _dataclass_table(scn.TimeConfig, "time", {"integrators": _names(INTEGRATORS)})

    builders = topology.BUILDERS
    _check_documented(set(builders) | {"adjacency"}, set(_TOPOLOGY_NOTES), "[topology]")
    out += ["", "### `[topology]`", ""]
    out += [
        '`kind` picks the graph (default `"chain"`, also when the section is left out); '
        "the other keys are that kind's arguments.",
        "",
    ]
    out += _head("kind", "arguments (unit) = default", "graph")
    for kind, note in _TOPOLOGY_NOTES.items():
        args = (
            "`adjacency` = required; `leader_weights` = required"
            if kind == "adjacency"
            else _arguments(builders[kind])
        )
        out.append(_row(f'`"{kind}"`', args, note))

    fbuilders = formations._BUILDERS
    _check_documented(set(fbuilders), set(_FORMATION_NOTES), "[formation]")
    out += ["", "### `[formation]`", ""]
    out += [
        '`kind` picks the shape (default `"polygon"`); or give `offsets`, n_agents rows of '
        "`[x, y, z]` (m), used as given. Built-in shapes are centred on their centroid.",
        "",
    ]
    out += _head("kind", "arguments (unit) = default", "shape")
    for kind, note in _FORMATION_NOTES.items():
        out.append(_row(f'`"{kind}"`', _arguments(fbuilders[kind]), note))

    classes = references._CLASSES
    _check_documented(set(classes), set(_REFERENCE_NOTES), "[reference]")
    out += ["", "### `[reference]`", ""]
    out += [
        '`kind` picks the leader\'s trajectory χ_d(t) (default `"helix"`); the other keys '
        "are its parameters.",
        "",
    ]
    out += _head("kind", "parameters (unit) = default", "trajectory")
    for kind, note in _REFERENCE_NOTES.items():
        out.append(_row(f'`"{kind}"`', _fields_arguments(classes[kind]), note))

    out += ["", "### `[vehicle]`", ""]
    out += _dataclass_table(scn.Vehicle, "vehicle", {})
    out += ["", "### `[actuator]`", ""]
    out += _dataclass_table(scn.Actuator, "actuator", {})
    out += ["", "### `[initial]`", ""]
    out += ["Required: exactly one of `positions` and `region`.", ""]
    out += _dataclass_table(scn.Initial, "initial", {})

    types = disturbances.TYPES
    _check_documented(set(types), set(_DISTURBANCE_TYPES), "[disturbance] types")
    for kind, (keys, _) in _DISTURBANCE_TYPES.items():
        named = {k.strip().rstrip("*") for k in keys.split(",") if k.strip()}
        _check_documented(set(types[kind].keys), named, f"disturbance type {kind!r}")
    paper = (
        f"position amplitude {_toml(disturbances.PAPER_POSITION.amplitude)} m/s², "
        f"frequency {_toml(disturbances.PAPER_POSITION.frequency)} rad/s; attitude amplitude "
        f"{_toml(disturbances.PAPER_ATTITUDE.amplitude)}, frequency "
        f"{_toml(disturbances.PAPER_ATTITUDE.frequency)} rad/s"
    )
    out += ["", "### `[disturbance]`", ""]
    out += _head("key", "default", "meaning")
    out.append(
        _row(
            "`attitude_unit`",
            _toml(disturbances.ATTITUDE_UNITS[0]),
            "unit of the attitude channel: "
            + _names(disturbances.ATTITUDE_UNITS)
            + " (rad/s², or N·m divided by the true inertia)",
        )
    )
    out.append(
        _row(
            "`position`",
            "`[]` (none)",
            "list of components summed into δ, in m/s² (the position channel)",
        )
    )
    out.append(
        _row(
            "`attitude`",
            "`[]` (none)",
            "list of components summed into d, in the unit of attitude_unit",
        )
    )
    out += ["", "Each component is a table with a `type` (`*`: required key):", ""]
    out += _head("type", "keys", "meaning")
    for kind, (keys, meaning) in _DISTURBANCE_TYPES.items():
        out.append(_row(f'`"{kind}"`', keys or "none", meaning.format(paper=paper)))
    out += ["", "3-vectors (value, amplitude, frequency, phase, sigma) take a number for all axes."]

    fields = dataclasses.fields(gmod.Gains)
    _check_documented({f.name for f in fields}, set(_GAIN_KEYS), "[controller]")
    out += ["", "### `[controller]`", ""]
    presets = sorted(gmod.PRESETS)
    out += [
        f"`gains` names the preset the other keys override: {_names(presets)} "
        '(default `"default"`). Every other key is a field of `Gains`:',
        "",
    ]
    out += _head("key", *(f"`{p}` preset" for p in presets), "unit", "meaning")
    fmt = {"derivatives": _names(DERIVATIVE_SOURCES)}
    for f in fields:
        unit, meaning = _GAIN_KEYS[f.name]
        vals = [_toml(getattr(gmod.PRESETS[p], f.name)) for p in presets]
        out.append(_row(f"`{f.name}`", *vals, unit, meaning.format(**fmt)))

    out += ["", "### `[sensor_noise]`", ""]
    out += _dataclass_table(scn.SensorNoise, "sensor_noise", {})
    out += ["", "### `[termination]`", ""]
    out += _dataclass_table(scn.Termination, "termination", {})
    out += ["", "### `[comms]`", ""]
    out += [
        "Communication faults, all off by default (see the faults page). With any of them "
        "on, observations carry the age of each neighbour's and of the leader's data.",
        "",
    ]
    out += _dataclass_table(scn.Comms, "comms", {})
    _check_documented(set(scn.SWITCHING_KEYS), set(_SWITCHING_KEYS), "[comms.switching]")
    out += ["", "#### `[comms.switching]`", "", "Exactly one of `schedule` and `transition`.", ""]
    out += _head("key", "meaning")
    for key, meaning in _SWITCHING_KEYS.items():
        out.append(_row(f"`{key}`", meaning))
    _check_documented(set(scn.FAILURE_KEYS), set(_FAILURE_KEYS), "[[failures]]")
    out += ["", "### `[[failures]]`", ""]
    out += [
        "A list of tables (none by default), one per failing agent "
        "(see the [faults page](faults.md)).",
        "",
    ]
    out += _head("key", "meaning")
    for key, meaning in _FAILURE_KEYS.items():
        out.append(_row(f"`{key}`", meaning.format(kinds=_names(scn.FAILURE_KINDS))))
    return "\n".join(out)


def _names(values: Any) -> str:
    return ", ".join(f'`"{v}"`' for v in values)


def faults_table(path: Path | None = None) -> str:
    """The committed fault sweep (``quadformation faults``) as one table."""
    rows = json.loads((path or BENCH_RESULTS / "faults.json").read_text(encoding="utf-8"))
    by = {(r["fault"], r["value"], r["policy"]): r for r in rows}
    points = list(dict.fromkeys((r["fault"], r["value"]) for r in rows))

    def cell(r: dict[str, Any] | None, key: str) -> str:
        if r is None or r[key]["mean"] is None:
            return "—"
        return f"{r[key]['mean']:.3g}"

    out = _head(
        "fault",
        "value",
        "expert final E_f (m)",
        "expert final E_c (m)",
        "expert T* (s)",
        "linear consensus final E_f (m)",
        "linear consensus final E_c (m)",
    )
    for fault, value in points:
        e, lc = by.get((fault, value, "expert")), by.get((fault, value, "linear-consensus"))
        conv = "—"
        if e is not None and e["convergence_time"]["mean"] is not None:
            conv = f"{e['convergence_time']['mean']:.3g}"
        out.append(
            _row(
                fault.replace("_", " "),
                f"{value:g}",
                cell(e, "formation_error_rms_final"),
                cell(e, "centroid_error_rms_final"),
                conv,
                cell(lc, "formation_error_rms_final"),
                cell(lc, "centroid_error_rms_final"),
            )
        )
    return "\n".join(out)


def family_tables(path: Path | None = None) -> str:
    """The committed family run (``quadformation family``): solved by graph and size,
    and the five worst members."""
    report = json.loads((path or BENCH_RESULTS / "family.json").read_text(encoding="utf-8"))
    members = report["members"]

    def share(sel: list[dict[str, Any]]) -> str:
        return f"{sum(m['solved'] for m in sel)} / {len(sel)}" if sel else "—"

    out = [
        f"**Solved: {report['solved_fraction']:.0%} of {report['draws']} draws** "
        f"(seeds {report['seed']} to {report['seed'] + report['draws'] - 1}).",
        "",
    ]
    out += _head("graph", "n = 4–6", "n = 7–9", "n = 10–12", "all")
    for graph in ("chain", "ring", "random"):
        g = [m for m in members if m["graph"] == graph]
        cells = [
            share([m for m in g if lo <= m["n_agents"] <= hi])
            for lo, hi in ((4, 6), (7, 9), (10, 12))
        ]
        out.append(_row(graph, *cells, share(g)))
    crashed = sum(1 for m in members if m["crash_reason"])
    out += [
        "",
        f"Crashed: {crashed} of {report['draws']}. The five worst (largest final error):",
        "",
    ]
    out += _head("seed", "n", "graph", "leaders", "wind (m/s²)", "final E_f (m)", "final E_c (m)")

    def worst(m: dict[str, Any]) -> float:
        return max(
            m["formation_error_rms_final"] or math.inf, m["centroid_error_rms_final"] or math.inf
        )

    for m in sorted(members, key=worst, reverse=True)[:5]:
        wind = "[" + ", ".join(f"{w:.2f}" for w in m["wind"]) + "]"
        out.append(
            _row(
                m["seed"], m["n_agents"], m["graph"], m["leaders"], wind,
                f"{m['formation_error_rms_final']:.3g}", f"{m['centroid_error_rms_final']:.3g}",
            )
        )  # fmt: skip
    return "\n".join(out)


def family_selection_table(path: Path | None = None) -> str:
    """The committed selection sweep of the default's position-gain multiple, on the
    family's validation draws (``docs/results/family_selection.json``)."""
    report = json.loads(
        (path or BENCH_RESULTS / "family_selection.json").read_text(encoding="utf-8")
    )
    seeds = f"seeds {report['seed']} to {report['seed'] + report['draws'] - 1}"
    out = [f"Validation draws ({seeds}), normalised weights, `{report['base']}`'s attitude loop:"]
    out += ["", *_head("multiple c", "k_p", "k_d", "solved")]
    for r in report["rows"]:
        out.append(
            _row(
                f"{r['multiple']:g}",
                f"{r['k_p']:g}",
                f"{r['k_d']:g}",
                f"{r['solved_fraction']:.0%}",
            )
        )
    return "\n".join(out)


# The reproduction's tables, each from its committed JSON (quadformation reproduce
# writes <name>.json; docs/results/ holds them as reproduction_<name>.json).
_REPRODUCTION_TABLES = {  # <name>: the reproduce formatter that prints it
    "metrics": "format_table",
    "gain_sweep": "format_gain_sweep",
    "observer_sweep": "format_observer_sweep",
    "torque_reading": "format_torque_reading",
    "observer_conditions": "format_observer_conditions",
    "observer_accuracy": "format_observer_accuracy",
}


def reproduction_table(name: str) -> str:
    """A table of ``quadformation reproduce`` as it prints it, from the committed run."""
    from quadformation.studies import reproduce

    formatter = getattr(reproduce, _REPRODUCTION_TABLES[name])
    data = json.loads((BENCH_RESULTS / f"reproduction_{name}.json").read_text(encoding="utf-8"))
    return formatter(data["rows"], data["meta"])


def benchmark_table() -> str:
    """The committed policy benchmark as ``quadformation benchmark`` prints it."""
    from quadformation.studies.benchmark_report import markdown_table

    rows = json.loads((BENCH_RESULTS / "policy_benchmark.json").read_text(encoding="utf-8"))
    return markdown_table(rows)


def benchmark_results_table(name: str, seeds: bool = False) -> str:
    """A committed run of ``quadformation benchmark`` (``docs/results/<name>.json``) as
    it prints it, or with ``seeds`` its learned rows across their training seeds."""
    from quadformation.policies.sb3 import SEED_GROUPS
    from quadformation.studies.benchmark_report import markdown_table, seed_table

    rows = json.loads((BENCH_RESULTS / f"{name}.json").read_text(encoding="utf-8"))
    return seed_table(rows, SEED_GROUPS) if seeds else markdown_table(rows)


def checkpoint_table(name: str) -> str:
    """A committed validation run of training checkpoints (``docs/results/<name>.json``)
    under the rule of ``baselines/choose_checkpoint.py``, one row per checkpoint: its
    ratios to the expert on each scenario, its score, whether it is eligible, and
    each run's choice."""
    import importlib.util

    script = Path(__file__).resolve().parents[1] / "baselines" / "choose_checkpoint.py"
    spec = importlib.util.spec_from_file_location("choose_checkpoint", script)
    assert spec is not None and spec.loader is not None
    rule = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rule)
    rows = json.loads((BENCH_RESULTS / f"{name}.json").read_text(encoding="utf-8"))
    result = rule.assess(rows)
    head = ["run", "learner steps"]
    for s in result["scenarios"]:
        head += [f"{s}: E_f", "E_c", "final"]
    lines = ["| " + " | ".join([*head, "score", "eligible"]) + " |"]
    lines.append("|---" * (len(head) + 2) + "|")
    for run, r in result["runs"].items():
        for c in r["checkpoints"]:
            cells = [run, "final" if c["step"] is None else f"{c['step']:,}"]
            for sc in c["scenarios"]:
                fails = "" if sc["flies"] else " (crash/diverged)"
                cells += [f"{sc['e_f']:.3f}", f"{sc['e_c']:.3f}", f"{sc['final']:.2f}{fails}"]
            chosen = " (**chosen**)" if c["policy"] == r["choice"] else ""
            cells += [f"{c['score']:.3f}", ("yes" if c["eligible"] else "no") + chosen]
            lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        "Ratios to the expert on the same scenario (E_f, E_c: RMS errors; final: the"
        " final-10 s formation error). "
        + ("Every run has a choice." if result["every_run_has_a_choice"] else
           "Not every run has a choice: "
           + ", ".join(k for k, r in result["runs"].items() if not r["choice"])
           + " has none.")
    )  # fmt: skip
    return "\n".join(lines)


# The committed speed runs, one per compile target (benchmarks/run.py --out ...).
BENCH_RESULTS = Path(__file__).resolve().parent / "results"


def _cold_start_cell(cold: dict[str, Any] | None) -> str:
    """Row 7 of one run: its time, marked over 15 s; where the run timed several fresh
    processes (the fastest is the row's), each of them."""
    if cold is None:
        return "n/a"
    cell = f"{cold['first_step_s']:.1f}" + ("" if cold["first_step_s"] <= 15 else " (**> 15 s**)")
    runs = cold.get("runs", [])
    if len(runs) > 1:
        cell += " (fastest of " + ", ".join(f"{run['first_step_s']:.1f}" for run in runs) + ")"
    return cell


def bench_targets_table(paths: list[Path] | None = None) -> str:
    """Goal 2 and the target rows of each committed run of ``benchmarks/run.py``,
    one column per run, read from its JSON."""
    paths = sorted(BENCH_RESULTS.glob("bench_*.json")) if paths is None else paths
    runs = [json.loads(p.read_text(encoding="utf-8")) for p in paths]
    if not runs:
        raise FileNotFoundError(f"no bench_*.json in {BENCH_RESULTS}")

    def col(r: dict[str, Any]) -> str:
        t = r["machine"]["target"]
        cpu = str(r["machine"]["cpu"]).replace("(R)", "").replace(" Processor", "")
        return f"{cpu}, {t['name']}: numba {t['numba_cpu']}, {t['vector_bits']}-bit"

    def ratio(r: dict[str, Any], key: str) -> str:
        value = r["batched"].get(f"ratio_{key}")
        return "n/a" if value is None else f"{value:.2f}×{'' if value >= 2 else ' (**< 2×**)'}"

    def load(r: dict[str, Any]) -> str:
        start, end = r["machine"]["load_average_at_start"], r["machine"]["load_average_at_end"]
        return f"{start[0]:.2f} / {end[0]:.2f}"

    physics = [max(r["physics"], key=int) for r in runs]
    rows = {
        "run (UTC), `--out` file": [
            f"{r['machine']['date']}, `{p.name}`" for r, p in zip(runs, paths, strict=True)
        ],
        "torch's CPU kernels (VMAS)": [
            str(r["machine"]["target"]["torch_cpu_capability"]) for r in runs
        ],
        "2a FormationCore.step ÷ VMAS drone": [ratio(r, "core") for r in runs],
        "2b SB3 VecEnv ÷ VMAS drone": [ratio(r, "sb3") for r in runs],
        "2c Gymnasium VectorEnv ÷ VMAS drone": [ratio(r, "gym") for r in runs],
        "VMAS drone agent-steps/s (B = 4096 × 3)": [
            f"{r['batched'].get('vmas_agent_steps_per_s', float('nan')):,.0f}" for r in runs
        ],
        "6 world.step agent-substeps/s, largest batch": [
            f"{r['physics'][b]['agent_substeps_per_s']:,.0f} (B = {int(b):,})"
            for r, b in zip(runs, physics, strict=True)
        ],
        "6 float64 peak of the target, Gflop/s": [
            f"{r['peak']['flops_per_s'] / 1e9:.0f}" for r in runs
        ],
        "6 kernel's cost per agent-substep, in flops of that peak": [
            f"{r['peak']['flops_per_s'] / r['physics'][b]['agent_substeps_per_s']:,.0f}"
            for r, b in zip(runs, physics, strict=True)
        ],
        "7 cold start: first ParallelEnv step, empty cache, s (goal ≤ 15)": [
            _cold_start_cell(r["cold_start"]) for r in runs
        ],
        "load average, 1 min, at start / end": [load(r) for r in runs],
    }
    lines = ["| | " + " | ".join(col(r) for r in runs) + " |"]
    lines.append("|---" * (len(runs) + 1) + "|")
    lines += [f"| {name} | " + " | ".join(cells) + " |" for name, cells in rows.items()]
    return "\n".join(lines)


_LIVE = {
    "<!-- live:env-spaces -->": _env_spaces,
    "<!-- live:scenarios -->": _scenarios,
    "<!-- live:scenario-schema -->": _scenario_schema,
    "<!-- live:bench-targets -->": bench_targets_table,
    "<!-- live:faults -->": lambda: faults_table(),
    "<!-- live:family -->": lambda: family_tables(),
    "<!-- live:family-weight-0.5 -->": lambda: family_tables(
        BENCH_RESULTS / "family_graph_weight_0.5.json"
    ),
    "<!-- live:family-fast-attitude -->": lambda: family_tables(
        BENCH_RESULTS / "family_fast_attitude.json"
    ),
    "<!-- live:family-selection -->": lambda: family_selection_table(),
    "<!-- live:benchmark -->": benchmark_table,
    "<!-- live:benchmark-seeds -->": lambda: benchmark_results_table("policy_benchmark", True),
    "<!-- live:heldout -->": lambda: benchmark_results_table("heldout"),
    "<!-- live:heldout-seeds -->": lambda: benchmark_results_table("heldout", True),
    "<!-- live:heldout-star5 -->": lambda: benchmark_results_table("heldout_star5"),
    "<!-- live:heldout-star5-seeds -->": lambda: benchmark_results_table("heldout_star5", True),
    "<!-- live:residual-selection -->": lambda: benchmark_results_table("residual_selection"),
    "<!-- live:residual-pooled-validation -->": lambda: benchmark_results_table(
        "residual_pooled_validation"
    ),
    "<!-- live:residual-centroid-weight-validation -->": lambda: benchmark_results_table(
        "residual_centroid_weight_validation"
    ),
    "<!-- live:residual-hop-validation -->": lambda: benchmark_results_table(
        "residual_hop_validation"
    ),
    "<!-- live:residual-hop-cw2-validation -->": lambda: benchmark_results_table(
        "residual_hop_cw2_validation"
    ),
    "<!-- live:residual-hop-normalised-validation -->": lambda: benchmark_results_table(
        "residual_hop_normalised_validation"
    ),
    "<!-- live:residual-followers-validation -->": lambda: benchmark_results_table(
        "residual_followers_validation"
    ),
    "<!-- live:residual-edge-validation -->": lambda: benchmark_results_table(
        "residual_edge_validation"
    ),
    "<!-- live:residual-edge-leader-validation -->": lambda: benchmark_results_table(
        "residual_edge_leader_validation"
    ),
    "<!-- live:residual-edge-leader-cw2-validation -->": lambda: benchmark_results_table(
        "residual_edge_leader_cw2_validation"
    ),
    "<!-- live:residual-hop-cw4-validation -->": lambda: benchmark_results_table(
        "residual_hop_cw4_validation"
    ),
    "<!-- live:residual-hop-logstd2-validation -->": lambda: benchmark_results_table(
        "residual_hop_logstd2_validation"
    ),
    "<!-- live:residual-local-validation -->": lambda: benchmark_results_table(
        "residual_local_validation"
    ),
    "<!-- live:residual-layer-validation -->": lambda: benchmark_results_table(
        "residual_layer_validation"
    ),
    "<!-- live:residual-checkpoints-validation -->": lambda: checkpoint_table(
        "residual_checkpoints_validation"
    ),
    "<!-- live:ippo-hop-validation -->": lambda: benchmark_results_table("ippo_hop_validation"),
    "<!-- live:ippo-selection -->": lambda: benchmark_results_table("ippo_selection"),
    "<!-- live:ippo-hold-validation -->": lambda: benchmark_results_table("ippo_hold5_validation"),
    "<!-- live:ippo-integral-validation -->": lambda: benchmark_results_table(
        "ippo_integral_validation"
    ),
    "<!-- live:ippo-leak-validation -->": lambda: benchmark_results_table("ippo_leak_validation"),
    "<!-- live:ippo-observer-validation -->": lambda: benchmark_results_table(
        "ippo_observer_validation"
    ),
    "<!-- live:ippo-pooled-validation -->": lambda: benchmark_results_table(
        "ippo_pooled_validation"
    ),
    **{
        f"<!-- live:reproduction-{name.replace('_', '-')} -->": (
            lambda name=name: reproduction_table(name)
        )
        for name in _REPRODUCTION_TABLES
    },
}


@event_priority(100)  # before mkdocstrings reads its options
def on_config(config: Any, **kwargs: Any) -> Any:
    """Point mkdocs.yml's ``docs/hooks.py:SphinxRoles`` at this file, so the build
    finds the extension from any working directory."""
    plugin = config.plugins.get("mkdocstrings")
    if plugin is None:
        return config
    options = plugin.config.get("handlers", {}).get("python", {}).get("options", {})
    here = Path(__file__).resolve()
    options["extensions"] = [
        f"{here}:SphinxRoles" if isinstance(e, str) and e.endswith("hooks.py:SphinxRoles") else e
        for e in options.get("extensions", [])
    ]
    return config


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    for marker, build in _LIVE.items():
        if marker in markdown:
            markdown = markdown.replace(marker, build())
    return markdown


# ------------------------------------------------- Sphinx roles in docstrings

#: ``:func:`name```, ``:class:`~pkg.mod.Name```, ``:meth:`title <target>```, ...
SPHINX_ROLE = re.compile(r":(?:py:)?(?:func|class|meth|attr|data|mod|obj|exc|const):`([^`]+)`")


def plain_roles(text: str) -> str:
    """Replace each Sphinx role by the code it names: ``:func:`~a.b``` -> ```b```."""

    def code(m: re.Match[str]) -> str:
        target = m.group(1).strip()
        titled = re.fullmatch(r"(.+?)\s*<([^>]+)>", target)
        if titled:
            return f"`{titled.group(1)}`"
        if target.startswith("~"):
            target = target[1:].rsplit(".", 1)[-1]
        return f"`{target}`"

    return SPHINX_ROLE.sub(code, text)


try:
    import griffe
except ImportError:  # pragma: no cover - the docs extra brings griffe
    griffe = None

if griffe is not None:

    class SphinxRoles(griffe.Extension):
        """Griffe extension: Sphinx roles in docstrings become plain code."""

        def on_instance(self, *, obj: Any, **kwargs: Any) -> None:
            doc = getattr(obj, "docstring", None)
            if doc is not None and ":" in doc.value:
                doc.value = plain_roles(doc.value)
