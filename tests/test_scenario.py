"""The scenario tree: every shipped file loads, bad input raises a ValueError naming the key."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quadformation import Scenario, list_scenarios, load_scenario
from quadformation.scenario import PRESETS

ENVS = Path(__file__).resolve().parents[1] / "envs"
FILES = sorted(ENVS.glob("*.toml"))

BASE: dict[str, Any] = {
    "n_agents": 3,
    "initial": {"positions": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]},
}


def _spec(**over: Any) -> dict[str, Any]:
    return {**BASE, **over}


def test_files_are_shipped() -> None:
    assert len(FILES) >= 8
    assert {p.stem for p in FILES} <= set(list_scenarios())
    assert set(PRESETS) <= set(list_scenarios())


@pytest.mark.parametrize("name", list_scenarios())
def test_every_listed_scenario_loads(name: str) -> None:
    sc = load_scenario(name)
    assert isinstance(sc, Scenario)
    assert sc.name == name
    assert sc.description and "\n" not in sc.description
    assert sc.offsets.shape == (sc.n_agents, 3)
    assert sc.topology.n_agents == sc.n_agents
    assert 20.0 <= sc.time.duration <= 40.0


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_every_file_loads_by_path(path: Path) -> None:
    by_path = load_scenario(path)
    by_str = load_scenario(str(path))
    by_name = load_scenario(path.stem)
    assert by_path.name == by_str.name == by_name.name == path.stem
    assert np.array_equal(by_path.offsets, by_name.offsets)
    assert by_path.spec == by_name.spec


def test_file_values_reach_the_scenario() -> None:
    assert load_scenario("mass_error").vehicle.mass_error == 0.3
    assert load_scenario("attitude_torque_units").attitude_unit == "torque"
    sat = load_scenario("saturation").actuator
    assert sat.enforce and sat.thrust_max_ratio == 2.0 and sat.torque_max == (1.0, 1.0, 1.0)
    assert load_scenario("random_50").topology.n_agents == 50
    assert load_scenario("directed_chain").topology.directed
    assert load_scenario("sensor_noise").sensor_noise.active
    assert len(load_scenario("paper_gusts").position_disturbance.gusts) == 1


@pytest.mark.parametrize(
    ("over", "pattern"),
    [
        ({"colour": "red"}, r"scenario: unknown key\(s\) \['colour'\]"),
        (
            {"time": {"physics_step": 0.001, "substeps": 10}},
            r"time: unknown key\(s\) \['substeps'\]",
        ),
        ({"vehicle": {"mas": 0.5}}, r"vehicle: unknown key\(s\) \['mas'\]"),
        ({"actuator": {"thrust_max": 10.0}}, r"actuator: unknown key\(s\) \['thrust_max'\]"),
        ({"sensor_noise": {"gps": 0.1}}, r"sensor_noise: unknown key\(s\) \['gps'\]"),
        ({"termination": {"tilt": 80}}, r"termination: unknown key\(s\) \['tilt'\]"),
        ({"topology": {"kind": "chain", "hubs": 1}}, r"topology: unknown key\(s\) \['hubs'\]"),
        ({"time": {"physics_step": "fast"}}, r"time\.physics_step='fast'"),
        ({"time": {"duration": -1.0}}, r"time\.duration=-1\.0"),
        ({"time": 5}, r"time: expected a table"),
        ({"time": {"integrator": "euler"}}, r"time\.integrator='euler'"),
        ({"actuator": {"enforce": 1}}, r"actuator\.enforce=1"),
        ({"vehicle": {"mass": 0.0}}, r"vehicle\.mass=0\.0"),
        ({"vehicle": {"randomize_mass": [0.2, 0.1]}}, r"vehicle\.randomize_mass="),
        ({"vehicle": {"inertia_error": [-0.01, 0, 0]}}, r"vehicle: inertia .* inertia_error"),
        ({"sensor_noise": {"position": -0.1}}, r"sensor_noise\.position=-0\.1"),
        ({"n_agents": "3"}, r"scenario\.n_agents='3'"),
        ({"n_agents": 0}, r"scenario\.n_agents=0"),
        ({"controller": {"k_x": 1.0}}, r"controller: unknown gain\(s\) \['k_x'\]"),
        ({"controller": {"k_p": "high"}}, r"gains\.k_p='high'"),
        ({"disturbance": {"attitude_unit": "Nm"}}, r"disturbance\.attitude_unit='Nm'"),
        ({"topology": {"kind": "tree"}}, r"topology\.kind='tree'"),
        ({"topology": {"kind": "edges"}}, r"topology \(kind 'edges'\): missing key 'edges'"),
    ],
)
def test_bad_values_name_the_key(over: dict[str, Any], pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        Scenario.from_dict(_spec(**over))


def test_n_agents_is_required() -> None:
    with pytest.raises(ValueError, match="'n_agents' is required"):
        Scenario.from_dict({"initial": BASE["initial"]})


def test_control_period_must_be_a_multiple_of_physics_step() -> None:
    with pytest.raises(ValueError, match=r"time\.control_period=0\.0015 must be a whole multiple"):
        Scenario.from_dict(_spec(time={"physics_step": 0.001, "control_period": 0.0015}))
    with pytest.raises(ValueError, match=r"time\.control_period"):
        Scenario.from_dict(_spec(time={"physics_step": 0.01, "control_period": 0.005}))
    ok = Scenario.from_dict(_spec(time={"physics_step": 0.002, "control_period": 0.02}))
    assert ok.time.substeps == 10


@pytest.mark.parametrize(
    ("initial", "pattern"),
    [
        (
            {"positions": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]},
            r"initial\.positions=.*: expected shape \(3, 3\).*got shape \(2, 3\)",
        ),
        (
            {"positions": [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]},
            r"initial\.positions=.*: expected shape \(3, 3\).*got shape \(3, 2\)",
        ),
        ({"positions": "origin"}, r"initial\.positions"),
        ({"region": [[0.0, 0.0, 0.0]]}, r"initial\.region"),
        ({"region": [[0.0, 0.0, 0.0], [-1.0, 1.0, 1.0]]}, r"initial\.region=.*low must not"),
        ({}, r"initial: needs 'positions'"),
        ({"positions": [[0, 0, 0]] * 3, "region": [[0, 0, 0], [1, 1, 1]]}, r"initial: .*not both"),
        ({"positions": [[0, 0, 0]] * 3, "speeds": 1}, r"initial: unknown key\(s\) \['speeds'\]"),
    ],
)
def test_bad_initial_conditions(initial: dict[str, Any], pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        Scenario.from_dict(_spec(initial=initial))


def test_disconnected_topology_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"topology: .*not connected"):
        Scenario.from_dict(_spec(topology={"kind": "edges", "edges": [[0, 1]]}))
    with pytest.raises(ValueError, match=r"topology: .*not reachable"):
        Scenario.from_dict(
            _spec(topology={"kind": "edges", "edges": [[1, 0], [2, 1]], "directed": True})
        )


def test_missing_leader_link_is_rejected() -> None:
    adjacency = [[0, 1, 0], [1, 0, 1], [0, 1, 0]]
    with pytest.raises(ValueError, match=r"topology: no agent receives the leader"):
        Scenario.from_dict(
            _spec(
                topology={
                    "kind": "adjacency",
                    "adjacency": adjacency,
                    "leader_weights": [0, 0, 0],
                }
            )
        )
    with pytest.raises(ValueError, match=r"leader index list is empty"):
        Scenario.from_dict(_spec(topology={"kind": "chain", "leader": []}))


def test_formation_offsets_shape() -> None:
    with pytest.raises(ValueError, match=r"formation\.offsets=.*got shape \(1, 3\)"):
        Scenario.from_dict(_spec(formation={"offsets": [[0.0, 0.0, 0.0]]}))
    with pytest.raises(ValueError, match=r"unknown keyword arguments \['size'\]"):
        Scenario.from_dict(_spec(formation={"kind": "polygon", "size": 2.0}))


def test_replace_merges_and_revalidates() -> None:
    sc = load_scenario("paper")
    fast = sc.replace(time={"control_period": 0.005})
    assert fast.time.control_period == 0.005
    assert fast.time.physics_step == sc.time.physics_step
    assert fast.time.duration == sc.time.duration
    assert fast.name == "paper" and fast.n_agents == 3
    assert sc.time.control_period == 0.01  # the original is untouched
    windy = sc.replace(disturbance={"position": [{"type": "wind", "value": 0.5}]})
    assert windy.attitude_unit == sc.attitude_unit
    assert len(windy.attitude_disturbance.components) == 1
    with pytest.raises(ValueError, match=r"time\.physics_step='fast'"):
        sc.replace(time={"physics_step": "fast"})
    with pytest.raises(ValueError, match=r"time\.control_period"):
        sc.replace(time={"control_period": 0.0015})
    with pytest.raises(ValueError, match=r"n_agents = 4"):
        sc.replace(n_agents=4)
    # overrides through load_scenario take the same path, also for files
    assert load_scenario("wind", time={"duration": 5.0}).time.duration == 5.0
    with pytest.raises(ValueError, match=r"wind\.toml.*time: unknown key"):
        load_scenario("wind", time={"dt": 0.1})


def test_load_scenario_bad_names(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"scenario='no_such_scenario' is not one of"):
        load_scenario("no_such_scenario")
    with pytest.raises(ValueError, match=r"does not exist"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(TypeError, match=r"scenario=42"):
        load_scenario(42)  # type: ignore[arg-type]


def test_malformed_toml_gives_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "broken.toml"
    bad.write_text('n_agents = 3\n[time\nduration = "20"\n', encoding="utf-8")
    with pytest.raises(ValueError, match=r"broken\.toml.*is not valid TOML"):
        load_scenario(bad)


def test_invalid_file_error_names_file_and_key(tmp_path: Path) -> None:
    path = tmp_path / "typo.toml"
    path.write_text(
        "n_agents = 2\n[initial]\npositions = [[0, 0, 0], [1, 0, 0]]\n"
        "[time]\nphysics_stp = 0.001\n",
        encoding="utf-8",
    )
    with pytest.raises(ValueError, match=r"typo\.toml.*time: unknown key\(s\) \['physics_stp'\]"):
        load_scenario(path)
    good = tmp_path / "two.toml"
    good.write_text("n_agents = 2\n[initial]\nregion = [[0, 0, 0], [1, 1, 1]]\n", encoding="utf-8")
    assert load_scenario(good).name == "two"  # the name defaults to the file stem


def test_optional_termination_fields_accept_none() -> None:
    sc = load_scenario("paper", termination={"ground_height": 0.0})
    assert sc.replace(termination={"ground_height": None}).termination.ground_height is None
