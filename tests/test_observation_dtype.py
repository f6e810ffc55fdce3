"""observation_dtype: float64 observations for control studies, float32 by default."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import quadformation as qf
from quadformation import formation_v0
from quadformation.envs.core import build_core

SHORT = {"time": {"duration": 0.3}}


def test_float64_observations_are_the_float32_ones_unrounded() -> None:
    c32 = build_core("sensor_noise", 2)
    c64 = build_core("sensor_noise", 2, observation_dtype="float64")
    o32, o64 = c32.reset(seed=5), c64.reset(seed=5)
    assert o32.dtype == np.float32 and o64.dtype == np.float64
    np.testing.assert_array_equal(o64.astype(np.float32), o32)
    assert not np.array_equal(o64, o32.astype(np.float64))  # not float32 in disguise


def test_every_view_declares_and_returns_its_dtype() -> None:
    env = formation_v0.parallel_env(observation_dtype="float64", **SHORT)
    assert env.observation_space("drone_0").dtype == np.float64
    parallel_api_test(env, num_cycles=30)
    gym_env = gymnasium.make("quadformation/Formation-v0", observation_dtype="float64", **SHORT)
    check_env(gym_env.unwrapped, skip_render_check=True)
    vec = gymnasium.make_vec("quadformation/Formation-v0", num_envs=2, observation_dtype="float64")
    obs, _ = vec.reset(seed=0)
    assert obs.dtype == np.float64 and vec.single_observation_space.dtype == np.float64
    sb3 = qf.make_sb3_vec_env("paper", num_envs=2, observation_dtype="float64")
    assert sb3.reset().dtype == np.float64 and sb3.observation_space.dtype == np.float64


def test_the_expert_flies_on_float64_observations() -> None:
    r32 = qf.simulate("paper")
    r64 = qf.simulate("paper", observation_dtype="float64")
    assert r64.config["observation_dtype"] == "float64"
    m32, m64 = r32.metrics(), r64.metrics()
    assert m64["convergence_time_5cm"] is not None and not m64["diverged"]
    assert m64["formation_error_rms_final"] != m32["formation_error_rms_final"]  # it is used


@pytest.mark.parametrize("bad", ["float16", "double", np.float64, 64])
def test_other_dtypes_are_refused_by_name(bad: object) -> None:
    with pytest.raises(
        ValueError, match=r"observation_dtype=.*expected one of \['float32', 'float64'\]"
    ):
        build_core("paper", 1, observation_dtype=bad)
