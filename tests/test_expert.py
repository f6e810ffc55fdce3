"""The paper's expert: convergence, observers, divergence detection, gain conditions."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import quadformation as qf
from quadformation.control.gains import DEFAULT, PAPER, check_observer_gains
from quadformation.task import metrics


def _solved(name: str) -> bool:
    m = qf.simulate(name, seed=0).metrics()
    return (not m["diverged"]) and m["convergence_time_5cm"] is not None


@pytest.mark.parametrize(
    "name", [n for n in qf.list_scenarios() if qf.load_scenario(n).expert_solves]
)
def test_every_scenario_meant_for_the_expert_is_solved(name: str) -> None:
    assert _solved(name)


def test_paper_default_coupled_converges_and_holds_the_triangle() -> None:
    r = qf.simulate("paper", plant="coupled", gains="default")
    m = r.metrics()
    assert m["convergence_time_5cm"] is not None and m["convergence_time_5cm"] < 15.0
    assert not m["diverged"]
    d = metrics.adjacent_distances(r.positions, r.scenario.topology.edges())
    np.testing.assert_allclose(d[-1], np.sqrt(3.0), atol=0.01)


@pytest.mark.parametrize("overrides", [
    {"disturbance": {"position": [{"type": "wind", "value": [0.5, 0.0, 0.0]}], "attitude": []}},
    {"vehicle": {"mass_error": 0.3}, "disturbance": {"position": [], "attitude": []}},
])  # fmt: skip
def test_position_observer_converges_to_wind_and_mass_error(overrides: dict) -> None:
    r = qf.simulate(qf.load_scenario("paper", **overrides))
    fin = metrics.final_window(r.t, 10.0)
    fin[-1] = False  # the last sample has no estimate (no expert call after it)
    err = r.delta_hat[fin] - r.delta_true[fin]
    truth = np.abs(r.delta_true[fin]).max()
    assert truth > 0.4  # a disturbance large enough to see
    # Within a few resolution steps λ2·Tc of the discrete observer, on average.
    assert np.abs(err.mean(axis=0)).max() < 5 * DEFAULT.lambda2 * 0.01
    assert r.metrics()["formation_error_rms_final"] < 0.01


def test_attitude_observer_tracks_table_1() -> None:
    r = qf.simulate("paper")
    fin = metrics.final_window(r.t, 10.0)
    err = metrics.rms(r.dprime_hat[fin] - r.dprime_true[fin])
    assert err < 0.5 * metrics.rms(r.dprime_true[fin])


def test_printed_gains_in_the_coupled_plant_are_reported_diverged() -> None:
    m = qf.simulate("paper", gains="paper", plant="coupled").metrics()
    assert m["diverged"] is True
    assert m["crashed"] in ("out_of_bounds", "tilt")
    assert m["convergence_time_5cm"] is None


def test_printed_gains_work_in_the_ideal_plant() -> None:
    m = qf.simulate("paper", gains="paper", plant="ideal").metrics()
    assert not m["diverged"] and m["convergence_time_5cm"] is not None


def test_observer_gain_conditions_warn_when_violated() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert (
            check_observer_gains(PAPER, position_rate_bound=0.009, attitude_rate_bound=0.32) == []
        )
    with pytest.warns(UserWarning, match=r"\(31\) attitude observer"):
        problems = check_observer_gains(PAPER, position_rate_bound=0.009, attitude_rate_bound=139.0)
    assert len(problems) == 1


def test_linear_consensus_is_slower_than_the_finite_time_law() -> None:
    from quadformation import formation_v0

    env = formation_v0.parallel_env(scenario="paper", time={"duration": 20.0})
    times = {}
    for name in ("expert", "linear-consensus"):
        obs, _ = env.reset(seed=0)
        policy = qf.make_policy(name, env)
        t_conv, k = None, 0
        while env.agents:
            obs, _, _, _, infos = env.step(policy(obs))
            k += 1
            err = max(infos["drone_0"]["formation_error"], infos["drone_0"]["centroid_error"])
            if err >= 0.05:
                t_conv = None
            elif t_conv is None:
                t_conv = k * env.scenario.time.control_period
        times[name] = t_conv
    assert times["expert"] is not None and times["linear-consensus"] is not None
    assert times["expert"] < times["linear-consensus"]


def test_simulate_reports_progress() -> None:
    seen: list[int] = []
    qf.simulate("paper", duration=0.1, progress=seen.append)
    assert seen == list(range(1, 11))


def test_normalised_weights_divide_each_agents_consensus_by_its_degree() -> None:
    """On the first call (observers at zero), u_i − χ̈_d is the consensus and leader
    sum; with normalised weights it is that sum over agent i's d_i + b_i. Paper's
    chain 0 - 1 - 2 with the leader on 0: d + b = 2, 2, 1."""
    from quadformation.control.expert import make_expert
    from quadformation.envs.core import build_core

    core = build_core("paper", 1)
    obs = core.reset(seed=0)
    chi_dd = core.scenario.reference(core.state.t)[2][0]
    base = DEFAULT.replace(k_p=0.5, k_d=0.5)  # small gains: no command reaches the box
    u = {}
    for weights in ("graph", "normalised"):
        act = make_expert(core, base.replace(consensus_weights=weights))(obs[0])
        u[weights] = core.actions.to_physical(act[None])[0] - chi_dd
    assert np.abs(u["graph"] + chi_dd).max() < 0.9 * core.actions.scale[0]  # nothing clipped
    np.testing.assert_allclose(
        u["normalised"], u["graph"] / np.array([[2.0], [2.0], [1.0]]), rtol=1e-5, atol=1e-6
    )
