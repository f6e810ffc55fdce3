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
from typing import Any

import pytest

from _scripts import ROOT, load_script
from quadformation.studies import benchmark
from quadformation.studies.reproduce import WINDOW, Config, run_configuration

RESULTS = ROOT / "docs" / "results"
# Relative tolerances of docs/reproduction.md, "Results on other machines", as
# benchmarks/compare_results.py applies them: analytic values; learned policies'
# means (their intervals are not compared); their final-10 s errors (millimetres).
_TOLERANCES = load_script(ROOT / "benchmarks" / "compare_results.py", "compare_results")
ANALYTIC_RTOL = _TOLERANCES.ANALYTIC_RTOL
LEARNED_RTOL = _TOLERANCES.LEARNED_RTOL
LEARNED_FINAL_RTOL = _TOLERANCES.LEARNED_FINAL_RTOL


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
        Config("fast_attitude", "coupled", "none", 0.01),  # the minimal fix (README)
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
    for key in ("formation_error_rms", "centroid_error_rms", "return"):
        _close(got[key]["mean"], want[key]["mean"], LEARNED_RTOL, key)
    for key in ("formation_error_rms_final", "centroid_error_rms_final"):
        _close(got[key]["mean"], want[key]["mean"], LEARNED_FINAL_RTOL, key)
    for key in ("crashed", "diverged"):
        assert got[key]["mean"] == want[key]["mean"], key


def _sig(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}g}"


def test_the_readmes_headline_numbers_are_the_committed_results() -> None:
    """The README quotes numbers; each is the committed result files' (not pasted)."""
    readme = (RESULTS.parents[1] / "README.md").read_text(encoding="utf-8")
    rows = json.loads((RESULTS / "reproduction_metrics.json").read_text("utf-8"))["rows"]

    def row(gains: str, plant: str) -> dict[str, Any]:
        (r,) = [
            r
            for r in rows
            if (r["gains"], r["plant"], r["control_period"]) == (gains, plant, 0.01)
            and r["derivative"] in ("none", "n/a")
        ]
        return r

    failed, ideal = row("paper", "coupled"), row("paper", "ideal")
    default = row("fast_attitude", "coupled")
    assert failed["crashed"] == "out_of_bounds"
    assert f"the 100 m bound at {failed['duration']:.2f} s" in readme
    assert f"{ideal['convergence_time_5cm']:.2f} s, steady RMS formation error " in readme
    assert f"error {_sig(ideal['formation_error_rms_final'])} m" in readme
    assert (
        f"T*5cm {default['convergence_time_5cm']:.2f} s, T*1cm "
        f"{default['convergence_time_1cm']:.2f} s" in readme
    )
    assert f"E_f {_sig(default['formation_error_rms_final'])} m" in readme
    assert f"E_c {_sig(default['centroid_error_rms_final'])} m" in readme
    # The shipped default: the family's solved share and its paper row of the benchmark.
    family = json.loads((RESULTS / "family.json").read_text("utf-8"))
    old = json.loads((RESULTS / "family_fast_attitude.json").read_text("utf-8"))
    assert f"It solves {family['solved_fraction'] * 100:.0f} % of a generated family" in readme
    assert f"`fast_attitude` solves {old['solved_fraction'] * 100:.0f} %" in readme
    bench = json.loads((RESULTS / "policy_benchmark.json").read_text("utf-8"))
    (expert,) = [r for r in bench if (r["policy"], r["scenario"]) == ("expert", "paper")]
    assert f"its T*5cm is {expert['convergence_time']['mean']:.2f} s" in readme
    # The residual's gains over the expert, per training seed, as a range.
    from quadformation.policies.sb3 import SEED_GROUPS
    from quadformation.studies.benchmark import SUITES

    def rms(policy: str, scenario: str) -> float:
        (r,) = [r for r in bench if (r["policy"], r["scenario"]) == (policy, scenario)]
        return r["formation_error_rms"]["mean"]

    def gains(scenarios: list[str]) -> str:
        base = sum(rms("expert", s) for s in scenarios)
        pct = [
            round(100 * (1 - sum(rms(m, s) for s in scenarios) / base))
            for m in SEED_GROUPS["residual-ppo"]
        ]
        return f"{min(pct)}-{max(pct)} %"

    text = " ".join(readme.split())
    assert (
        f"{gains(SUITES['stress'])} lower mean RMS formation error than `default` on the "
        f"stress suite and {gains(['paper'])} on `paper`" in text
    )

    # The residual's centroid over the benchmark, and its held-out errors, against the expert's.
    def ratio(rows: list[dict[str, Any]], policy: str, scenario: str, key: str) -> float:
        (r,) = [r for r in rows if (r["policy"], r["scenario"]) == (policy, scenario)]
        (e,) = [r for r in rows if (r["policy"], r["scenario"]) == ("expert", scenario)]
        return r[key]["mean"] / e[key]["mean"]

    scenarios = ["paper", *SUITES["stress"]]
    centroid = [
        round(100 * (1 - ratio(bench, m, s, "centroid_error_rms")))
        for m in SEED_GROUPS["residual-ppo"]
        for s in scenarios
    ]
    assert min(centroid) > 0
    assert f"Its centroid tracks {min(centroid)}-{max(centroid)} % better than the" in text
    heldout = [
        json.loads((RESULTS / f"{name}.json").read_text("utf-8"))
        for name in ("heldout", "heldout_star5")
    ]
    assert (
        "both its formation and centroid errors are lower than the expert's for every seed" in text
    )
    for rows in heldout:
        for s in {r["scenario"] for r in rows}:
            for m in SEED_GROUPS["residual-ppo"]:
                for key in ("formation_error_rms", "centroid_error_rms"):
                    assert ratio(rows, m, s, key) < 1, (m, s, key)
    # Its final-10 s error against the expert's, the largest ratio over seeds and scenarios.
    worst = max(
        ratio(bench, m, s, "formation_error_rms_final")
        for m in SEED_GROUPS["residual-ppo"]
        for s in scenarios
    )
    assert worst <= 1.5
    assert (
        f"its final error is at most {worst:.2f}× the expert's on every scenario for every seed"
        in text
    )
    # The learned-only baseline's final error on paper, per training seed, as a range (cm).
    finals = [
        100 * r["formation_error_rms_final"]["mean"]
        for r in bench
        if r["policy"] in SEED_GROUPS["ippo"] and r["scenario"] == "paper"
    ]
    assert len(finals) == 3
    assert f"within 5 cm on `paper` ({min(finals):.1f}-{max(finals):.1f} cm)" in text
    cold = {
        p.stem: json.loads(p.read_text("utf-8"))["cold_start"]["first_step_s"]
        for p in RESULTS.glob("bench_*.json")
    }
    assert f"took {cold['bench_avx512']:.1f} s on two cores (AVX-512)" in readme
    assert f"and {cold['bench_avx2']:.1f} s\ncompiled for AVX2" in readme
    assert f"and {cold['bench_epyc_host']:.1f} s (its own target)" in readme
    assert f"and {cold['bench_epyc_avx2']:.1f} s\n(compiled for Haswell) on an AMD EPYC" in readme
