"""Physics invariants of (2)-(3): equilibria, exact solutions, integrator orders, batching."""

from __future__ import annotations

import numpy as np
import pytest

from quadformation import dynamics, load_scenario, world
from quadformation._types import N_PARAMS, P_ARM, P_J, P_MASS, P_MOMENT, STATE_DIM

G = 9.81


def _params(batch: int = 1, n: int = 1, **vehicle: float) -> np.ndarray:
    """True/nominal parameter table of the paper's vehicle (Table 1, ΔJ included)."""
    sc = load_scenario("paper", vehicle=vehicle)
    prm = world._draw_params(sc, [np.random.default_rng(0)])[:, :1]
    return np.ascontiguousarray(np.broadcast_to(prm, (batch, n, N_PARAMS)))


def _run(x0, thrust, torque, prm, *, h, n_steps, integrator="rk4"):
    return dynamics.integrate_open_loop(
        x0, thrust, torque, prm, gravity=G, step=h, n_steps=n_steps, integrator=integrator
    )


def test_params_are_the_true_table1_values() -> None:
    prm = _params()[0, 0]
    assert prm[P_MASS] == 0.468
    np.testing.assert_allclose(prm[P_J : P_J + 3], [0.0023, 0.0024, 0.0026], rtol=1e-12)


@pytest.mark.parametrize("integrator", sorted(dynamics.INTEGRATORS))
def test_hover_is_an_equilibrium(integrator: str) -> None:
    prm = _params(n=2, mass_error=0.3)
    x0 = np.zeros((1, 2, STATE_DIM))
    x0[0, :, 0:3] = [[1.0, -2.0, 3.0], [-4.0, 5.0, 0.5]]
    thrust = prm[..., P_MASS] * G  # true mass, not nominal
    x = _run(x0, thrust, np.zeros((1, 2, 3)), prm, h=1e-3, n_steps=10_000, integrator=integrator)
    np.testing.assert_allclose(x[..., 0:3], x0[..., 0:3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(x[..., 3:], 0.0, rtol=0, atol=1e-9)


def test_nominal_thrust_with_heavier_true_mass_sinks() -> None:
    """Sanity check that the hover test can fail: m°g with m = 1.3 m° falls."""
    prm = _params(mass_error=0.3)
    x0 = np.zeros((1, 1, STATE_DIM))
    x = _run(x0, np.full((1, 1), 0.468 * G), np.zeros((1, 1, 3)), prm, h=1e-3, n_steps=1000)
    expected = -0.5 * (G - G / 1.3) * 1.0**2
    np.testing.assert_allclose(x[0, 0, 2], expected, rtol=1e-9)


def test_free_fall_closed_form() -> None:
    prm = _params()
    x0 = np.zeros((1, 1, STATE_DIM))
    x0[0, 0, 0:3] = [0.5, -1.0, 100.0]
    x0[0, 0, 3:6] = [0.2, 0.0, 1.5]
    h, n = 1e-3, 3000
    x = _run(x0, np.zeros((1, 1)), np.zeros((1, 1, 3)), prm, h=h, n_steps=n)
    t = n * h
    np.testing.assert_allclose(x[0, 0, 2], 100.0 + 1.5 * t - 0.5 * G * t**2, rtol=0, atol=1e-9)
    np.testing.assert_allclose(x[0, 0, 5], 1.5 - G * t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(x[0, 0, 0:2], [0.5 + 0.2 * t, -1.0], rtol=0, atol=1e-9)


def test_constant_torque_closed_form() -> None:
    """φ(t) = l·τ1·t²/(2 J1), θ likewise, ψ(t) = c·τ3·t²/(2 J3), from (3)."""
    prm = _params()
    tau = np.array([[[0.004, -0.003, 0.01]]])
    h, n = 1e-3, 2000
    x = _run(np.zeros((1, 1, STATE_DIM)), np.zeros((1, 1)), tau, prm, h=h, n_steps=n)
    t = n * h
    p = prm[0, 0]
    gain = np.array([p[P_ARM], p[P_ARM], p[P_MOMENT]]) / p[P_J : P_J + 3]
    np.testing.assert_allclose(x[0, 0, 6:9], gain * tau[0, 0] * t**2 / 2, rtol=0, atol=1e-9)
    np.testing.assert_allclose(x[0, 0, 9:12], gain * tau[0, 0] * t, rtol=0, atol=1e-9)


def _curved(h: float, integrator: str) -> np.ndarray:
    """A smooth curved path: thrust above hover while roll/pitch/yaw accelerate."""
    prm = _params()
    x0 = np.zeros((1, 1, STATE_DIM))
    x0[0, 0, 3:6] = [0.3, -0.2, 0.1]
    x0[0, 0, 9:12] = [0.4, -0.3, 0.2]
    tau = np.array([[[0.006, 0.004, -0.01]]])
    thrust = np.full((1, 1), 1.2 * 0.468 * G)
    n = round(1.0 / h)
    return _run(x0, thrust, tau, prm, h=h, n_steps=n, integrator=integrator)[0, 0]


def _order(integrator: str, steps: list[float]) -> float:
    ref = _curved(1e-4, "rk4")
    err = [np.max(np.abs(_curved(h, integrator) - ref)) for h in steps]
    assert all(e > 0 for e in err)
    return float(np.polyfit(np.log(steps), np.log(err), 1)[0])


def test_rk4_is_fourth_order() -> None:
    slope = _order("rk4", [0.1, 0.05, 0.025, 0.0125])
    assert 3.6 <= slope <= 4.4, slope


def test_semi_implicit_euler_is_first_order() -> None:
    slope = _order("semi_implicit_euler", [0.01, 0.005, 0.0025, 0.00125])
    assert 0.8 <= slope <= 1.2, slope


def _row(state: world.WorldState, k: int) -> world.WorldState:
    """A batch of one holding a copy of env ``k`` of ``state``."""
    sl = slice(k, k + 1)

    def chan(c):
        return type(c)(
            constant=c.constant[sl].copy(),
            bias=c.bias[sl].copy(),
            sinusoids=c.sinusoids[sl].copy(),
            steps=c.steps[sl].copy(),
            gust_sigma=c.gust_sigma.copy(),
            gust_tau=c.gust_tau.copy(),
            gust_state=c.gust_state[:, sl].copy(),
        )

    arrays = {
        name: getattr(state, name)[sl].copy()
        for name in (
            "x",
            "t",
            "ctrl",
            "params",
            "u_real",
            "lumped_position",
            "lumped_attitude",
            "applied",
            "peak",
            "saturated",
            "steps",
        )
    }
    return world.WorldState(pos_dist=chan(state.pos_dist), att_dist=chan(state.att_dist), **arrays)


@pytest.mark.parametrize(
    ("mode", "batch", "derivative"),
    [
        ("acceleration", 5, "none"),
        ("thrust_torque", 5, "none"),
        ("acceleration", world.PARALLEL_BATCH, "none"),
        # "none" and "linear" share a compiled copy of the kernel, Levant has its own
        ("acceleration", 5, "linear"),
        ("acceleration", world.PARALLEL_BATCH, "levant"),
    ],
)
def test_batch_of_one_equals_row_of_batch(mode: str, batch: int, derivative: str) -> None:
    sc = load_scenario("randomized_params", controller={"derivative": derivative})
    rng = np.random.default_rng(3)
    big = world.reset(sc, world.generators(3, batch))
    big.x[..., 3:12] += rng.normal(0.0, 0.1, size=big.x[..., 3:12].shape)
    k = batch - 2
    one = _row(big, k)
    dim = world.COMMAND_DIM[world.MODES[mode]]
    for _ in range(20):
        cmd = rng.uniform(-3.0, 3.0, size=(batch, sc.n_agents, dim))
        if mode == "thrust_torque":
            cmd[..., 0] = sc.vehicle.hover_thrust * (1.0 + 0.2 * cmd[..., 0] / 3.0)
            cmd[..., 1:] *= 1e-3
        world.step(big, sc, cmd, mode=mode)
        world.step(one, sc, np.ascontiguousarray(cmd[k : k + 1]), mode=mode)
    assert not np.array_equal(big.x[0], big.x[k])  # the envs really differ
    for name in ("x", "t", "ctrl", "u_real", "lumped_position", "lumped_attitude", "applied"):
        assert np.array_equal(getattr(big, name)[k], getattr(one, name)[0]), name


def test_bad_integrator_name_raises() -> None:
    prm = _params()
    with pytest.raises(ValueError, match="leapfrog"):
        _run(
            np.zeros((1, 1, STATE_DIM)),
            np.zeros((1, 1)),
            np.zeros((1, 1, 3)),
            prm,
            h=1e-3,
            n_steps=1,
            integrator="leapfrog",
        )
    with pytest.raises(ValueError, match=r"time\.integrator='leapfrog'"):
        load_scenario("paper", time={"integrator": "leapfrog"})


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match="state has shape"):
        _run(np.zeros((1, 12)), np.zeros(1), np.zeros((1, 3)), _params()[0], h=1e-3, n_steps=1)
    with pytest.raises(ValueError, match="params has shape"):
        _run(
            np.zeros((1, 2, 12)),
            np.zeros((1, 2)),
            np.zeros((1, 2, 3)),
            _params(),
            h=1e-3,
            n_steps=1,
        )
