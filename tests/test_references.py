from __future__ import annotations

import numpy as np
import pytest

from quadformation.scenario import references as R

REFS = [
    R.Helix(),
    R.Helix(radius=2.0, omega=-0.7, climb_rate=-0.1, center=(1, 2, 3)),
    R.Hover(point=(1, 2, 3)),
    R.Circle(radius=3.0, omega=0.4, center=(0, 1, 2)),
    R.FigureEight(),
    R.Line(start=(1, 0, 2), velocity=(0.5, -1, 0.2)),
]


@pytest.mark.parametrize("ref", REFS, ids=lambda r: type(r).__name__)
def test_derivatives_match_finite_differences(ref: R.Reference) -> None:
    t = np.linspace(-3.0, 20.0, 41)
    h = 1e-4
    p_plus, v_plus, _ = ref(t + h)
    p_minus, v_minus, _ = ref(t - h)
    _, v, a = ref(t)
    # Central differences have O(h^2) truncation and O(eps/h) rounding error.
    np.testing.assert_allclose((p_plus - p_minus) / (2 * h), v, atol=1e-6)
    np.testing.assert_allclose((v_plus - v_minus) / (2 * h), a, atol=1e-6)


def test_helix_paper_values() -> None:
    p, v, a = R.Helix()(0.0)
    np.testing.assert_allclose(p, [0.0, 5.0, 0.0])
    np.testing.assert_allclose(v, [1.0, 0.0, 0.5])
    np.testing.assert_allclose(a, [0.0, -0.2, 0.0])
    p, _, _ = R.Helix()(np.pi / 0.4)  # quarter turn: x = 5 sin, y = 5 cos
    np.testing.assert_allclose(p[:2], [5.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("ref", REFS, ids=lambda r: type(r).__name__)
def test_vectorised_shapes(ref: R.Reference) -> None:
    for t in (np.arange(7.0), np.zeros((2, 4)), 1.5):
        out = ref.evaluate(t)
        shape = (*np.shape(t), 3)
        for arr in out:
            assert arr.shape == shape and arr.dtype == np.float64
    p_batch, _, _ = ref(np.array([0.5, 2.0]))
    np.testing.assert_array_equal(p_batch[1], ref(2.0)[0])


def test_callable_reference() -> None:
    def fn(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = np.zeros((*t.shape, 3))
        return z + t[..., None], z + 1.0, z

    ref = R.Callable(fn)
    p, v, _ = ref(np.array([1.0, 2.0, 3.0]))
    assert p.shape == (3, 3) and p[2, 0] == 3.0 and v[0, 1] == 1.0


def test_callable_validation() -> None:
    with pytest.raises(ValueError, match=r"position of shape \(3,\) for t of shape \(2,\)"):
        R.Callable(lambda t: (np.zeros(3), np.zeros(3), np.zeros(3)))
    with pytest.raises(TypeError, match="tuple"):
        R.Callable(lambda t: np.zeros((*np.shape(t), 3)))
    with pytest.raises(TypeError, match="callable"):
        R.Callable(3)  # type: ignore[arg-type]


def test_parameter_validation() -> None:
    with pytest.raises(ValueError, match="radius = -1"):
        R.Helix(radius=-1.0)
    with pytest.raises(ValueError, match="center"):
        R.Circle(1.0, 1.0, center=(0.0, 0.0))
    with pytest.raises(ValueError, match="omega = nan"):
        R.FigureEight(omega=float("nan"))
    with pytest.raises(ValueError, match="non-finite"):
        R.Hover()(np.array([0.0, np.inf]))


def test_make() -> None:
    assert R.REFERENCES == ("helix", "hover", "circle", "figure_eight", "line")
    assert R.make("helix") == R.Helix()
    assert R.make("circle", radius=2.0, omega=1.0).radius == 2.0
    with pytest.raises(ValueError, match=r"unknown reference 'spiral'.*'helix'"):
        R.make("spiral")
    with pytest.raises(TypeError, match=r"\['speed'\].*'velocity'"):
        R.make("line", speed=1.0)
