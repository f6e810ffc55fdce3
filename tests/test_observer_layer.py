"""The boundary layer of observer (20) (``Gains.position_observer_layer``).

Euler-discretised, the printed observer moves δ̂ by exactly ±λ2·Tc a step, so its
estimate lives on a lattice and its steady mean is frozen wherever the start left
it; the layer replaces sign(e) by sat(e/layer). Layer 0 must be the printed
observer bit for bit (every preset uses it).
"""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

import quadformation as qf
from quadformation import _packed as P
from quadformation._compile import inlined
from quadformation.control import laws
from quadformation.control.gains import DEFAULT, PRESETS
from quadformation.policies.analytic import OBSERVER_LAYER, POLICIES, make_analytic
from quadformation.studies.benchmark import make_core


@inlined
def _printed_step(xhat, dhat, x, bu, k1, k2, h):  # pragma: no cover - compiled
    """(20) as printed, written out here, compiled as the kernels' helpers are."""
    e = x - xhat
    return xhat + h * (bu + dhat + k1 * laws.sig_half(e)), dhat + h * k2 * laws.sign(e)


@njit(cache=False)
def _both_steps(xh, dh, x, bu, layer):  # pragma: no cover - compiled
    """Columns 0-1: the printed step of (20); 2-3: the layered one."""
    n = xh.shape[0]
    out = np.empty((n, 4))
    k1, k2, h = 4.0, 1.0, 0.01
    for i in range(n):
        out[i, 0], out[i, 1] = _printed_step(xh[i], dh[i], x[i], bu[i], k1, k2, h)
        out[i, 2], out[i, 3] = laws.observer_step_layered(
            xh[i], dh[i], x[i], bu[i], k1, k2, h, layer
        )
    return out


@njit(cache=False)
def _steady_mean(d, dhat0, layer, steps, window):  # pragma: no cover - compiled
    """x' = d (constant, measured exactly) observed from d̂ = ``dhat0``: the mean of d̂
    over the last ``window`` steps."""
    x, xhat, dhat, acc = 0.0, 0.0, dhat0, 0.0
    for k in range(steps):
        xhat, dhat = laws.observer_step_layered(xhat, dhat, x, 0.0, 4.0, 1.0, 0.01, layer)
        x += 0.01 * d
        if k >= steps - window:
            acc += dhat
    return acc / window


def test_layer_zero_is_the_printed_observer_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    n = 20_000
    xh, dh, bu = rng.normal(size=(3, n))
    # errors x − x̂ from exactly 0 to metres per second, both signs
    x = xh + rng.choice([0.0, 1e-9, 1e-4, 1e-3, 1.0], n) * rng.normal(size=n)
    out = _both_steps(xh, dh, x, bu, 0.0)
    np.testing.assert_array_equal(out[:, 2:], out[:, :2])


def test_outside_the_layer_the_step_is_the_printed_one_and_inside_it_is_proportional() -> None:
    xh = np.zeros(4)
    dh = np.full(4, 0.2)
    bu = np.zeros(4)
    x = np.array([2e-3, -5e-3, 5e-4, -2.5e-4])
    out = _both_steps(xh, dh, x, bu, 1e-3)
    np.testing.assert_array_equal(out[:2, 2:], out[:2, :2])  # |e| >= layer: sign
    np.testing.assert_array_equal(out[2:, 2], out[2:, 0])  # x̂'s step does not change
    np.testing.assert_allclose(out[2:, 3], 0.2 + 0.01 * 1.0 * np.array([0.5, -0.25]), rtol=1e-15)


def test_the_printed_estimate_freezes_where_it_started_and_the_layered_one_converges() -> None:
    d = 0.003  # below the lattice's spacing λ2·Tc = 0.01
    starts = (0.0, 0.004, -0.017)
    printed = [_steady_mean(d, s, 0.0, 20_000, 1_000) for s in starts]
    layered = [_steady_mean(d, s, 1e-3, 20_000, 1_000) for s in starts]
    # The printed mean depends on the start (the lattice it lives on) and misses d.
    assert max(printed) - min(printed) > 0.01
    assert all(abs(m - d) > 1e-3 for m in printed)
    # The layered one settles at d from every start.
    np.testing.assert_allclose(layered, d, atol=1e-9)


def test_the_layer_is_a_gain_every_preset_leaves_at_zero() -> None:
    assert all(g.position_observer_layer == 0.0 for g in PRESETS.values())
    g = DEFAULT.replace(position_observer_layer=2e-3)
    assert g.position_array()[P.PG_LAYER] == 2e-3
    assert DEFAULT.position_array()[P.PG_LAYER] == 0.0


@pytest.mark.parametrize("bad", [-1e-3, float("nan"), float("inf"), True, "0.001"])
def test_a_bad_layer_is_refused_naming_the_field(bad: object) -> None:
    with pytest.raises(ValueError, match="position_observer_layer"):
        DEFAULT.replace(position_observer_layer=bad)


def test_a_scenario_file_sets_the_layer(tmp_path) -> None:
    path = tmp_path / "layered.toml"
    path.write_text(
        'name = "layered"\nn_agents = 3\n[initial]\nregion = [[-1, -1, 0], [1, 1, 1]]\n'
        '[controller]\ngains = "default"\nposition_observer_layer = 0.002\n',
        encoding="utf-8",
    )
    assert qf.load_scenario(path).gains.position_observer_layer == 0.002


def test_the_layered_expert_is_a_named_policy_on_the_scenario_gains() -> None:
    assert "expert-observer-layer" in POLICIES
    core = make_core(qf.load_scenario("paper"), 2)
    policy = make_analytic("expert-observer-layer", core)
    gains = policy._expert.gains
    assert gains == core.scenario.gains.replace(position_observer_layer=OBSERVER_LAYER)
