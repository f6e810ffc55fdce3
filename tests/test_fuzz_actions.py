"""Bad input gets a clear error and changes nothing (issue 20, the adapter items).

Property-based part: random actions of random types, dtypes, shapes and values
(NaN, inf, huge, complex, masked, wrong keys), interleaved with valid steps and
numerical blow-ups, sent to the ParallelEnv and the Gymnasium joint view.
Invariants: only ValueError/TypeError for bad input, a rejected call leaves the
env's state (world arrays, generators, agents) exactly as it was, and no
reward, observation or info is ever non-finite. Budgets are small and
derandomised: the file runs in well under a minute on two cores.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import gymnasium
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import quadformation as qf
from quadformation import formation_v0

FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
# thrust_torque: random in-box actions tilt the team past the limit in ~17 steps,
# so the fuzzing also crosses crashes, terminations and resets.
ENV_KW = {"action_mode": "thrust_torque", "time": {"duration": 0.5}}
DIM = 4
AGENTS = ("drone_0", "drone_1", "drone_2")

_ENVS: dict[str, Any] = {}


def _parallel() -> Any:
    if "parallel" not in _ENVS:
        _ENVS["parallel"] = formation_v0.parallel_env(**ENV_KW)
        _ENVS["parallel"].reset(seed=0)
    return _ENVS["parallel"]


def _gym() -> Any:
    if "gym" not in _ENVS:
        _ENVS["gym"] = gymnasium.make(qf.FORMATION_V0, **ENV_KW).unwrapped
        _ENVS["gym"].reset(seed=0)
    return _ENVS["gym"]


# -- strategies ---------------------------------------------------------------------------------
SPECIAL = [np.nan, np.inf, -np.inf, 1e300, -1e300, 1.0000001, -1.5, 2.0**63, 0.0, 1.0, -1.0]
floats = st.one_of(
    st.floats(-1.0, 1.0, width=32), st.sampled_from(SPECIAL), st.floats(allow_nan=True)
)
DTYPES = [
    np.float16,
    np.float32,
    np.float64,
    np.int8,
    np.int64,
    np.uint8,
    np.uint64,
    np.bool_,
    np.complex64,
    np.complex128,
]


@st.composite
def arrays(draw: Any, shape: tuple[int, ...]) -> np.ndarray:
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))
    if dtype.kind == "f":  # any float of the dtype's width (NaN, inf included), or in-box
        width = min(dtype.itemsize * 8, 64)
        elements = st.floats(width=width) | st.floats(-1.0, 1.0, width=16)
        return draw(hnp.arrays(dtype, shape, elements=elements))
    return draw(hnp.arrays(dtype, shape))


def one_action(shape: tuple[int, ...] = (DIM,)) -> st.SearchStrategy[Any]:
    """Anything a user might pass as one agent's action, mostly wrong."""
    shapes = st.sampled_from([shape, (), (DIM - 1,), (DIM + 1,), (2, DIM), (0,)])
    return st.one_of(
        shapes.flatmap(arrays),
        st.lists(floats, min_size=0, max_size=DIM + 1),
        st.lists(st.complex_numbers(max_magnitude=2.0), min_size=DIM, max_size=DIM),
        st.tuples(*([floats] * DIM)),
        floats,
        st.none(),
        st.text(max_size=3),
        st.just({"a": 1}),
        st.lists(st.lists(floats, max_size=2), min_size=1, max_size=3),  # ragged
        st.builds(
            lambda v, m: np.ma.masked_array(v, mask=m),
            hnp.arrays(np.float32, (DIM,), elements=st.floats(-1.0, 1.0, width=32)),
            hnp.arrays(np.bool_, (DIM,)),
        ),
    )


def valid_action(shape: tuple[int, ...] = (DIM,)) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float32, shape, elements=st.floats(-1.0, 1.0, width=32))


@st.composite
def near_valid(draw: Any, shape: tuple[int, ...] = (DIM,)) -> Any:
    """A valid action with one entry made special and the whole cast to some dtype."""
    a = draw(valid_action(shape)).astype(np.float64)
    a[draw(st.integers(0, shape[0] - 1))] = draw(st.sampled_from(SPECIAL))
    dtype = draw(st.sampled_from([np.float16, np.float32, np.float64, np.complex128, object]))
    with np.errstate(over="ignore", invalid="ignore"):
        out = a.astype(dtype)
    return out.tolist() if draw(st.booleans()) else out


@st.composite
def parallel_actions(draw: Any) -> Any:
    kind = draw(st.sampled_from(["valid"] * 4 + ["one_bad", "one_bad", "keys", "not_a_dict"]))
    if kind == "not_a_dict":
        return draw(
            st.one_of(valid_action((3 * DIM,)), st.lists(floats, max_size=4), st.none(), st.text())
        )
    acts = {a: draw(valid_action()) for a in AGENTS}
    if kind == "one_bad":
        acts[draw(st.sampled_from(AGENTS))] = draw(one_action() | near_valid())
    elif kind == "keys":
        if draw(st.booleans()):
            del acts[draw(st.sampled_from(AGENTS))]
        if draw(st.booleans()):
            acts[draw(st.sampled_from(["drone_3", "drone", 0, None, ("drone_0",)]))] = np.zeros(
                DIM, np.float32
            )
    return acts


BLOWUP = st.tuples(
    st.just("blowup"),
    st.tuples(st.integers(0, 2), st.integers(0, 11), st.sampled_from([np.nan, np.inf, 1e300])),
)
# Mostly steps (one in twelve ops a blow-up), long enough to cross crashes and resets.
STEP = st.tuples(st.just("step"), parallel_actions())
OPS = st.lists(st.one_of(*[STEP] * 11, BLOWUP), min_size=4, max_size=40)
GYM_STEP = st.tuples(
    st.just("step"),
    st.one_of(*[valid_action((3 * DIM,))] * 2, near_valid((3 * DIM,)), one_action((3 * DIM,))),
)
GYM_OPS = st.lists(st.one_of(*[GYM_STEP] * 11, BLOWUP), min_size=4, max_size=40)


# -- invariants ---------------------------------------------------------------------------------
def _snapshot(env: Any) -> dict[str, Any]:
    s = env.core.state
    return {
        "arrays": {
            f.name: getattr(s, f.name).copy()
            for f in dataclasses.fields(s)
            if isinstance(getattr(s, f.name), np.ndarray)
        },
        "prev_action": env.core.prev_action.copy(),
        "rngs": [copy.deepcopy(r.bit_generator.state) for r in env.core.rngs],
        "agents": list(getattr(env, "agents", [])),
        "done": getattr(env, "_done", None),
    }


def _assert_unchanged(env: Any, before: dict[str, Any]) -> None:
    after = _snapshot(env)
    for name, arr in before["arrays"].items():
        np.testing.assert_array_equal(after["arrays"][name], arr, err_msg=name)
    np.testing.assert_array_equal(after["prev_action"], before["prev_action"])
    assert after["rngs"] == before["rngs"]
    assert after["agents"] == before["agents"] and after["done"] == before["done"]


def _assert_finite(*values: Any) -> None:
    for v in values:
        if isinstance(v, dict):
            _assert_finite(*v.values())
        else:
            assert np.all(np.isfinite(np.asarray(v, dtype=np.float64))), v


def _blowup(env: Any, where: tuple[int, int, float]) -> None:
    agent, k, value = where
    env.core.state.x[0, agent, k] = value


@FUZZ
@given(ops=OPS)
def test_fuzz_parallel_env(ops: list[tuple[str, Any]]) -> None:
    env = _parallel()
    for op, arg in ops:
        if not env.agents:
            _assert_finite(*env.reset(seed=0))
        if op == "blowup":
            _blowup(env, arg)
            continue
        before = _snapshot(env)
        try:
            obs, rew, _, _, infos = env.step(arg)
        except (ValueError, TypeError) as exc:
            assert str(exc)
            _assert_unchanged(env, before)
            continue
        _assert_finite(obs, rew, infos)
        assert set(infos) == set(obs) == set(AGENTS)


@FUZZ
@given(ops=GYM_OPS)
def test_fuzz_gym_view(ops: list[tuple[str, Any]]) -> None:
    env = _gym()
    for op, arg in ops:
        if env._done:
            _assert_finite(*env.reset(seed=0))
        if op == "blowup":
            _blowup(env, arg)
            continue
        before = _snapshot(env)
        try:
            obs, rew, _, _, info = env.step(arg)
        except (ValueError, TypeError) as exc:
            assert str(exc)
            _assert_unchanged(env, before)
            continue
        _assert_finite(obs, rew, info)


# -- the errors, one by one ---------------------------------------------------------------------
@pytest.fixture
def par() -> Any:
    env = formation_v0.parallel_env()
    env.reset(seed=0)
    return env


@pytest.fixture
def gym_env() -> Any:
    env = gymnasium.make(qf.FORMATION_V0).unwrapped
    env.reset(seed=0)
    return env


@pytest.mark.parametrize(
    ("value", "name"), [(np.zeros(9), "ndarray"), ([0.0] * 9, "list"), (None, "NoneType")]
)
def test_step_without_a_dict_says_a_dict_is_expected(par: Any, value: Any, name: str) -> None:
    with pytest.raises(TypeError, match=rf"dict keyed by agent .* got {name}"):
        par.step(value)


def _acts(**override: Any) -> dict[str, Any]:
    acts: dict[str, Any] = {a: np.zeros(3, np.float32) for a in ("drone_0", "drone_1", "drone_2")}
    acts.update(override)
    return acts


def test_action_errors_name_the_agent_and_component(par: Any) -> None:
    with pytest.raises(ValueError, match=r"actions\['drone_1'\]\[1\] = 1\.5: outside"):
        par.step(_acts(drone_1=[0.0, 1.5, 0.0]))
    with pytest.raises(ValueError, match=r"actions\['drone_2'\]\[0\] = nan: .*finite"):
        par.step(_acts(drone_2=np.array([np.nan, 0, 0], np.float32)))
    with pytest.raises(ValueError, match=r"actions\['drone_0'\] has shape \(4,\)"):
        par.step(_acts(drone_0=np.zeros(4)))


def test_gym_view_errors_name_the_flat_index(gym_env: Any) -> None:
    a = np.zeros(9, np.float32)
    a[4] = 1.5
    with pytest.raises(ValueError, match=r"action\[4\] \(drone_1's component 1\) = 1\.5"):
        gym_env.step(a)
    a[4] = -np.inf
    with pytest.raises(ValueError, match=r"action\[4\] .* = -inf: actions must be finite"):
        gym_env.step(a)


def test_vector_and_sb3_errors_name_env_and_agent() -> None:
    vec = gymnasium.make_vec(qf.FORMATION_V0, num_envs=2)
    vec.reset(seed=0)
    a = np.zeros((2, 9), np.float32)
    a[1, 7] = 3.0
    with pytest.raises(ValueError, match=r"actions\[1, 7\] \(env 1, drone_2's component 1\)"):
        vec.step(a)
    pytest.importorskip("stable_baselines3")
    sb3 = qf.make_sb3_vec_env("paper", num_envs=2)
    sb3.reset()
    a = np.zeros((6, 3), np.float32)
    a[4, 2] = np.nan
    with pytest.raises(ValueError, match=r"actions\[4, 2\] \(env 1, drone_1's component 2\)"):
        sb3.step(a)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        (np.array([0.5 + 1j, 0.0, 0.0]), "complex"),
        ([0.1j, 0.0, 0.0], "complex"),
        (np.ma.masked_array([0.0, 0.1, 0.0], mask=[0, 1, 0]), "masked array"),
        (np.array([True, False, False]), "real numbers"),
        ("abc", "real numbers"),
        ([[0.0], [0.0, 1.0]], "cannot be read as an array"),
    ],
)
def test_complex_masked_and_non_numbers_are_rejected(
    par: Any, gym_env: Any, value: Any, match: str
) -> None:
    error = ValueError if "cannot" in match else TypeError
    with pytest.raises(error, match=match):
        par.step(_acts(drone_1=value))
    flat: Any = value
    if isinstance(value, np.ma.MaskedArray):
        flat = np.ma.masked_array(np.zeros(9), mask=np.eye(9, dtype=bool)[0])
    elif isinstance(value, np.ndarray):
        flat = np.concatenate([value, np.zeros(6, value.dtype)])
    elif isinstance(value, list) and not isinstance(value[0], list):
        flat = value + [0.0] * 6
    with pytest.raises(error, match=match):
        gym_env.step(flat)


def test_gym_view_refuses_to_step_a_finished_episode() -> None:
    env = gymnasium.make(qf.FORMATION_V0, max_cycles=3).unwrapped
    with pytest.raises(RuntimeError, match="reset\\(\\) has not been called"):
        env.step(np.zeros(9, np.float32))
    env.reset(seed=0)
    for _ in range(3):
        *_, trunc, _ = env.step(np.zeros(9, np.float32))
    assert trunc
    with pytest.raises(RuntimeError, match=r"episode ended .* call reset"):
        env.step(np.zeros(9, np.float32))
    env.reset()
    env.step(np.zeros(9, np.float32))  # fine again


def test_parallel_step_before_reset_says_so() -> None:
    env = formation_v0.parallel_env()
    with pytest.raises(RuntimeError, match="reset\\(\\) has not been called"):
        env.step(_acts())


@pytest.mark.parametrize(
    ("seed", "error"), [(True, TypeError), (-1, ValueError), ("abc", TypeError), (1.0, TypeError)]
)
def test_bad_seeds_are_named(par: Any, gym_env: Any, seed: Any, error: type) -> None:
    match = rf"seed must be a non-negative int or None, got {seed!r}"
    with pytest.raises(error, match=match):
        par.reset(seed=seed)
    with pytest.raises(error, match=match):
        gym_env.reset(seed=seed)
    vec = gymnasium.make_vec(qf.FORMATION_V0, num_envs=2)
    with pytest.raises(error, match=match):
        vec.reset(seed=seed)


def test_numpy_seed_is_the_int_seed(par: Any) -> None:
    a, _ = par.reset(seed=np.int64(3))
    b, _ = par.reset(seed=3)
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_unknown_reset_options_are_rejected_by_the_gymnasium_views(gym_env: Any) -> None:
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['x'\]: allowed .* none"):
        gym_env.reset(options={"x": 1})
    gym_env.reset(options={})  # Gymnasium's checker passes an empty dict
    vec = gymnasium.make_vec(qf.FORMATION_V0, num_envs=2)
    with pytest.raises(ValueError, match="unknown reset option"):
        vec.reset(seed=0, options={"reset_mask": np.ones(2, bool)})
    with pytest.raises(TypeError, match="options must be a dict"):
        gym_env.reset(options=[1])


def test_numpy_numbers_are_accepted_as_arguments() -> None:
    env = formation_v0.parallel_env(
        max_cycles=np.int64(4), formation_weight=np.float32(0.5), crash_penalty=np.int32(3)
    )
    assert env.core.reward_config.formation_weight == 0.5
    env.reset(seed=0)
    for _ in range(4):
        *_, trunc, _ = env.step(_acts())
    assert all(trunc.values()) and env.agents == []
    env.max_cycles = np.int64(6)
    assert env.max_cycles == 6
    vec = gymnasium.make_vec(qf.FORMATION_V0, num_envs=np.int64(2), max_cycles=np.int64(3))
    assert vec.reset(seed=0)[0].shape[0] == 2
    gym_env = gymnasium.make(qf.FORMATION_V0, acceleration_scale=np.float32(20.0))
    gym_env.reset(seed=np.int64(1))
    for bad in (True, 0.5, "4"):
        with pytest.raises(ValueError, match="max_cycles"):
            formation_v0.parallel_env(max_cycles=bad)
    with pytest.raises(ValueError, match="formation_weight"):
        formation_v0.parallel_env(formation_weight=np.bool_(True))
    with pytest.raises(ValueError, match="acceleration_scale"):
        formation_v0.parallel_env(acceleration_scale="40")
