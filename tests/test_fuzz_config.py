"""Fuzzing the configuration (issue 20, part 3): random overrides and random TOML files.

Invariants: loading either raises a ``ValueError``/``TypeError`` whose message names
the offending key (or file), or gives a valid scenario; a valid scenario builds an
env that resets and steps with finite observations (inside the observation box),
rewards and infos.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from quadformation import Scenario, list_scenarios, load_scenario
from quadformation.control.gains import Gains
from quadformation.envs.formation import OBS_BOUND
from quadformation.formation_v0 import parallel_env
from quadformation.scenario import (
    PRESETS,
    TOPOLOGY_KEYS,
    Actuator,
    SensorNoise,
    Termination,
    TimeConfig,
    Vehicle,
)
from quadformation.sim.disturbances import DISTURBANCE_TYPES

SETTINGS = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
STEPS = 3  # env steps per valid scenario
SHIPPED = sorted((Path(__file__).resolve().parents[1] / "envs").glob("*.toml"))


def _names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


KEYS: dict[str, list[str]] = {
    "time": _names(TimeConfig),
    "topology": sorted(TOPOLOGY_KEYS),
    "formation": [
        "kind",
        "offsets",
        "radius",
        "phase_deg",
        "spacing",
        "axis",
        "columns",
        "angle_deg",
        "tilt_deg",
    ],
    "reference": [
        "kind",
        "radius",
        "omega",
        "climb_rate",
        "center",
        "point",
        "amplitude",
        "start",
        "velocity",
    ],
    "vehicle": _names(Vehicle),
    "actuator": _names(Actuator),
    "initial": ["positions", "attitudes", "region"],
    "disturbance": ["attitude_unit", "position", "attitude"],
    "controller": ["gains", *_names(Gains)],
    "sensor_noise": _names(SensorNoise),
    "termination": _names(Termination),
}
TOP = ["n_agents", "name", "description", "expert_solves"]

WORDS = [
    "true",
    "false",
    "True",
    "False",
    "1",
    "nan",
    "",
    "rk4",
    "semi_implicit_euler",
    "paper",
    "default",
    "chain",
    "ring",
    "star",
    "random",
    "helix",
    "circle",
    "line",
    "polygon",
    "grid",
    "torque",
    "levant",
    "hover",
]
NUMPY = [
    np.bool_(True),
    np.bool_(False),
    np.int64(3),
    np.int32(-1),
    np.uint8(2),
    np.float32(0.5),
    np.float64(2.0),
    np.float32(np.nan),
    np.float64(np.inf),
]
SPECIAL = [1e154, -1e154, 1e308, 1e-9, 1e-6, 0.0, -0.0, -1.0, 0.01, 0.5, 1.0, 3.0, 1e4, 1e5 + 1]

scalars = st.one_of(
    st.sampled_from(WORDS),
    st.booleans(),
    st.sampled_from(NUMPY),
    st.sampled_from(SPECIAL),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-10.0, 10.0),
    st.integers(-3, 12),
    st.integers(-(2**70), 2**70),
    st.none(),
)
vec3 = st.lists(st.floats(-10.0, 10.0) | st.sampled_from(SPECIAL), min_size=3, max_size=3)
points3 = st.lists(vec3, min_size=3, max_size=3)
component = st.fixed_dictionaries(
    {"type": st.sampled_from(DISTURBANCE_TYPES)},
    optional={
        "value": st.floats(-2, 2) | vec3 | scalars,
        "amplitude": st.floats(0, 2) | vec3 | scalars,
        "frequency": st.floats(0, 5) | scalars,
        "phase": st.floats(0, 6) | scalars,
        "random_phase": st.booleans() | scalars,
        "time": st.floats(0, 5) | scalars,
        "sigma": st.floats(0, 1) | scalars,
        "tau": st.floats(0.1, 5) | scalars,
    },
)
values = st.one_of(
    scalars,
    vec3,
    points3,
    st.lists(component, max_size=2),
    st.recursive(
        scalars,
        lambda inner: (
            st.lists(inner, max_size=4)
            | st.dictionaries(st.sampled_from(["type", "kind", "value", "x"]), inner, max_size=2)
        ),
        max_leaves=6,
    ),
)


# Plausible values, so that a good share of the overrides gives a valid scenario.
small = st.floats(0.05, 3.0) | st.sampled_from([np.float32(0.5), np.int64(2), np.float64(1.5), 1])
svec = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)
flag = st.booleans() | st.sampled_from([np.bool_(True), np.bool_(False)])
PLAUSIBLE_KEYS: dict[str, st.SearchStrategy[Any]] = {
    "physics_step": st.sampled_from([0.001, 0.0005, 0.002, 1e-6, 1e-9, 0.01]),
    "control_period": st.sampled_from([0.01, 0.005, 0.02, 0.1, np.float64(0.01)]),
    "duration": st.sampled_from([1.0, 5.0, 1e5, 1e5 + 1, np.int64(2)]),
    "integrator": st.sampled_from(["rk4", "semi_implicit_euler", "euler"]),
    "enforce": flag,
    "position_observer": flag,
    "attitude_observer": flag,
    "alpha1": st.floats(0.5, 1.0),
    "beta1": st.floats(0.5, 1.0),
    "derivative": st.sampled_from(["none", "levant", "linear"]),
    "gains": st.sampled_from(["paper", "default"]),
    "tilt_limit_deg": st.floats(10.0, 89.0),
    "psi_d": st.floats(-1.0, 1.0),
    "inertia": st.floats(0.001, 0.01) | st.lists(st.floats(0.001, 0.01), min_size=3, max_size=3),
    "inertia_error": st.floats(-0.0005, 0.0005),
    "mass_error": st.floats(-0.5, 0.5),
    "randomize_mass": st.just([-0.1, 0.1]),
    "randomize_inertia": st.just([-0.1, 0.2]),
    "torque_max": small | svec,
    "thrust_min": st.floats(0.0, 1.0),
    "ground_height": st.floats(-5.0, 0.0) | st.none(),
    "collision_radius": st.floats(0.01, 0.2) | st.none(),
    "bound_radius": st.floats(10.0, 1e4) | st.sampled_from([1e4 + 1]),
}
TABLES: dict[str, st.SearchStrategy[Any]] = {
    "topology": st.one_of(
        st.fixed_dictionaries(
            {"kind": st.sampled_from(["chain", "ring", "star", "complete"])},
            optional={"directed": flag, "weight": small, "leader": st.integers(0, 2)},
        ),
        st.fixed_dictionaries(
            {
                "kind": st.just("random"),
                "edge_probability": st.floats(0, 1),
                "seed": st.integers(0, 9),
            }
        ),
        st.fixed_dictionaries(
            {"kind": st.just("edges"), "edges": st.just([[0, 1], [1, 2]])},
            optional={"directed": flag, "weights": st.just([1.0, np.float32(2.0)])},
        ),
        st.just(
            {
                "kind": "adjacency",
                "adjacency": [[0, 1, 0], [1, 0, 1], [0, 1, 0]],
                "leader_weights": [1, 0, 0],
            }
        ),
    ),
    "formation": st.one_of(
        st.fixed_dictionaries({"kind": st.just("polygon"), "radius": small | st.just(2e4)}),
        st.fixed_dictionaries({"kind": st.just("line"), "spacing": small, "axis": svec}),
        st.fixed_dictionaries({"kind": st.just("grid"), "spacing": small}),
        st.fixed_dictionaries(
            {"kind": st.just("wedge"), "spacing": small, "angle_deg": st.floats(0, 200)}
        ),
        st.fixed_dictionaries({"kind": st.just("tilted_circle"), "tilt_deg": st.floats(-90, 90)}),
        st.fixed_dictionaries({"offsets": points3}),
    ),
    "reference": st.one_of(
        st.fixed_dictionaries(
            {"kind": st.just("helix")},
            optional={"radius": small, "omega": small, "climb_rate": small, "center": svec},
        ),
        st.fixed_dictionaries(
            {"kind": st.just("circle"), "radius": small, "omega": small}, optional={"center": svec}
        ),
        st.fixed_dictionaries({"kind": st.just("hover"), "point": svec}),
        st.fixed_dictionaries({"kind": st.just("line"), "start": svec, "velocity": svec}),
        st.fixed_dictionaries(
            {"kind": st.just("figure_eight")}, optional={"amplitude": small, "omega": small}
        ),
    ),
    "disturbance": st.fixed_dictionaries(
        {},
        optional={
            "attitude_unit": st.sampled_from(["angular_acceleration", "torque"]),
            "position": st.lists(component, max_size=2),
            "attitude": st.lists(component, max_size=2),
        },
    ),
    "initial": st.one_of(
        st.just({"region": [[-2, -2, 0], [2, 2, 1]]}), st.fixed_dictionaries({"positions": points3})
    ),
    "sensor_noise": st.fixed_dictionaries(
        {}, optional={k: st.floats(0.0, 0.1) for k in KEYS["sensor_noise"]}
    ),
}


@st.composite
def overrides(draw: st.DrawFn) -> dict[str, Any]:
    """1-3 random changes: a top-level key, a section key, or a whole section; each
    value plausible (often valid) or arbitrary (strings, NumPy scalars, NaN, inf,
    huge numbers, nested lists, None)."""
    out: dict[str, Any] = {}
    for _ in range(draw(st.integers(1, 3))):
        choice = draw(st.integers(0, 9))
        if choice == 0:
            key = draw(st.sampled_from(TOP))
            out[key] = draw(values | st.sampled_from([3, np.int64(3), True, "x"]))
        elif choice == 1:
            out[draw(st.sampled_from(sorted(KEYS)))] = draw(values)  # not a table, mostly
        elif choice <= 4:
            section = draw(st.sampled_from(sorted(TABLES)))
            out[section] = draw(TABLES[section])
        else:
            section = draw(st.sampled_from(sorted(KEYS)))
            key = draw(st.sampled_from([*KEYS[section], "bogus"]))
            plausible = PLAUSIBLE_KEYS.get(key, small)
            out.setdefault(section, {})
            if isinstance(out[section], dict):
                out[section][key] = draw(plausible if draw(st.booleans()) else values)
    return out


def _mentioned(over: dict[str, Any]) -> set[str]:
    """Every key and section name an override touches."""
    names = set(over)
    for v in over.values():
        if isinstance(v, dict):
            names.update(str(k) for k in v)
    return names


def _check_error(exc: Exception, over: dict[str, Any]) -> None:
    assert isinstance(exc, ValueError | TypeError), repr(exc)
    msg = str(exc)
    assert any(name in msg for name in _mentioned(over)), (over, msg)


def _finite(x: Any) -> bool:
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    if isinstance(x, str):
        return True
    return bool(np.all(np.isfinite(np.asarray(x, dtype=np.float64))))


def _run(sc: Scenario) -> None:
    """A valid scenario resets and steps with finite, in-box observations."""
    env = parallel_env(scenario=sc, absolute_observations=True)
    obs, infos = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(STEPS):
        for o in obs.values():
            assert np.all(np.isfinite(o)) and np.all(np.abs(o) <= OBS_BOUND), o
        assert _finite(infos)
        if not env.agents:
            break
        acts = {
            a: rng.uniform(-1.0, 1.0, env.action_space(a).shape).astype(np.float32)
            for a in env.agents
        }
        obs, rew, term, trunc, infos = env.step(acts)
        assert all(math.isfinite(r) for r in rew.values()), rew
        assert all(isinstance(v, bool) for v in (*term.values(), *trunc.values()))


def _load(base: str, over: dict[str, Any], how: int) -> Scenario:
    if how == 0:
        return load_scenario(base, **over)
    if how == 1:
        return load_scenario(base).replace(**over)
    env = parallel_env(scenario=base, **over)
    return env.scenario


@settings(SETTINGS, max_examples=400)
@given(
    over=overrides(),
    base=st.sampled_from([*sorted(PRESETS), "directed_chain", "hexagon_ring", "train_mix"]),
    how=st.integers(0, 2),
)
def test_random_overrides_raise_a_named_error_or_run(
    over: dict[str, Any], base: str, how: int
) -> None:
    try:
        sc = _load(base, over, how)
    except Exception as exc:  # the invariant is on the type
        event(f"refused ({type(exc).__name__})")
        _check_error(exc, over)
        return
    event("valid: env stepped")
    _run(sc)


# -- TOML files ------------------------------------------------------------------------------
def _toml_value(v: Any) -> str | None:
    if isinstance(v, np.generic):
        v = v.item()
    if v is None:
        return None
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        items = [_toml_value(x) for x in v]
        return "[" + ", ".join(x for x in items if x is not None) + "]"
    if isinstance(v, dict):
        pairs = [(k, _toml_value(x)) for k, x in v.items()]
        return (
            "{" + ", ".join(f"{json.dumps(str(k))} = {x}" for k, x in pairs if x is not None) + "}"
        )
    raise TypeError(type(v))


def _toml(spec: dict[str, Any]) -> str:
    """A small TOML writer: top-level values, then one table per mapping."""
    lines = []
    for k, v in spec.items():
        if not isinstance(v, dict) and (text := _toml_value(v)) is not None:
            lines.append(f"{json.dumps(k)} = {text}")
    for k, v in spec.items():
        if isinstance(v, dict):
            lines.append(f"[{json.dumps(k)}]")
            for kk, vv in v.items():
                if (text := _toml_value(vv)) is not None:
                    lines.append(f"{json.dumps(str(kk))} = {text}")
    return "\n".join(lines) + "\n"


def _merged(over: dict[str, Any]) -> dict[str, Any]:
    spec = json.loads(json.dumps(PRESETS["paper"]))
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(spec.get(k), dict):
            spec[k].update(v)
        else:
            spec[k] = v
    return spec


@st.composite
def toml_files(draw: st.DrawFn) -> tuple[str, bytes | None]:
    """(kind, content): a TOML rendering of random overrides, its UTF-16 or truncated
    bytes, random bytes, or a directory (content None)."""
    kinds = ["valid", "valid", "utf16", "truncated", "bytes", "mutated", "mutated", "dir"]
    kind = draw(st.sampled_from(kinds))
    if kind == "dir":
        return kind, None
    if kind == "bytes":
        return kind, draw(st.binary(max_size=64))
    if kind == "mutated":  # a shipped file with a few bytes replaced
        data = bytearray(draw(st.sampled_from(SHIPPED)).read_bytes())
        for _ in range(draw(st.integers(1, 4))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        return kind, bytes(data)
    text = _toml(_merged(draw(overrides())))
    if kind == "utf16":
        return kind, text.encode(draw(st.sampled_from(["utf-16", "utf-16-le", "utf-16-be"])))
    data = text.encode("utf-8")
    if kind == "truncated":
        return kind, data[: draw(st.integers(0, len(data)))]
    return kind, data


@SETTINGS
@given(case=toml_files(), suffix=st.sampled_from([".toml", ".TOML", ""]))
def test_random_toml_files_raise_a_named_error_or_load(
    case: tuple[str, bytes | None], suffix: str
) -> None:
    kind, data = case
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"fuzzed{suffix}"
        if data is None:
            path.mkdir()
        else:
            path.write_bytes(data)
        try:
            sc = load_scenario(path)
        except (ValueError, TypeError) as exc:
            assert str(path) in str(exc) or "fuzzed" in str(exc), str(exc)
            assert kind != "utf16" or "UTF-16" in str(exc) or "UTF-8" in str(exc), str(exc)
            return
        assert isinstance(sc, Scenario) and kind in ("valid", "truncated", "bytes", "mutated")
        _run(sc)


# -- every bool key, every string spelling -------------------------------------------------------
BOOL_KEYS = [
    ("actuator", "enforce"),
    ("controller", "position_observer"),
    ("controller", "attitude_observer"),
]


@settings(SETTINGS, max_examples=30)
@given(
    word=st.sampled_from(["true", "false", "True", "False", "yes", "no", "on", "0", "1"])
    | st.integers(0, 1)
    | st.sampled_from([1.0, 0.0, None]),
    target=st.sampled_from([*BOOL_KEYS, ("topology", "directed"), ("", "expert_solves")]),
    base=st.sampled_from(["paper", "directed_chain", "hexagon_ring"]),
)
def test_string_and_number_booleans_are_refused(
    word: Any, target: tuple[str, str], base: str
) -> None:
    section, key = target
    if section == "topology":
        over: dict[str, Any] = {"topology": {"kind": "chain", "directed": word}}
    elif section:
        over = {section: {key: word}}
    else:
        over = {key: word}
    if base != "paper" and section == "topology":
        over["topology"] = {**load_scenario(base).spec["topology"], "directed": word}
    try:
        load_scenario(base, **over)
    except (ValueError, TypeError) as exc:
        assert key in str(exc) and repr(word) in str(exc), str(exc)
    else:
        raise AssertionError(f"{section}.{key}={word!r} was accepted")


def test_every_shipped_scenario_still_loads() -> None:
    for name in list_scenarios():
        assert load_scenario(name).name == name
