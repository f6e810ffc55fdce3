"""Property tests: random valid scenarios under bounded commands keep the state finite."""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadformation import Scenario
from quadformation.sim import world

SETTINGS = settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
U_MAX = 20.0  # m/s², bound on the random virtual controls
HORIZON = 2.0  # s

radii = st.floats(0.5, 4.0)
points = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(0, 5)).map(list)


@st.composite
def scenarios(draw: st.DrawFn) -> dict[str, Any]:
    n = draw(st.integers(1, 6))
    kinds = ["chain", "star", "complete"] + (["ring"] if n >= 3 else [])
    topology: dict[str, Any] = {"kind": draw(st.sampled_from(kinds))}
    if topology["kind"] in ("chain", "ring", "star"):
        topology["directed"] = draw(st.booleans())
    shapes = [
        st.fixed_dictionaries({"kind": st.just("line"), "spacing": radii}),
        st.fixed_dictionaries({"kind": st.just("grid"), "spacing": radii}),
        st.fixed_dictionaries(
            {"kind": st.just("wedge"), "spacing": radii, "angle_deg": st.floats(10, 180)}
        ),
    ]
    if n >= 2:  # a polygon or circle needs two agents
        shapes += [
            st.fixed_dictionaries({"kind": st.just("polygon"), "radius": radii}),
            st.fixed_dictionaries(
                {"kind": st.just("tilted_circle"), "radius": radii, "tilt_deg": st.floats(0, 80)}
            ),
        ]
    formation = draw(st.one_of(shapes))
    reference = draw(
        st.one_of(
            st.just({"kind": "helix"}),
            st.fixed_dictionaries({"kind": st.just("hover"), "point": points}),
            st.fixed_dictionaries(
                {"kind": st.just("circle"), "radius": radii, "omega": st.floats(0.05, 1.0)}
            ),
            st.fixed_dictionaries({"kind": st.just("figure_eight"), "amplitude": radii}),
        )
    )
    lo = draw(points)
    size = draw(st.tuples(*[st.floats(0.0, 6.0)] * 3))
    return {
        "name": "hypothesis",
        "n_agents": n,
        "time": {
            "duration": HORIZON,
            "integrator": draw(st.sampled_from(["rk4", "semi_implicit_euler"])),
        },
        "topology": topology,
        "formation": formation,
        "reference": reference,
        "vehicle": {"mass_error": draw(st.floats(-0.3, 0.5))},
        "actuator": {"enforce": draw(st.booleans())},
        "initial": {"region": [lo, [a + b for a, b in zip(lo, size, strict=True)]]},
        "disturbance": {
            "attitude_unit": draw(st.sampled_from(["angular_acceleration", "torque"])),
            "position": [{"type": "paper"}, {"type": "gust", "sigma": 0.3, "tau": 2.0}],
            "attitude": [{"type": "paper"}],
        },
    }


def _run(spec: dict[str, Any], mode: str, seed: int, batch: int = 2) -> world.WorldState:
    sc = Scenario.from_dict(spec)
    rngs = world.generators(seed, batch)
    s = world.reset(sc, rngs)
    cmd_rng = np.random.default_rng(seed)
    hover = world.hover_command(sc, batch, mode)
    for _ in range(sc.time.max_cycles):
        if mode == "thrust_torque":
            # Thrust from 0 to 3x hover and torques up to ±0.1 N·m: past the limits
            # of test_enforced_limits_are_never_exceeded (2x hover, 0.05 N·m).
            cmd = hover.copy()
            cmd[..., 0] *= cmd_rng.uniform(0.0, 3.0, size=(batch, sc.n_agents))
            cmd[..., 1:] = cmd_rng.uniform(-0.1, 0.1, size=(batch, sc.n_agents, 3))
        else:
            cmd = cmd_rng.uniform(-U_MAX, U_MAX, size=(batch, sc.n_agents, 3))
        world.step(s, sc, cmd, mode=mode, rngs=rngs)
    return s


@SETTINGS
@given(
    spec=scenarios(),
    mode=st.sampled_from(["acceleration", "acceleration_ideal", "thrust_torque"]),
    seed=st.integers(0, 2**16),
)
def test_bounded_commands_keep_the_state_finite(spec: dict[str, Any], mode: str, seed: int) -> None:
    s = _run(spec, mode, seed)
    np.testing.assert_allclose(s.t, HORIZON, rtol=1e-12)
    for name in ("x", "ctrl", "u_real", "lumped_position", "lumped_attitude", "applied", "peak"):
        assert np.all(np.isfinite(getattr(s, name))), name


@SETTINGS
@given(
    spec=scenarios(),
    mode=st.sampled_from(["acceleration", "thrust_torque"]),
    seed=st.integers(0, 2**16),
)
def test_enforced_limits_are_never_exceeded(spec: dict[str, Any], mode: str, seed: int) -> None:
    spec["actuator"] = {"enforce": True, "thrust_max_ratio": 2.0, "torque_max": 0.05}
    s = _run(spec, mode, seed)
    sc = Scenario.from_dict(spec)
    assert np.all(s.peak[..., 0] <= sc.thrust_max)
    assert np.all(s.peak[..., 1] <= 0.05)
    assert np.all(s.applied[..., 0] >= 0.0)
