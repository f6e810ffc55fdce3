"""The batched world: seeded resets, logged disturbances, saturation, partial resets."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from quadformation import load_scenario
from quadformation._types import P_J, P_MASS
from quadformation.control import laws
from quadformation.sim import world

ARRAYS = ("x", "t", "ctrl", "params", "u_real", "lumped_position", "lumped_attitude", "applied")
CHANNEL = ("constant", "bias", "sinusoids", "steps", "gust_state")
GUST = [{"type": "paper"}, {"type": "gust", "sigma": 0.3, "tau": 2.0}]


def _randomised():
    sc = load_scenario("randomized_params")
    return sc.replace(disturbance={"position": [*sc.spec["disturbance"]["position"], GUST[1]]})


def _snapshot(s: world.WorldState) -> dict[str, np.ndarray]:
    out = {k: np.array(getattr(s, k)) for k in (*ARRAYS, "peak", "saturated", "steps")}
    for ch in ("pos_dist", "att_dist"):
        for k in CHANNEL:
            out[f"{ch}.{k}"] = np.array(getattr(getattr(s, ch), k))
    return out


def _row(snap: dict[str, np.ndarray], r: int) -> dict[str, np.ndarray]:
    """Env row ``r`` of a snapshot (gust states are (G, B, n, 3))."""
    return {k: v[:, r] if k.endswith("gust_state") else v[r] for k, v in snap.items()}


def _diff(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> list[str]:
    """Names of the arrays that are not bit-for-bit equal."""
    return [k for k in a if not np.array_equal(a[k], b[k])]


def test_reset_is_deterministic_per_seed() -> None:
    sc = _randomised()
    a = _snapshot(world.reset(sc, world.generators(17, 6)))
    b = _snapshot(world.reset(sc, world.generators(17, 6)))
    c = _snapshot(world.reset(sc, world.generators(18, 6)))
    assert _diff(a, b) == []
    assert {"x", "params", "pos_dist.sinusoids", "pos_dist.gust_state"} <= set(_diff(a, c))


def test_randomisation_differs_across_envs_and_reproduces_per_env() -> None:
    sc = _randomised()
    batch = world.reset(sc, world.generators(40, 5))
    pos = batch.x[..., 0:3]
    lo, hi = (np.asarray(r) for r in sc.initial.region)
    assert np.all((pos >= lo) & (pos <= hi))
    for k in range(1, 5):
        assert not np.array_equal(pos[0], pos[k])
        assert not np.array_equal(batch.params[0, :, P_MASS], batch.params[k, :, P_MASS])
        assert not np.array_equal(batch.pos_dist.sinusoids[0], batch.pos_dist.sinusoids[k])
    mass_ratio = batch.params[..., P_MASS] / sc.vehicle.mass
    assert np.all((mass_ratio >= 0.8) & (mass_ratio <= 1.2))
    assert np.unique(mass_ratio).size == mass_ratio.size
    # env k of the batch is the single env reset with seed 40 + k
    single = _snapshot(world.reset(sc, world.generators(43, 1)))
    assert _diff(_row(_snapshot(batch), 3), _row(single, 0)) == []


def _table1_attitude(t: np.ndarray) -> np.ndarray:
    return np.stack([0.8 * np.sin(0.4 * t + 5), np.cos(0.3 * t + 3), 0.5 * np.sin(0.3 * t + 2)], -1)


def _table1_attitude_integral(t: np.ndarray) -> np.ndarray:
    """∫_0^t of Table 1's attitude disturbances."""
    return np.stack(
        [
            -0.8 / 0.4 * (np.cos(0.4 * t + 5) - np.cos(5)),
            (np.sin(0.3 * t + 3) - np.sin(3)) / 0.3,
            -0.5 / 0.3 * (np.cos(0.3 * t + 2) - np.cos(2)),
        ],
        -1,
    )


@pytest.mark.parametrize("unit", ["angular_acceleration", "torque"])
def test_lumped_attitude_is_the_applied_table1_disturbance(unit: str) -> None:
    sc = load_scenario(
        "paper",
        vehicle={"inertia_error": 0.0},
        disturbance={"attitude_unit": unit, "position": []},
    )
    s = world.reset(sc, world.generators(0, 2))
    j = s.params[0, 0, P_J : P_J + 3]
    scale = 1.0 / j if unit == "torque" else 1.0
    cmd = world.hover_command(sc, 2, "thrust_torque")
    h = sc.time.physics_step
    for _ in range(50):
        world.step(s, sc, cmd, mode="thrust_torque")
        t_last = s.t - h  # start of the last substep
        expected = scale * _table1_attitude(t_last)
        np.testing.assert_allclose(
            s.lumped_attitude, np.broadcast_to(expected[:, None], (2, 3, 3)), rtol=0, atol=1e-12
        )
    # ... and it is what the plant integrated: Φ̇(t) = ∫ d dt with τ = 0
    rates = scale * _table1_attitude_integral(s.t)
    np.testing.assert_allclose(
        s.x[..., 9:12], np.broadcast_to(rates[:, None], (2, 3, 3)), rtol=0, atol=1e-9
    )
    assert np.all(s.applied[..., 1:] == 0.0)


def test_lumped_attitude_includes_the_inertia_mismatch() -> None:
    """(29): d' = (l/J − l°/J°)·τ + d with Table 1's ΔJ ≠ 0."""
    sc = load_scenario("paper")
    s = world.reset(sc, world.generators(0, 1))
    cmd = world.hover_command(sc, 1, "thrust_torque")
    cmd[..., 1:] = [1e-3, -2e-3, 5e-4]
    world.step(s, sc, cmd, mode="thrust_torque")
    v = sc.vehicle
    arm = np.array([v.arm_length, v.arm_length, v.moment_factor])
    j_true = np.asarray(v.inertia) + np.asarray(v.inertia_error)
    gap = (arm / j_true - arm / np.asarray(v.inertia)) * cmd[0, 0, 1:]
    expected = gap + _table1_attitude(s.t - sc.time.physics_step)[0]
    np.testing.assert_allclose(s.lumped_attitude[0], np.tile(expected, (3, 1)), atol=1e-12)
    assert np.all(np.abs(gap) > 1e-4)  # the mismatch term is really exercised


def test_saturation_clips_to_the_limits_and_flags() -> None:
    sc = load_scenario("saturation")
    t_max = sc.thrust_max
    assert t_max == 2.0 * sc.vehicle.mass * sc.vehicle.gravity
    s = world.reset(sc, world.generators(0, 1))
    cmd = np.zeros((1, 3, 4))
    cmd[0, 0] = [3.0 * sc.vehicle.hover_thrust, 0.0, 0.0, 0.0]  # thrust above T_max
    cmd[0, 1] = [sc.vehicle.hover_thrust, 2.0, -3.0, 0.5]  # torque beyond ±1
    cmd[0, 2] = [1.5 * sc.vehicle.hover_thrust, 0.1, -0.2, 0.3]  # within limits
    world.step(s, sc, cmd, mode="thrust_torque")
    assert s.saturated[0].tolist() == [True, True, False]
    assert s.applied[0, 0, 0] == t_max
    assert np.array_equal(s.applied[0, 1], [sc.vehicle.hover_thrust, 1.0, -1.0, 0.5])
    assert np.array_equal(s.applied[0, 2], cmd[0, 2])
    assert s.peak[0, 0, 0] == t_max and s.peak[0, 1, 1] == 1.0
    cmd[0, 2, 0] = -1.0  # below thrust_min = 0
    world.step(s, sc, cmd, mode="thrust_torque")
    assert s.saturated[0, 2] and s.applied[0, 2, 0] == 0.0


def test_unenforced_limits_pass_the_command_through() -> None:
    sc = load_scenario("saturation", actuator={"enforce": False})
    s = world.reset(sc, world.generators(0, 1))
    cmd = np.zeros((1, 3, 4))
    cmd[0, :] = [3.0 * sc.vehicle.hover_thrust, 2.0, -3.0, 0.5]
    world.step(s, sc, cmd, mode="thrust_torque")
    assert not s.saturated.any()
    assert np.array_equal(s.applied[0], cmd[0])


def test_saturation_in_acceleration_mode() -> None:
    sc = load_scenario("saturation")
    s = world.reset(sc, world.generators(0, 1))
    cmd = np.zeros((1, 3, 3))
    cmd[0, 0, 2] = 30.0  # T_d = m°(g + 30) > 2 m°g
    world.step(s, sc, cmd, mode="acceleration")
    assert s.saturated[0, 0]
    assert s.applied[0, 0, 0] == sc.thrust_max
    assert s.peak[0, 0, 0] <= sc.thrust_max


def test_reset_rows_resets_only_the_given_rows() -> None:
    sc = _randomised()
    rngs = world.generators(3, 4)
    s = world.reset(sc, rngs)
    twin_rngs = world.generators(3, 4)
    twin = world.reset(sc, twin_rngs)
    cmd_rng = np.random.default_rng(9)
    cmds = [cmd_rng.uniform(-2, 2, size=(4, 3, 3)) for _ in range(20)]
    for cmd in cmds[:10]:
        world.step(s, sc, cmd, rngs=rngs)
        world.step(twin, sc, cmd, rngs=twin_rngs)
    before = _snapshot(s)
    rows = np.array([1, 3])
    expected = _snapshot(world.reset(sc, [copy.deepcopy(rngs[r]) for r in rows]))
    world.reset_rows(s, sc, rows, rngs)
    after = _snapshot(s)
    for keep in (0, 2):
        assert _diff(_row(before, keep), _row(after, keep)) == [], keep
    for k, r in enumerate(rows):
        assert _diff(_row(after, r), _row(expected, k)) == [], r
        assert after["t"][r] == 0.0 and after["steps"][r] == 0
    # untouched rows keep evolving exactly as in a run that was never reset
    for cmd in cmds[10:]:
        world.step(s, sc, cmd, rngs=rngs)
        world.step(twin, sc, cmd, rngs=twin_rngs)
    for keep in (0, 2):
        assert _diff(_row(_snapshot(s), keep), _row(_snapshot(twin), keep)) == [], keep


def test_team_errors_vanish_in_formation_on_the_reference() -> None:
    sc = load_scenario("paper")
    s = world.reset(sc, world.generators(0, 2))
    s.t[:] = [0.0, 3.7]
    pd, _, _ = sc.reference(s.t)
    s.x[..., 0:3] = pd[:, None, :] + sc.offsets - sc.offsets.mean(axis=0)
    e_f, e_c = world.team_errors(s, sc)
    np.testing.assert_allclose(e_f, 0.0, atol=1e-12)
    np.testing.assert_allclose(e_c, 0.0, atol=1e-12)
    s.x[:, 0, 0] += 0.3
    e_f, e_c = world.team_errors(s, sc)
    np.testing.assert_allclose(e_c, 0.1, atol=1e-12)
    assert np.all(e_f > 0.2)


@pytest.mark.parametrize(
    ("limit_deg", "expected"), [(20.0, 2), (29.0, 2), (31.0, 0), (180.0, 0), (360.0, 0)]
)
def test_tilt_crash_compares_the_tilt_with_the_limit(limit_deg: float, expected: int) -> None:
    """One agent rolled 30° (tilt acos(cφ·cθ) = 30°): code 2 exactly when the limit is below."""
    sc = load_scenario("paper")
    sc = sc.replace(termination={"tilt_limit_deg": limit_deg})
    s = world.reset(sc, world.generators(0, 1))
    pd, _, _ = sc.reference(s.t)
    s.x[..., 0:3] = pd[:, None, :] + sc.offsets - sc.offsets.mean(axis=0)
    s.x[0, 1, 6] = np.deg2rad(30.0)
    _, _, reason = world.assess(s, sc)
    assert reason[0] == expected


def test_lumped_position_is_disturbance_plus_mass_gap() -> None:
    """The logged δ of (20): δ(t) + T·(1/m − 1/m°)·n̂, with a wind and a 30 % mass error."""
    wind = [0.5, -0.2, 0.1]
    sc = load_scenario(
        "mass_error", disturbance={"position": [{"type": "wind", "value": wind}], "attitude": []}
    )
    s = world.reset(sc, world.generators(0, 1))
    cmd = world.hover_command(sc, 1, "thrust_torque")  # m°g, level: n̂ = e_z
    world.step(s, sc, cmd, mode="thrust_torque")
    m_nom = sc.vehicle.mass
    gap = sc.vehicle.hover_thrust * (1.0 / (1.3 * m_nom) - 1.0 / m_nom)
    expected = np.array(wind) + np.array([0.0, 0.0, gap])
    np.testing.assert_allclose(s.lumped_position[0], np.tile(expected, (3, 1)), atol=1e-12)
    # the plant sees the same: v̇ = T/m·n̂ − g + δ = u(m°) + lumped δ, with u(m°) = 0 here
    np.testing.assert_allclose(s.x[0, :, 3:6], np.tile(expected * s.t[0], (3, 1)), atol=1e-12)


def test_each_mode_and_levant_have_their_own_compiled_kernel() -> None:
    gains = load_scenario("paper").gains.attitude_array()
    kernels = {}
    for mode in world.MODES:
        for name, code in laws.DERIVATIVE_SOURCES.items():
            g = gains.copy()
            g[6] = code
            kernels[mode, name] = tuple(world.step_kernel(mode, g, th) for th in (False, True))
            # the mode and Levant or not are compile-time constants; both kernels
            # share one block copy
            scope = world.block_kernel(mode, g).py_func.__globals__
            assert scope["_MODE"] == world.MODES[mode]
            assert scope["_LEVANT"] is (mode == "acceleration" and code == laws.DERIV_LEVANT)
    assert kernels["acceleration", "none"] == kernels["acceleration", "linear"]
    for mode in ("acceleration_ideal", "thrust_torque"):  # no differentiator runs
        assert len({kernels[mode, name] for name in laws.DERIVATIVE_SOURCES}) == 1
    # 4 copies (3 modes, Levant in acceleration mode), each serial and threaded
    assert len({k for pair in kernels.values() for k in pair}) == 8
    with pytest.raises(ValueError, match=r"mode='torque' is not one of \['acceleration'"):
        world.step_kernel("torque", gains, False)
    gains[6] = 7.0
    with pytest.raises(ValueError, match=r"gains\[6\] \(derivative source code\) is 7\.0; exp"):
        world.step_kernel("acceleration", gains, threaded=False)


def test_step_without_generators_refuses_a_scenario_with_gusts() -> None:
    sc = load_scenario("paper_gusts")
    s = world.reset(sc, world.generators(0, 1))
    gusts = s.pos_dist.gust_state.copy()
    cmd = np.zeros((1, sc.n_agents, 3))
    with pytest.raises(ValueError, match="this scenario has gusts: pass rngs"):
        world.step(s, sc, cmd)
    np.testing.assert_array_equal(s.pos_dist.gust_state, gusts)
    assert s.steps[0] == 0  # nothing moved
    world.step(s, sc, cmd, rngs=world.generators(0, 1))
    assert not np.array_equal(s.pos_dist.gust_state, gusts)


def test_the_ideal_inner_loop_has_no_tilt_crash() -> None:
    from quadformation.envs.core import build_core

    sc = load_scenario("paper")
    for inner_loop, code in (("finite_time", 2), ("ideal", 0)):
        core = build_core(sc, 1, inner_loop=inner_loop)
        core.reset(seed=0)
        core.state.x[0, 1, 6] = np.deg2rad(89.0)  # rolled past the 85° limit
        assert core.crash_code()[0] == code, inner_loop
    s = world.reset(sc, world.generators(0, 1))
    s.x[0, 1, 7] = np.deg2rad(120.0)
    assert world.assess(s, sc)[2][0] == 2
    assert world.assess(s, sc, check_tilt=False)[2][0] == 0


def test_simulate_takes_the_action_box() -> None:
    import quadformation as qf

    far = {"initial": {"positions": [[-60.0, 50.0, 0.0], [40.0, -40.0, 0.0], [20.0, 30.0, 0.0]]}}
    sc = load_scenario("paper", **far)
    small = qf.simulate(sc, duration=0.05)
    big = qf.simulate(sc, duration=0.05, acceleration_scale=400.0)
    assert big.config["acceleration_scale"] == 400.0
    # At 40 m/s² per axis the expert's first command is clipped; at 400 it is not.
    assert small.metrics()["action_clipped_fraction"] > 0
    assert big.metrics()["action_clipped_fraction"] == 0
