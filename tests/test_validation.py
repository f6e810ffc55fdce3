"""Bad configuration input (issue 20, part 3): each case raises a ValueError or TypeError
naming the key, the value and what is allowed, and valid input behaves as before."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quadformation import _validate as V
from quadformation import load_scenario, simulate
from quadformation.control.gains import Gains
from quadformation.scenario import Scenario
from quadformation.scenario import formations as F
from quadformation.scenario import references as R
from quadformation.scenario import topology as T

BASE: dict[str, Any] = {
    "n_agents": 3,
    "initial": {"positions": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]},
}
SINUSOID = {"type": "sinusoid", "amplitude": 0.1, "frequency": 1.0}


def _spec(**over: Any) -> dict[str, Any]:
    return {**BASE, **over}


# -- 1. booleans are booleans ------------------------------------------------------------------
NOT_BOOLS = ["false", "False", "true", "0", "", 0, 1, 1.0, None, [True]]


def _bool_specs(value: Any) -> list[tuple[dict[str, Any], str]]:
    """Every bool-typed key of the scenario tree set to ``value``, with the key's name."""
    out: list[tuple[dict[str, Any], str]] = [
        ({"expert_solves": value}, "expert_solves"),
        ({"actuator": {"enforce": value}}, "enforce"),
        ({"controller": {"position_observer": value}}, "position_observer"),
        ({"controller": {"attitude_observer": value}}, "attitude_observer"),
        (
            {"disturbance": {"position": [{**SINUSOID, "random_phase": value}]}},
            "random_phase",
        ),
        (
            {"disturbance": {"attitude": [{**SINUSOID, "random_phase": value}]}},
            "random_phase",
        ),
    ]
    for topo in (
        {"kind": "chain"},
        {"kind": "ring"},
        {"kind": "star"},
        {"kind": "random", "edge_probability": 0.5, "seed": 1},
        {"kind": "edges", "edges": [[0, 1], [1, 2]]},
    ):
        out.append(({"topology": {**topo, "directed": value}}, "directed"))
    return out


@pytest.mark.parametrize("value", NOT_BOOLS, ids=repr)
def test_non_booleans_are_refused_for_every_bool_key(value: Any) -> None:
    for over, key in _bool_specs(value):
        with pytest.raises(ValueError, match=rf"{key}\b.*{type(value).__name__}") as info:
            Scenario.from_dict(_spec(**over))
        assert V.show(value) in str(info.value), (over, str(info.value))
        assert "true or false" in str(info.value)


@pytest.mark.parametrize("value", [True, False, np.bool_(True), np.bool_(False)], ids=repr)
def test_real_booleans_are_taken_at_their_word(value: Any) -> None:
    for over, _ in _bool_specs(value):
        Scenario.from_dict(_spec(**over))
    sc = Scenario.from_dict(_spec(topology={"kind": "chain", "directed": value}))
    assert sc.topology.directed is bool(value)
    sc = Scenario.from_dict(_spec(actuator={"enforce": value}))
    assert sc.actuator.enforce is bool(value)
    sc = Scenario.from_dict(_spec(controller={"position_observer": value}))
    assert sc.gains.position_observer is bool(value)


def test_string_false_no_longer_means_true() -> None:
    for builder in (T.chain, T.ring, T.star):
        with pytest.raises(TypeError, match=r"directed = 'false' is a str"):
            builder(3, directed="false")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="directed"):
        T.random_connected(4, edge_probability=0.5, seed=0, directed="false")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="directed"):
        T.from_edges(3, [(0, 1), (1, 2)], directed="False")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"gains\.attitude_observer='False' is a str"):
        Gains(attitude_observer="False")  # type: ignore[arg-type]
    spec = [{**SINUSOID, "random_phase": "false"}]
    with pytest.raises(ValueError, match=r"disturbance\.position\[0\]\.random_phase='false'"):
        load_scenario("paper", disturbance={"position": spec})


def test_the_shared_bool_check_for_env_keywords() -> None:
    """``absolute_observations`` is an env keyword: the env calls ``_validate.check_bool``."""
    assert V.check_bool(np.bool_(True), "absolute_observations") is True
    with pytest.raises(TypeError, match=r"absolute_observations='False' is a str; expected true"):
        V.check_bool("False", "absolute_observations")
    with pytest.raises(ValueError, match=r"absolute_observations=1 is a int"):
        V.check_bool(1, "absolute_observations")


def test_env_keywords_take_booleans_and_numpy_numbers() -> None:
    from quadformation.formation_v0 import parallel_env

    for word in ("False", "false", 0, None):
        with pytest.raises(ValueError, match=r"absolute_observations="):
            parallel_env(absolute_observations=word)
    env = parallel_env(absolute_observations=np.bool_(True), formation_weight=np.float32(2.0))
    assert env.core.layout.absolute


# -- 2. physical limits ------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("over", "pattern"),
    [
        ({"formation": {"kind": "polygon", "radius": 1e154}}, r"radius = 1e\+154; .*<= 10000 m"),
        ({"formation": {"kind": "line", "spacing": 1e5}}, r"spacing = 100000\.0; .*<= 10000 m"),
        (
            {"n_agents": 5, "formation": {"kind": "line", "spacing": 6e3}},
            r"formation 'line' for n = 5.*offsets\[0\]\[0\] = -12000 m; allowed .*10000 m",
        ),
        ({"formation": {"offsets": [[1e154, 0, 0]] * 3}}, r"formation\.offsets\[0\]\[0\]=1e\+154"),
        ({"reference": {"kind": "helix", "radius": 2e4}}, r"Helix: radius = 20000\.0"),
        ({"reference": {"kind": "helix", "omega": 300.0}}, r"Helix: peak speed 1500 m/s"),
        ({"reference": {"kind": "line", "velocity": [1e5, 0, 0]}}, r"velocity\[0\]=100000\.0"),
        ({"reference": {"kind": "line", "velocity": [900, 900, 0]}}, r"Line: peak speed 1272"),
        ({"reference": {"kind": "hover", "point": [0, 0, 2e4]}}, r"point\[2\]=20000\.0"),
        ({"reference": {"kind": "figure_eight", "omega": 1e4}}, r"omega = 10000\.0"),
        (
            {"sensor_noise": {"position": 1e12}},
            r"sensor_noise\.position=1000000000000\.0; .*<= 10000 m",
        ),
        ({"sensor_noise": {"velocity": 1e4}}, r"sensor_noise\.velocity=.*<= 1000 m/s"),
        ({"sensor_noise": {"rate": 1e4}}, r"sensor_noise\.rate=.*<= 1000 rad/s"),
        ({"vehicle": {"mass": 1e6}}, r"vehicle\.mass=1000000\.0; allowed 0 < mass <= 10000 kg"),
        ({"vehicle": {"mass_error": -1.0}}, r"vehicle\.mass_error=-1\.0; allowed -0\.99 <="),
        ({"vehicle": {"randomize_mass": [0.0, 1e300]}}, r"randomize_mass\[1\]=1e\+300"),
        ({"vehicle": {"arm_length": 1e5}}, r"vehicle\.arm_length=.*<= 10000 m"),
        ({"actuator": {"thrust_max_ratio": 1e9}}, r"thrust_max_ratio=.*<= 1000"),
        ({"actuator": {"torque_max": 1e9}}, r"actuator\.torque_max=.*<= 10000 N m"),
        ({"termination": {"bound_radius": 1e300}}, r"termination\.bound_radius=.*<= 10000 m"),
        ({"termination": {"tilt_limit_deg": 720.0}}, r"tilt_limit_deg=720\.0; .*<= 360 deg"),
        ({"initial": {"region": [[0, 0, 0], [1e5, 1, 1]]}}, r"initial\.region\[1\]\[0\]=100000"),
        (
            {"initial": {"region": [[0, 0, 0], [1, 1, 1]], "attitudes": [[0, 0, 1e4]] * 3}},
            r"initial\.attitudes\[0\]\[2\]=10000\.0; .*<= 1000 rad",
        ),
        ({"topology": {"kind": "chain", "weight": 1e6}}, r"weight = 1000000\.0; .*<= 1000"),
        ({"controller": {"k_p": 1e300}}, r"gains\.k_p=1e\+300; allowed 0 < k_p <= 1e6"),
        ({"disturbance": {"position": [{"type": "wind", "value": 1e300}]}}, r"value=1e\+300"),
        (
            {"disturbance": {"position": [{**SINUSOID, "frequency": 1e9}]}},
            r"frequency=1000000000\.0; allowed -1000 <=",
        ),
        ({"disturbance": {"position": [{"type": "gust", "sigma": 1e9, "tau": 1}]}}, r"sigma="),
        ({"time": {"duration": 1e9}}, r"time\.duration=1000000000\.0; .*<= 100000 s"),
        ({"n_agents": 10**6}, r"scenario\.n_agents=1000000; allowed 1 <= n_agents <= 10000"),
    ],
)
def test_values_outside_physical_ranges_are_refused(over: dict[str, Any], pattern: str) -> None:
    region = {"n_agents": 3, "initial": {"region": [[0, 0, 0], [1, 1, 1]]}}
    with pytest.raises(ValueError, match=pattern):
        Scenario.from_dict({**region, **over})


def test_limits_themselves_are_accepted() -> None:
    sc = load_scenario(
        "paper",
        formation={"kind": "polygon", "radius": V.MAX_LENGTH},
        reference={"kind": "line", "velocity": [V.MAX_SPEED, 0, 0]},
        sensor_noise={"position": V.MAX_LENGTH, "velocity": V.MAX_SPEED},
        time={"duration": 1.0},
    )
    assert sc.sensor_noise.position == V.MAX_LENGTH
    assert np.abs(sc.offsets).max() == pytest.approx(V.MAX_LENGTH)


def test_observations_stay_in_the_box_at_the_limits() -> None:
    from quadformation.envs.formation import OBS_BOUND
    from quadformation.formation_v0 import parallel_env

    env = parallel_env(
        scenario="paper",
        absolute_observations=True,
        formation={"offsets": [[V.MAX_LENGTH, -V.MAX_LENGTH, V.MAX_LENGTH]] * 3},
        reference={"kind": "line", "start": [V.MAX_LENGTH] * 3, "velocity": [V.MAX_SPEED, 0, 0]},
        sensor_noise={
            "position": V.MAX_LENGTH,
            "velocity": V.MAX_SPEED,
            "attitude": V.MAX_ANGLE,
            "rate": V.MAX_RATE,
        },
        time={"duration": 1.0},
    )
    obs, _ = env.reset(seed=0)
    for k in range(4):
        for o in obs.values():
            assert np.all(np.isfinite(o)) and np.all(np.abs(o) <= OBS_BOUND)
        if not env.agents:  # the far-off formation ends the episode: start another
            obs, _ = env.reset(seed=k + 1)
            continue
        obs, rew, *_ = env.step({a: np.zeros(3, np.float32) for a in env.agents})
        assert all(math.isfinite(r) for r in rew.values())


# -- 3. NumPy scalars --------------------------------------------------------------------------
def test_numpy_scalars_are_accepted_where_numbers_are() -> None:
    sc = Scenario.from_dict(
        _spec(
            n_agents=np.int64(3),
            vehicle={"mass": np.float32(0.5), "inertia": np.float64(0.002)},
            topology={"kind": "chain", "weight": np.float32(2.0), "leader": np.int64(0)},
            formation={"kind": "polygon", "radius": np.float32(1.5)},
            reference={"kind": "circle", "radius": np.float64(2.0), "omega": np.float32(0.5)},
            controller={"k_p": np.float32(3.0), "alpha1": np.float64(0.75)},
            sensor_noise={"position": np.float32(0.01)},
            time={"duration": np.int32(5)},
            disturbance={"position": [{"type": "wind", "value": np.float32(0.25)}]},
        )
    )
    assert sc.n_agents == 3 and type(sc.n_agents) is int
    assert sc.vehicle.mass == float(np.float32(0.5)) and type(sc.vehicle.mass) is float
    assert type(sc.gains.k_p) is float and sc.gains.k_p == 3.0
    assert sc.topology.weights.max() == 2.0
    assert sc.time.duration == 5.0
    assert sc.position_disturbance.components[0].value == (0.25, 0.25, 0.25)
    assert T.chain(np.int64(4)).n_agents == 4
    assert F.polygon(np.int64(3), radius=np.float32(2.0)).shape == (3, 3)
    assert R.Helix(radius=np.float32(2.0)).radius == 2.0


@pytest.mark.parametrize("value", [True, np.bool_(True), "3", None, [3]])
def test_booleans_and_strings_are_not_numbers(value: Any) -> None:
    with pytest.raises(ValueError, match=r"scenario\.n_agents="):
        Scenario.from_dict(_spec(n_agents=value))
    with pytest.raises(ValueError, match=r"vehicle\.mass="):
        Scenario.from_dict(_spec(vehicle={"mass": value}))
    with pytest.raises(ValueError, match=r"gains\.k_p="):
        Scenario.from_dict(_spec(controller={"k_p": value}))
    with pytest.raises(ValueError, match=r"scenario\.n_agents=3\.0 is a float; expected a whole"):
        Scenario.from_dict(_spec(n_agents=3.0))


def test_strings_are_not_numbers_in_vectors() -> None:
    with pytest.raises(ValueError, match=r"disturbance\.position\[0\]\.value\[1\]='2'"):
        load_scenario("paper", disturbance={"position": [{"type": "wind", "value": [1, "2", 3]}]})
    with pytest.raises(ValueError, match=r"disturbance\.position\[0\]\.time='1\.0' is a str"):
        load_scenario(
            "paper", disturbance={"position": [{"type": "step", "time": "1.0", "value": 1}]}
        )
    with pytest.raises(ValueError, match=r"formation\.offsets\[0\]\[1\]=True is a bool"):
        load_scenario("paper", formation={"offsets": [[0, True, 0]] * 3})


# -- 4. scenario loading -----------------------------------------------------------------------
def test_binary_and_utf16_files_name_the_path(tmp_path: Path) -> None:
    utf16 = tmp_path / "wide.toml"
    utf16.write_text("n_agents = 3\n", encoding="utf-16")
    with pytest.raises(ValueError, match=r"wide\.toml' is UTF-16 text; TOML files must be UTF-8"):
        load_scenario(utf16)
    binary = tmp_path / "blob.toml"
    binary.write_bytes(b"n_agents = 3\n\x80\xfe\x00")
    with pytest.raises(ValueError, match=r"blob\.toml' is not UTF-8 text \(byte 0x80 at offset 13"):
        load_scenario(binary)
    nul = tmp_path / "nul.toml"
    nul.write_bytes(b"n_agents = 3\x00\n")
    with pytest.raises(ValueError, match=r"nul\.toml' holds NUL bytes at offset 12"):
        load_scenario(nul)
    le = tmp_path / "le.toml"
    le.write_bytes("n_agents = 3\n".encode("utf-16-le"))  # no byte-order mark
    with pytest.raises(ValueError, match=r"le\.toml' holds NUL bytes .*must be UTF-8"):
        load_scenario(le)
    bare = tmp_path / "bare"
    bare.write_text("n_agents = 2\n[initial]\nregion = [[0, 0, 0], [1, 1, 1]]\n", "utf-8")
    assert load_scenario(str(bare)).name == "bare"  # a path without a suffix is read


def test_directories_are_reported_as_directories(tmp_path: Path) -> None:
    folder = tmp_path / "cases.toml"
    folder.mkdir()
    with pytest.raises(ValueError, match=r"cases\.toml' is a directory; expected a TOML file"):
        load_scenario(folder)
    with pytest.raises(ValueError, match=r"is a directory; expected a TOML file or one of"):
        load_scenario(tmp_path)
    with pytest.raises(ValueError, match=r"missing\.toml' does not exist"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ValueError, match=r"is not one of"):
        load_scenario("x" * 5000)  # a name too long for the file system


@pytest.mark.parametrize(
    ("over", "pattern"),
    [
        ({"time": {"integrator": ["rk4"]}}, r"time\.integrator=\['rk4'\] is not one of \['rk4'"),
        ({"topology": {"kind": ["chain"]}}, r"topology\.kind=\['chain'\] is not one of"),
        ({"formation": {"kind": {"a": 1}}}, r"formation\.kind=\{'a': 1\} is not one of"),
        ({"reference": {"kind": ["helix"]}}, r"reference\.kind=\['helix'\] is not one of"),
        ({"controller": {"gains": ["paper"]}}, r"controller\.gains=\['paper'\] is not one of"),
        ({"controller": {"derivative": ["none"]}}, r"gains\.derivative=\['none'\] is not one"),
        ({"disturbance": {"attitude_unit": ["torque"]}}, r"attitude_unit=\['torque'\] is not"),
        ({"disturbance": {"position": [{"type": ["wind"]}]}}, r"position\[0\]\.type=\['wind'\]"),
        ({"disturbance": {"position": None}}, r"disturbance\.position: expected a list"),
        ({"formation": None}, r"formation: expected a table, got None"),
        ({"controller": [1]}, r"controller: expected a table, got \[1\]"),
        ({"vehicle": {1: 2}}, r"vehicle: unknown key\(s\) \[1\]"),
        ({"topology": {"kind": "edges", "edges": [[0, 1], [1]]}}, r"edges = \[\[0, 1\], \[1\]\]"),
        ({"topology": {"kind": "random", "edge_probability": 0.5, "seed": -1}}, r"seed = -1"),
        (
            {"topology": {"kind": "adjacency", "adjacency": [[0, 1], [1]], "leader_weights": [1]}},
            r"topology\.adjacency=.*expected shape \(3, 3\)",
        ),
    ],
)
def test_unhashable_and_misshapen_values_name_the_key(over: dict[str, Any], pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        load_scenario("paper", **over)


def test_nan_positions_name_the_entry_not_the_shape() -> None:
    positions = [[0.0, 0.0, 0.0], [1.0, math.nan, 0.0], [2.0, 0.0, 0.0]]
    with pytest.raises(ValueError, match=r"initial\.positions\[1\]\[1\]=nan; allowed finite") as e:
        load_scenario("paper", initial={"positions": positions})
    assert "shape" not in str(e.value)


def test_zero_gravity_is_blamed_on_gravity() -> None:
    with pytest.raises(ValueError, match=r"vehicle\.gravity=0; allowed 0 < gravity <= 100 m/s²"):
        load_scenario("paper", vehicle={"gravity": 0})
    with pytest.raises(ValueError, match=r"thrust_min=100\.0 N must be below .* = 18\.\d+ N"):
        load_scenario("paper", actuator={"thrust_min": 100.0})


# -- 5. run-time guards ------------------------------------------------------------------------
def test_physics_step_and_substeps_are_bounded() -> None:
    with pytest.raises(ValueError, match=r"time\.physics_step=1e-09; allowed 1e-6 <= physics_step"):
        load_scenario("paper", time={"physics_step": 1e-9})
    with pytest.raises(ValueError, match=r"= 100000 physics steps .* at most 10000"):
        load_scenario("paper", time={"physics_step": 1e-6, "control_period": 0.1})
    sc = load_scenario("paper", time={"physics_step": 1e-6, "control_period": 0.01})
    assert sc.time.substeps == V.MAX_SUBSTEPS


def test_simulate_refuses_logs_too_large_to_allocate() -> None:
    from quadformation.studies.rollout import MAX_LOG_ENTRIES

    with pytest.raises(ValueError, match=r"10000001 samples × 3 agents .* at most 8000000") as e:
        simulate("paper", duration=1e5)
    assert "GB" in str(e.value) and MAX_LOG_ENTRIES == 8_000_000


# -- 6. the validator family -------------------------------------------------------------------
def test_validators() -> None:
    assert issubclass(V.ConfigTypeError, TypeError) and issubclass(V.ConfigTypeError, ValueError)
    assert V.check_real(np.float32(0.5), "a.b") == 0.5
    assert V.check_int(np.uint8(7), "a.n", low=1) == 7
    with pytest.raises(ValueError, match=r"a\.b=inf; allowed a finite number"):
        V.check_real(math.inf, "a.b")
    with pytest.raises(ValueError, match=r"a\.b=10\*\*400|a\.b=1000"):
        V.check_real(10**400, "a.b")
    with pytest.raises(ValueError, match=r"f: x = 2\.0; allowed 0 < x < 2"):
        V.check_real(2.0, "f", "x", low=0, high=2, low_open=True, high_open=True)
    assert V.check_vec3(2, "v") == (2.0, 2.0, 2.0)
    with pytest.raises(ValueError, match=r"v=\[1, 2\]: expected shape \(3,\)"):
        V.check_vec3([1, 2], "v")
    with pytest.raises(TypeError, match=r"v\[0\]=None is a NoneType"):
        V.check_vec3([None, 1, 2], "v")
    with pytest.raises(ValueError, match=r"c=\['x'\] is not one of \['a', 'b'\]"):
        V.check_choice(["x"], "c", ["a", "b"])
    assert V.show(np.float64(1.5)) == "1.5"
    assert len(V.show(list(range(1000)))) <= 80
