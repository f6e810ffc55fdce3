"""(26)'s pitch: the default atan2, or the paper's printed arctan as an option."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

import quadformation as qf
from quadformation import _packed
from quadformation.control import laws
from quadformation.control.gains import PAPER

M, G = 1.2, 9.81
# The compiled laws (helpers have no Python entry point: called from compiled code).
_thrust_and_attitude = njit(
    lambda u_p, u_q, u_r, m, g, head: laws.thrust_and_attitude(u_p, u_q, u_r, m, g, head)
)
_heading = njit(lambda psi, tilt, pitch: laws.heading(psi, tilt, pitch))


def _thrust_vector(u: tuple[float, float, float], formula: int, psi: float = 0.3) -> np.ndarray:
    """T_d·n̂(φ_d, θ_d, ψ_d) from (26) and (2)'s thrust direction, without a cone."""
    t, phi, theta = _thrust_and_attitude(*u, M, G, _heading(psi, 0.0, formula))
    c, s = np.cos, np.sin
    axis = (
        c(phi) * s(theta) * c(psi) + s(phi) * s(psi),
        c(phi) * s(theta) * s(psi) - s(phi) * c(psi),
        c(phi) * c(theta),
    )
    return t * np.array(axis)


def test_both_formulas_agree_wherever_the_printed_one_is_valid() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        u = (*rng.uniform(-20, 20, 2), rng.uniform(-G + 0.1, 20))  # u_r + g > 0
        want = M * np.array([u[0], u[1], u[2] + G])
        for formula in (laws.PITCH_ATAN2, laws.PITCH_ARCTAN):
            np.testing.assert_allclose(_thrust_vector(u, formula), want, rtol=1e-12, atol=1e-12)


def test_below_free_fall_only_atan2_realises_the_command() -> None:
    u = (3.0, -2.0, -15.0)  # u_r + g < 0: the thrust must point down
    want = M * np.array([u[0], u[1], u[2] + G])
    np.testing.assert_allclose(_thrust_vector(u, laws.PITCH_ATAN2), want, rtol=1e-12)
    printed = _thrust_vector(u, laws.PITCH_ARCTAN)
    assert printed[2] > 0.0  # tilted back upward: the printed formula's failure
    assert np.linalg.norm(printed - want) > M * 5.0


def test_the_cone_keeps_the_formulas_equal() -> None:
    # With a tilt limit the vertical part is at least MIN_VERTICAL_FRACTION·g > 0.
    u = (3.0, -2.0, -15.0)
    a = _thrust_and_attitude(*u, M, G, _heading(0.3, 1.0, laws.PITCH_ATAN2))
    b = _thrust_and_attitude(*u, M, G, _heading(0.3, 1.0, laws.PITCH_ARCTAN))
    np.testing.assert_allclose(a, b, rtol=1e-14)


def test_the_gain_is_validated_and_packed() -> None:
    with pytest.raises(ValueError, match=r"gains\.pitch_formula.*'arctan'.*'atan2'"):
        PAPER.replace(pitch_formula="tan")
    sc = qf.load_scenario("paper", controller={"gains": "paper", "pitch_formula": "arctan"})
    assert sc.gains.pitch_formula == "arctan"
    assert sc.gains.attitude_array()[_packed.AG_PITCH] == laws.PITCH_ARCTAN


def test_the_printed_formula_loses_a_team_started_high_above_its_reference() -> None:
    """Section 4's team started 20 m above its start, the ideal plant (Theorem 11's
    setting), the printed gains: the first commands ask for u_r + g < 0. atan2 turns
    the thrust down and the team converges; the printed arctan tilts it back up and
    the team climbs away (docs/reproduction.md, section 9)."""
    start = [[x, y, z + 20.0] for x, y, z in qf.load_scenario("paper").initial.positions]
    sc = qf.load_scenario("paper", initial={"positions": start})
    out = {}
    for formula in ("atan2", "arctan"):
        r = qf.simulate(
            sc, gains=PAPER.replace(pitch_formula=formula), plant="ideal", acceleration_scale=200.0
        )
        out[formula] = r
    assert out["atan2"].crashed == ""
    assert out["atan2"].metrics()["convergence_time_5cm"] is not None
    assert out["arctan"].crashed == "out_of_bounds"
