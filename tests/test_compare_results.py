"""``benchmarks/compare_results.py``: a recomputed result file against a committed one, at
the tolerances of docs/reproduction.md, on hand-made files."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

from _scripts import ROOT, load_script

SCRIPT = ROOT / "benchmarks" / "compare_results.py"


def _script() -> Any:
    return load_script(SCRIPT, "compare_results")


def _stat(v: float) -> dict[str, Any]:
    return {"mean": v, "ci95": [v, v]}


BENCH = [
    {"policy": p, "scenario": "paper", "episodes": 8, "formation_error_rms": _stat(2.0),
     "crashed": _stat(0.0), "diverged": _stat(0.0), "converged_fraction": _stat(1.0)}
    for p in ("expert", "residual-ppo")
]  # fmt: skip
REPRO = {"meta": {}, "rows": [
    {"gains": "paper", "plant": "ideal", "derivative": "n/a", "control_period": 0.01,
     "peak_thrust": 12.5, "crashed": None, "diverged": False},
]}  # fmt: skip


def test_a_file_matches_itself_and_small_differences_within_tolerance() -> None:
    mod = _script()
    got = copy.deepcopy(BENCH)
    got[0]["formation_error_rms"]["mean"] = 2.0 * (1 + 5e-7)  # analytic: within 1e-6
    got[1]["formation_error_rms"]["mean"] = 2.0 * 1.04  # learned: within 5 %
    out = mod.compare(got, BENCH)
    assert out["outside"] == [] and out["missing"] == [] and out["rows"] == 2
    assert mod.compare(copy.deepcopy(REPRO), REPRO)["outside"] == []
    family = {"draws": 2, "solved_fraction": 0.5, "members": [{"seed": 0, "solved": True}]}
    changed = {**family, "solved_fraction": 1.0}
    assert mod.compare(family, family)["outside"] == []
    assert mod.compare(changed, family)["outside"] == [
        "file: solved_fraction: 1.0 against 0.5 (analytic)"
    ]


def test_values_outside_their_tolerance_are_named() -> None:
    mod = _script()
    got = copy.deepcopy(BENCH)
    got[0]["formation_error_rms"]["mean"] = 2.0 * (1 + 2e-6)  # analytic: over 1e-6
    got[1]["formation_error_rms"]["mean"] = 2.0 * 1.06  # learned: over 5 %
    got[1]["crashed"]["mean"] = 0.125  # a count: must be equal
    got[0]["converged_fraction"]["mean"] = 0.875  # the expert's: must be equal
    out = mod.compare(got, BENCH)
    assert len(out["outside"]) == 4
    assert out["outside"][0].startswith("expert/paper: formation_error_rms")
    assert "residual-ppo/paper: crashed" in out["outside"][3]
    assert "expert/paper: converged_fraction" in out["outside"][1]
    repro = copy.deepcopy(REPRO)
    repro["rows"][0]["crashed"] = "out_of_bounds"
    assert mod.compare(repro, REPRO)["outside"] == [
        "row 0: crashed: 'out_of_bounds' against None (analytic)"
    ]


def test_learned_final_errors_have_ten_per_cent_and_convergence_is_reported_only() -> None:
    mod = _script()
    want = copy.deepcopy(BENCH)
    for r in want:
        r["formation_error_rms_final"] = _stat(0.002)
        r["convergence_time"] = _stat(10.0)
    got = copy.deepcopy(want)
    got[1]["formation_error_rms_final"]["mean"] = 0.002 * 1.09
    got[1]["converged_fraction"]["mean"] = 0.875  # one episode of 8 more or less
    got[1]["convergence_time"]["mean"] = 13.5
    out = mod.compare(got, want)
    assert out["outside"] == []
    assert out["largest"]["learned, threshold (reported only)"][0] == 0.35
    got[1]["formation_error_rms_final"]["mean"] = 0.002 * 1.11
    got[0]["convergence_time"]["mean"] = 10.5  # the expert's T*: within 1e-6 only
    outside = mod.compare(got, want)["outside"]
    assert [line.split(":")[0:2] for line in outside] == [
        ["expert/paper", " convergence_time"],
        ["residual-ppo/paper", " formation_error_rms_final"],
    ]


def test_a_missing_row_fails_the_command(tmp_path: Path, capsys) -> None:
    mod = _script()
    (tmp_path / "got.json").write_text(json.dumps(BENCH[:1]), encoding="utf-8")
    (tmp_path / "want.json").write_text(json.dumps(BENCH), encoding="utf-8")
    assert mod.main([str(tmp_path / "got.json"), str(tmp_path / "want.json")]) == 1
    printed = capsys.readouterr().out
    assert "missing row: ('residual-ppo', 'paper')" in printed
    assert mod.main([str(tmp_path / "want.json"), str(tmp_path / "want.json")]) == 0
