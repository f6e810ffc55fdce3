"""The map between normalised actions and physical commands."""

from __future__ import annotations

import numpy as np
import pytest

from quadformation import load_scenario
from quadformation.task.actions import ActionScale


@pytest.mark.parametrize("mode", ["acceleration", "thrust_torque"])
@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int8])
def test_to_physical_is_the_affine_map_and_to_normalized_inverts_it(mode: str, dtype) -> None:
    scale = ActionScale.for_scenario(load_scenario("paper"), mode)
    a = np.random.default_rng(0).uniform(-1.0, 1.0, (5, 3, scale.dim)).astype(dtype)
    expected = scale.offset + scale.scale * a.astype(np.float64)  # the numpy expression
    got = scale.to_physical(a)
    assert got.dtype == np.float64 and got.shape == a.shape
    np.testing.assert_array_equal(got, expected)  # the same rounding
    np.testing.assert_array_equal(scale.to_physical(a[:, ::2]), expected[:, ::2])  # strided
    np.testing.assert_array_equal(scale.to_physical(a[0, 0]), expected[0, 0])  # one agent
    np.testing.assert_allclose(scale.to_normalized(got), a, rtol=0, atol=1e-15)


def test_thrust_torque_maps_the_box_onto_the_actuator_limits() -> None:
    sc = load_scenario("paper")
    scale = ActionScale.for_scenario(sc, "thrust_torque")
    lo, hi = scale.to_physical(np.array([[-1.0, -1.0, 0.0, 1.0], [1.0, 1.0, 0.0, -1.0]]))
    assert lo[0] == pytest.approx(sc.actuator.thrust_min) and hi[0] == pytest.approx(sc.thrust_max)
    assert lo[1] == -sc.actuator.torque_max[0] and lo[3] == sc.actuator.torque_max[2]


@pytest.mark.parametrize("shape", [(), (3,), (2, 3, 1), (2, 3, 5)])
def test_to_physical_rejects_a_last_axis_of_the_wrong_size(shape: tuple[int, ...]) -> None:
    scale = ActionScale.for_scenario(load_scenario("paper"), "thrust_torque")
    with pytest.raises(ValueError, match=r"actions have shape .*; expected \(\.\.\., 4\)"):
        scale.to_physical(np.zeros(shape))
