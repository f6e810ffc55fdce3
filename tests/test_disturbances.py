"""Disturbance models: Table 1 values, component semantics, OU gust statistics, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from quadformation import load_scenario
from quadformation.sim import disturbances as D

TIMES = np.array([0.0, 0.37, 1.0, 2.5, 7.3, 19.9])
N_TIMES = len(TIMES)


def _compile(specs, *, channel="position", batch=N_TIMES, n=2, seed=0):
    chan = D.channel_from_specs(specs, channel=channel, where="test")
    return chan.compile(n, _rngs(seed, batch))


def _rngs(seed: int, batch: int) -> list[np.random.Generator]:
    return [np.random.default_rng(seed + 1000 * b) for b in range(batch)]


def test_table1_position_disturbance() -> None:
    v = _compile([{"type": "paper"}]).value(TIMES)
    t = TIMES[:, None]
    expected = np.stack(
        [0.002 * np.sin(t + 5), 0.002 * np.cos(2 * t + 3), 0.003 * np.sin(3 * t + 2)], axis=-1
    )
    np.testing.assert_allclose(v, np.broadcast_to(expected, v.shape), rtol=0, atol=1e-15)


def test_table1_attitude_disturbance() -> None:
    v = _compile([{"type": "paper"}], channel="attitude").value(TIMES)
    t = TIMES[:, None]
    expected = np.stack(
        [0.8 * np.sin(0.4 * t + 5), np.cos(0.3 * t + 3), 0.5 * np.sin(0.3 * t + 2)], axis=-1
    )
    np.testing.assert_allclose(v, np.broadcast_to(expected, v.shape), rtol=0, atol=1e-14)


def test_constant_and_wind() -> None:
    for kind in ("constant", "wind"):
        v = _compile([{"type": kind, "value": [0.5, -0.25, 0.125]}]).value(TIMES)
        assert np.array_equal(v, np.broadcast_to([0.5, -0.25, 0.125], v.shape))
    v = _compile([{"type": "constant", "value": 0.3}]).value(TIMES)
    assert np.array_equal(v, np.full_like(v, 0.3))


def test_none_is_zero_and_components_add() -> None:
    assert np.array_equal(_compile([{"type": "none"}]).value(TIMES), np.zeros((len(TIMES), 2, 3)))
    both = _compile([{"type": "paper"}, {"type": "wind", "value": [0.5, 0, 0]}]).value(TIMES)
    paper = _compile([{"type": "paper"}]).value(TIMES)
    np.testing.assert_allclose(both - paper, np.broadcast_to([0.5, 0, 0], both.shape), atol=1e-15)


def test_step_before_and_after() -> None:
    arr = _compile([{"type": "step", "time": 2.5, "value": [0.0, 1.0, -2.0]}])
    v = arr.value(TIMES)
    before = TIMES < 2.5
    assert np.array_equal(v[before], np.zeros_like(v[before]))
    assert np.array_equal(v[~before], np.broadcast_to([0.0, 1.0, -2.0], v[~before].shape))
    assert before.sum() == 3 and (~before).sum() == 3  # 2.5 itself counts as "after"


@njit
def _series(bias, sinusoids, steps, env, agent, t, dt, n_sub):  # pragma: no cover
    """The kernel's use: start, then one call per substep; every call's 3 points."""
    width = env.shape[0]
    size = D.series_size(sinusoids) * 3 * width
    w = np.full(size + 9 * width + 5, np.nan)  # the state, 3 points, an untouched tail
    points = np.empty((n_sub, 3, 3, width))
    D.series_start(bias, sinusoids, env, agent, t, dt, w, 0, width)
    for s in range(n_sub):
        D.series_points(sinusoids, steps, env, agent, t, dt, 2 * s, w, 0, size, 3 * width, width)
        for m in range(3):
            for k in range(3):
                for r in range(width):
                    points[s, m, k, r] = w[size + (3 * m + k) * width + r]
    return points, w[size + 9 * width :]


def test_series_matches_channel_value_at_every_point() -> None:
    """The kernel's stage-time series (rotation recurrence, a block of rows at once)
    against the direct sum, each row at its own env's time."""
    specs = [
        {"type": "paper"},
        {"type": "sinusoid", "amplitude": 1.5, "frequency": 40.0, "random_phase": True},
        {"type": "step", "time": 3.0055, "value": [0.25, -1.0, 2.0]},
        {"type": "constant", "value": [0.1, 0.2, -0.3]},
    ]
    arr = _compile(specs, batch=3, n=2)
    t = np.array([2.995, 2.9951, 3.001])  # each spans the step at 3.0055 s
    dt, n_sub = 0.0005, 20
    n = 2 * n_sub + 1
    env = np.array([1, 2, 2, 0, 1])  # rows in any order, one twice
    agent = np.array([1, 0, 1, 0, 1])
    points, tail = _series(arr.bias, arr.sinusoids, arr.steps, env, agent, t, dt, n_sub)
    assert np.all(np.isnan(tail))  # nothing written past the 3 points
    # a substep's last point is the next one's first: the state carries over exactly
    np.testing.assert_array_equal(points[1:, 0], points[:-1, 2])
    series = np.concatenate([points[:, :2].reshape(2 * n_sub, 3, -1), points[-1:, 2]])
    direct = np.stack([arr.value(t + j * dt) for j in range(n)], axis=-1)  # (B, n, 3, points)
    eps = np.finfo(float).eps
    for r, (b, i) in enumerate(zip(env, agent, strict=True)):
        for k in range(3):
            got = series[:, k, r]
            assert got[0] == direct[b, i, k, 0]  # the first point is channel_value's own
            # Both sides round: the recurrence ~2 ulps of the amplitude per point, the
            # direct sum its phase ω·t (ω times an ulp of t).
            amp = np.abs(arr.sinusoids[b, i, :, 0, k]).sum()
            omega = np.abs(arr.sinusoids[b, i, :, 1, k]).max()
            tol = amp * (2 * n * eps + omega * np.spacing(t[b] + n * dt))
            np.testing.assert_allclose(got, direct[b, i, k], rtol=0, atol=tol)


def test_sinusoid_fixed_phase() -> None:
    spec = {"type": "sinusoid", "amplitude": [1.0, 2.0, 0.5], "frequency": 3.0, "phase": [0, 1, 2]}
    v = _compile([spec]).value(TIMES)
    t = TIMES[:, None, None]
    expected = np.array([1.0, 2.0, 0.5]) * np.sin(3.0 * t + np.array([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(v, np.broadcast_to(expected, v.shape), rtol=0, atol=1e-14)


def test_sinusoid_random_phase_is_seeded_and_varies() -> None:
    spec = [{"type": "sinusoid", "amplitude": 1.0, "frequency": 1.0, "random_phase": True}]
    a = _compile(spec, batch=4, n=3, seed=11)
    b = _compile(spec, batch=4, n=3, seed=11)
    c = _compile(spec, batch=4, n=3, seed=12)
    phase = a.sinusoids[:, :, 0, 2]
    assert np.array_equal(phase, b.sinusoids[:, :, 0, 2])
    assert not np.array_equal(phase, c.sinusoids[:, :, 0, 2])
    assert np.all((phase >= 0.0) & (phase < 2 * math.pi))
    assert np.unique(phase).size == phase.size  # differ across envs, agents and axes
    t = np.full(4, 0.0)
    np.testing.assert_allclose(a.value(t), np.sin(phase), atol=1e-15)


def test_gust_stationary_std_and_correlation() -> None:
    sigma, tau, dt = np.array([0.3, 0.1, 0.5]), 2.0, 0.1
    arr = _compile([{"type": "gust", "sigma": sigma.tolist(), "tau": tau}], batch=4, n=4, seed=5)
    rngs = _rngs(6, 4)
    n_steps = 5000  # 500 s per process, 16 processes per axis
    samples = np.empty((n_steps, 4, 4, 3))
    for k in range(n_steps):
        arr.advance_gusts(dt, rngs)
        samples[k] = arr.bias
    std = samples.reshape(n_steps * 16, 3).std(axis=0)
    np.testing.assert_allclose(std, sigma, rtol=0.10)
    # lag-one autocorrelation of an OU process sampled at dt is exp(-dt/tau)
    x = samples / sigma
    lag1 = np.mean(x[1:] * x[:-1]) / np.mean(x * x)
    assert abs(lag1 - math.exp(-dt / tau)) < 0.02
    # the gust is part of the logged value
    np.testing.assert_array_equal(arr.value(np.zeros(4)), arr.bias)


def test_gust_is_reproducible_from_seeds() -> None:
    def run(seed: int) -> np.ndarray:
        arr = _compile([{"type": "gust", "sigma": 0.3, "tau": 2.0}], batch=2, n=2, seed=seed)
        rngs = _rngs(seed + 100, 2)
        for _ in range(50):
            arr.advance_gusts(0.01, rngs)
        return arr.bias.copy()

    assert np.array_equal(run(1), run(1))
    assert not np.array_equal(run(1), run(2))


def test_zero_sigma_gust_stays_zero() -> None:
    arr = _compile([{"type": "gust", "sigma": 0.0, "tau": 1.0}])
    arr.advance_gusts(0.1, _rngs(0, len(TIMES)))
    assert np.array_equal(arr.bias, np.zeros_like(arr.bias))


@pytest.mark.parametrize(
    ("spec", "pattern"),
    [
        ({"type": "tornado"}, r"test\[0\]\.type='tornado' is not one of"),
        ({"value": 1.0}, r"test\[0\]: each disturbance needs a 'type'"),
        ({"type": "wind", "value": 1.0, "speed": 2.0}, r"unknown key\(s\) \['speed'\]"),
        ({"type": "wind"}, r"test\[0\]: type 'wind' needs key 'value'"),
        ({"type": "gust", "sigma": 0.3}, r"needs key 'tau'"),
        ({"type": "step", "value": 1.0}, r"needs key 'time'"),
        ({"type": "sinusoid", "amplitude": 1.0}, r"needs key 'frequency'"),
        ({"type": "gust", "sigma": 0.3, "tau": 0.0}, r"tau > 0"),
        ({"type": "step", "time": -1.0, "value": 1.0}, r"test\[0\]\.time=-1\.0"),
        ({"type": "constant", "value": [1.0, 2.0]}, r"test\[0\]\.value="),
        ({"type": "paper", "amplitude": 1.0}, r"unknown key\(s\) \['amplitude'\]"),
    ],
)
def test_bad_component_errors_name_the_field(spec: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        D.channel_from_specs([spec], channel="position", where="test")


def test_channel_must_be_a_list() -> None:
    with pytest.raises(ValueError, match="expected a list of disturbance tables"):
        D.channel_from_specs({"type": "paper"}, channel="position", where="test")


def test_scenario_disturbance_errors_name_the_path() -> None:
    with pytest.raises(ValueError, match=r"disturbance\.position\[1\]\.type='tornado'"):
        load_scenario("paper", disturbance={"position": [{"type": "paper"}, {"type": "tornado"}]})
    with pytest.raises(ValueError, match=r"disturbance\.attitude_unit='newton'"):
        load_scenario("paper", disturbance={"attitude_unit": "newton"})
    with pytest.raises(ValueError, match=r"disturbance: unknown key\(s\) \['wind'\]"):
        load_scenario("paper", disturbance={"wind": 0.5})
