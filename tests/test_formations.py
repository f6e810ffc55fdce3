from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from quadformation.scenario import formations as F


def _pairwise(x: np.ndarray) -> list[float]:
    return [float(np.linalg.norm(a - b)) for a, b in itertools.combinations(x, 2)]


def test_paper_triangle() -> None:
    d = F.paper_triangle()
    assert d.shape == (3, 3) and d.dtype == np.float64
    np.testing.assert_array_equal(d[0], [0.0, 1.0, 0.0])
    np.testing.assert_allclose(_pairwise(d), [math.sqrt(3.0)] * 3, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(d[1], [math.cos(math.radians(210)), -0.5, 0], atol=1e-15)
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=1e-15)


@pytest.mark.parametrize("n", [2, 3, 5, 12])
def test_polygon(n: int) -> None:
    d = F.polygon(n, radius=2.0)
    assert d.shape == (n, 3)
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 2.0)
    np.testing.assert_allclose(d[0], [0.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(F.polygon(3), F.paper_triangle(), atol=1e-12)


def test_line() -> None:
    d = F.line(4, spacing=2.0, axis=(0, 3, 0))
    np.testing.assert_allclose(d[:, 1], [-3, -1, 1, 3])
    np.testing.assert_array_equal(d[:, [0, 2]], 0.0)
    np.testing.assert_array_equal(F.line(1), [[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="axis"):
        F.line(3, axis=(0, 0, 0))


def test_grid() -> None:
    d = F.grid(9, spacing=1.5)
    assert d.shape == (9, 3)
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=1e-12)
    assert len(np.unique(d[:, 0])) == 3 and len(np.unique(d[:, 1])) == 3
    assert min(_pairwise(d)) == pytest.approx(1.5)
    d = F.grid(5, columns=5)
    np.testing.assert_allclose(d[:, 1], 0.0)
    assert F.grid(10).shape == (10, 3)
    assert len(np.unique(F.grid(10)[:, 0])) == 4


def test_wedge() -> None:
    d = F.wedge(5, spacing=1.0, angle_deg=90.0)
    assert d.shape == (5, 3)
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=1e-12)
    # Apex is agent 0 and leads in +x; both arms trail behind it.
    assert np.all(d[1:, 0] < d[0, 0])
    assert d[1, 1] > d[0, 1] > d[2, 1]
    np.testing.assert_allclose(np.linalg.norm(d[1] - d[0]), 1.0)
    np.testing.assert_allclose(np.linalg.norm(d[3] - d[0]), 2.0)
    with pytest.raises(ValueError, match="angle_deg"):
        F.wedge(3, angle_deg=0.0)


def test_tilted_circle() -> None:
    d = F.tilted_circle(6, radius=2.0, tilt_deg=30.0)
    assert np.abs(d[:, 2]).max() == pytest.approx(1.0)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 2.0)
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=1e-12)


def test_from_array_and_centered() -> None:
    raw = [[1.0, 1.0, 0.0], [3.0, 1.0, 0.0]]
    d = F.from_array(raw, 2)
    np.testing.assert_array_equal(d, raw)  # not re-centred
    np.testing.assert_array_equal(F.centered(d), [[-1.0, 0, 0], [1.0, 0, 0]])
    with pytest.raises(ValueError, match=r"expected \(3, 3\)"):
        F.from_array(raw, 3)
    with pytest.raises(ValueError, match="not finite"):
        F.from_array([[np.nan, 0, 0]], 1)


def test_validation() -> None:
    with pytest.raises(ValueError, match="radius = -1"):
        F.polygon(3, radius=-1.0)
    with pytest.raises(ValueError, match="spacing = inf"):
        F.line(3, spacing=math.inf)
    with pytest.raises(ValueError, match="n = 0"):
        F.grid(0)
    with pytest.raises(ValueError, match="tilted_circle: n = 1"):
        F.tilted_circle(1)


def test_make() -> None:
    assert set(F.FORMATIONS) == {"paper", "polygon", "line", "grid", "wedge", "tilted_circle"}
    np.testing.assert_array_equal(F.make("paper", 3), F.paper_triangle())
    np.testing.assert_array_equal(F.make("grid", 4, spacing=2.0), F.grid(4, spacing=2.0))
    for name in F.FORMATIONS:
        assert F.make(name, 3).shape == (3, 3)
    with pytest.raises(ValueError, match="allowed n = 3"):
        F.make("paper", 4)
    with pytest.raises(ValueError, match=r"unknown formation 'hex'.*'polygon'"):
        F.make("hex", 3)
    with pytest.raises(TypeError, match=r"\['radus'\].*'radius'"):
        F.make("polygon", 3, radus=2.0)
