"""The documented numbers, recomputed, agree with the committed result files at the
tolerances docs/reproduction.md states for another x86-64 machine, not byte for byte.

docs/results/ holds the JSON that `quadformation reproduce` and the docs'
`quadformation benchmark` command wrote for the documented tables. On the machine and
compile target that wrote them the results are the same bits; on another host or
target the analytic results (the numba kernels, the expert) agree to rounding, and
the learned policies' to their own tolerance (torch's float32 kernels differ by
instruction set, and a 40 s episode amplifies that).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from quadformation import benchmark
from quadformation.reproduce import WINDOW, Config, run_configuration

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
# Relative tolerances of docs/reproduction.md, "Results on other machines".
ANALYTIC_RTOL = 1e-6
LEARNED_RTOL = 0.05  # means of learned policies' metrics; their intervals are not compared


def _close(got: Any, want: Any, rtol: float, where: str) -> None:
    if isinstance(want, float) and isinstance(got, float):
        if math.isnan(want):
            assert math.isnan(got), where
        else:
            assert got == pytest.approx(want, rel=rtol, abs=1e-12), where
    else:
        assert got == want, where


@pytest.mark.parametrize(
    "cfg",
    [
        Config("default", "coupled", "none", 0.01),  # the shipped preset (README)
        Config("paper", "ideal", "n/a", 0.01),  # Theorem 11's setting
        Config("paper", "coupled", "none", 0.01),  # the printed design failing
    ],
    ids=lambda c: c.label,
)
def test_reproduction_rows_match_the_committed_metrics(cfg: Config) -> None:
    committed = json.loads((RESULTS / "reproduction_metrics.json").read_text("utf-8"))
    (want,) = [
        r
        for r in committed["rows"]
        if (r["gains"], r["plant"], r["derivative"], r["control_period"])
        == (cfg.gains, cfg.plant, cfg.derivative, cfg.control_period)
    ]
    got = run_configuration(cfg).metrics(WINDOW)
    for key, value in got.items():
        _close(value, want[key], ANALYTIC_RTOL, f"{cfg.label}: {key}")


def _benchmark_rows(policy: str, scenario: str) -> tuple[dict[str, Any], dict[str, Any]]:
    committed = json.loads((RESULTS / "policy_benchmark.json").read_text("utf-8"))
    (want,) = [r for r in committed if (r["policy"], r["scenario"]) == (policy, scenario)]
    (got,) = benchmark.run_benchmark(
        [policy], [scenario], episodes=want["episodes"], seed=want["seed"], progress=False
    )
    return got, want


@pytest.mark.parametrize("scenario", ["paper", "hexagon_ring"])
def test_the_experts_benchmark_rows_match_the_committed_results(scenario: str) -> None:
    got, want = _benchmark_rows("expert", scenario)
    for key in benchmark.METRICS:
        _close(got[key]["mean"], want[key]["mean"], ANALYTIC_RTOL, f"{scenario}: {key}")


def test_a_learned_row_matches_the_committed_results_at_its_tolerance() -> None:
    pytest.importorskip("stable_baselines3")
    got, want = _benchmark_rows("residual-ppo", "hexagon_ring")
    for key in ("formation_error_rms", "centroid_error_rms", "formation_error_rms_final"):
        _close(got[key]["mean"], want[key]["mean"], LEARNED_RTOL, key)
    for key in ("converged_fraction", "crashed", "diverged"):
        assert got[key]["mean"] == want[key]["mean"], key
