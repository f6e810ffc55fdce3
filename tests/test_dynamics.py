"""Physics invariants of (2)-(3): equilibria, exact solutions, integrator orders, batching."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from quadformation import load_scenario
from quadformation._types import N_PARAMS, P_ARM, P_J, P_MASS, P_MOMENT, STATE_DIM
from quadformation.sim import dynamics, world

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


@njit(error_model="numpy")
def _one_substep(x, wu, d, h, near, out, turns):  # pragma: no cover - compiled
    for i in range(x.shape[0]):
        y = (x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5],
             x[i, 6], x[i, 7], x[i, 8], x[i, 9], x[i, 10], x[i, 11])  # fmt: skip
        u = (wu[i, 0], wu[i, 1], wu[i, 2])
        dd = (d[i, 0], d[i, 1], d[i, 2], d[i, 3], d[i, 4], d[i, 5])
        axis = dynamics.thrust_direction(y[6], y[7], y[8])
        y = dynamics.substep(y, axis, 12.0, u, dd, dd, dd, G, h, dynamics.RK4, near)
        for k in range(12):
            out[i, k] = y[k]
        t = dynamics.stage_turns(
            (x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5],
             x[i, 6], x[i, 7], x[i, 8], x[i, 9], x[i, 10], x[i, 11]), u, dd, dd, h,
        )  # fmt: skip
        for k in range(3):
            turns[i, k] = t[k]


def _substeps(rate: float, near: bool, n: int = 20_000) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(5)
    x = rng.uniform(-1.0, 1.0, (n, STATE_DIM))
    x[:, 6:9] = rng.uniform(-3.0, 3.0, (n, 3))
    x[:, 9:12] = rng.uniform(-rate, rate, (n, 3))
    wu = rng.uniform(-200.0, 200.0, (n, 3))
    d = rng.uniform(-20.0, 20.0, (n, 6))
    out, turns = np.empty((n, STATE_DIM)), np.empty((n, 3))
    _one_substep(x, wu, d, 1e-3, near, out, turns)
    return x, wu, d, out, turns


def test_stage_turns_bound_the_turns_of_rk4s_stages() -> None:
    x, wu, d, _, turns = _substeps(rate=80.0, near=False)
    h, w, a = 1e-3, x[:, 9:12], wu + d[:, 3:6]  # d is the same at every stage here
    w2 = w + 0.5 * h * a
    w3 = w2  # Φ̇ + (h/2)·α at the second and third stage: α is the same at t and t + h/2 here
    stages = np.stack([0.5 * h * w, 0.5 * h * w2, h * w3])  # each stage angle minus y's
    assert np.all(np.abs(stages).max(axis=0) <= turns * (1 + 1e-12))
    assert (turns <= 0.0625).mean() > 0.5 and (turns > 0.0625).any()  # both kinds met


def test_small_turns_give_the_same_substep_to_rounding() -> None:
    """near=True (the stages' trigonometry by _vmath.turned) against near=False (sincos),
    for states whose turns are within SMALL_TURN, and a measurable gap past it."""
    _, _, _, exact, turns = _substeps(rate=40.0, near=False)
    _, _, _, near, _ = _substeps(rate=40.0, near=True)
    small = (turns <= 0.0625).all(axis=1)
    assert small.mean() > 0.99
    gap = np.abs(near - exact)[small]
    assert gap.max() <= 4e-15 and gap.max() > 0  # two routes, the same result
    _, _, _, exact, turns = _substeps(rate=3000.0, near=False)  # turns up to 3 rad
    _, _, _, near, _ = _substeps(rate=3000.0, near=True)
    big = (turns > 1.0).any(axis=1)
    assert np.abs(near - exact)[big].max() > 1e-8  # why the kernel checks the turns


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


def test_a_fast_spin_takes_sincos_and_leaves_the_other_rows_of_its_block_alone() -> None:
    """One agent rolling at 3000 rad/s (3 rad per substep, far past SMALL_TURN) in a
    threaded batch: its row gives what RK4 with sincos gives (the open-loop
    integrator, the same bit for bit without disturbances), and every env, the
    spinning one included, steps exactly as it does alone."""
    sc = load_scenario("paper", disturbance={"position": [], "attitude": []})
    batch = world.PARALLEL_BATCH + 16
    big = world.reset(sc, world.generators(0, batch))
    rng = np.random.default_rng(7)
    # Turning rows everywhere, so that the turned and the sincos route differ in
    # their last bits (at rest both give the start's sine exactly).
    big.x[..., 9:12] = rng.uniform(-2.0, 2.0, big.x[..., 9:12].shape)
    big.x[1, 0, 9:12] = (3000.0, 0.0, 0.0)
    x0 = big.x.copy()
    alone = [_row(big, k) for k in (0, 1, 2)]  # env 0's rows share a block with env 1's
    cmd = np.zeros((batch, sc.n_agents, 4))
    cmd[..., 0] = sc.vehicle.hover_thrust
    cmd[..., 1:] = rng.uniform(-1e-3, 1e-3, cmd[..., 1:].shape)
    cmd[1, 0, 1:] = 0.0  # the spinning agent: no torque, as the open-loop reference
    world.step(big, sc, cmd, mode="thrust_torque")
    one_agent = (slice(1, 2), slice(0, 1))
    ref = _run(
        x0[one_agent].copy(),
        cmd[one_agent][..., 0].copy(),
        cmd[one_agent][..., 1:].copy(),
        big.params[one_agent].copy(),
        h=sc.time.physics_step,
        n_steps=sc.time.substeps,
    )
    assert np.array_equal(big.x[1, 0], ref[0, 0])
    for k, one in zip((0, 1, 2), alone, strict=True):
        world.step(one, sc, np.ascontiguousarray(cmd[k : k + 1]), mode="thrust_torque")
        assert np.array_equal(big.x[k], one.x[0]), k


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
