"""The checkpoint rule of ``baselines/choose_checkpoint.py`` on hand-made rows."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from _scripts import ROOT, load_script

SCRIPT = ROOT / "baselines" / "choose_checkpoint.py"


def _script() -> Any:
    return load_script(SCRIPT, "choose_checkpoint")


def _row(policy: str, scenario: str, ef: float, ec: float, final: float, crashed: float = 0.0):
    stat = lambda v: {"mean": v, "ci95": [v, v]}  # noqa: E731
    return {
        "policy": policy, "scenario": scenario, "formation_error_rms": stat(ef),
        "centroid_error_rms": stat(ec), "formation_error_rms_final": stat(final),
        "crashed": stat(crashed), "diverged": stat(0.0),
    }  # fmt: skip


# The expert: E_f 2.0, E_c 1.0, final 0.25 on both scenarios (1.5 × 0.25 is exact).
BASE = [_row("expert", s, 2.0, 1.0, 0.25) for s in ("a", "b")]


def test_the_eligible_checkpoint_with_the_lowest_score_is_chosen_per_run() -> None:
    rows = [
        *BASE,
        # run r: step 1 eligible (score 0.9 + 0.9), step 2 better on both but its
        # centroid is not below the expert's on b, the final eligible (0.8 + 0.95)
        _row("r_step1.zip", "a", 1.8, 0.9, 0.01), _row("r_step1.zip", "b", 1.8, 0.9, 0.01),
        _row("r_step2.zip", "a", 1.0, 0.5, 0.01), _row("r_step2.zip", "b", 1.0, 1.0, 0.01),
        _row("r.zip", "a", 1.6, 0.95, 0.015), _row("r.zip", "b", 1.6, 0.95, 0.015),
        # run s: one crash, one final error over 1.5x, one E_f not below: none eligible
        _row("s_step1.zip", "a", 1.0, 0.5, 0.01, crashed=0.125),
        _row("s_step1.zip", "b", 1.0, 0.5, 0.01),
        _row("s_step2.zip", "a", 1.0, 0.5, 0.376), _row("s_step2.zip", "b", 1.0, 0.5, 0.01),
        _row("s.zip", "a", 2.0, 0.5, 0.01), _row("s.zip", "b", 1.0, 0.5, 0.01),
    ]  # fmt: skip
    out = _script().assess(rows)
    r, s = out["runs"]["r"], out["runs"]["s"]
    assert [p["step"] for p in r["checkpoints"]] == [1, 2, None]
    assert [p["eligible"] for p in r["checkpoints"]] == [True, False, True]
    assert r["checkpoints"][0]["score"] == pytest.approx(0.9 + 0.9)
    assert r["checkpoints"][2]["score"] == pytest.approx(0.8 + 0.95)
    assert r["choice"] == "r.zip"
    assert [p["eligible"] for p in s["checkpoints"]] == [False, False, False]
    assert s["choice"] is None and out["every_run_has_a_choice"] is False
    json.dumps(out, allow_nan=False)  # the final model's step is null, not inf


def test_a_final_error_of_exactly_one_and_a_half_times_passes_and_ties_go_to_the_later() -> None:
    rows = BASE + [
        _row("r_step5.zip", s, 1.0, 0.5, 0.375) for s in ("a", "b")
    ] + [_row("r_step10.zip", s, 1.0, 0.5, 0.01) for s in ("a", "b")]  # fmt: skip
    out = _script().assess(rows)
    assert all(p["eligible"] for p in out["runs"]["r"]["checkpoints"])
    assert out["runs"]["r"]["choice"] == "r_step10.zip"  # same score, later step
    assert out["every_run_has_a_choice"] is True


def test_rows_the_rule_cannot_read_are_refused() -> None:
    mod = _script()
    with pytest.raises(ValueError, match="base policy 'expert' has no rows on"):
        mod.assess([_row("r.zip", "a", 1.0, 1.0, 1.0)])
    with pytest.raises(ValueError, match="'hover' is no model file"):
        mod.assess(BASE + [_row("hover", s, 1.0, 1.0, 1.0) for s in ("a", "b")])
    with pytest.raises(ValueError, match=r"'r.zip' has no rows on \['b'\]"):
        mod.assess([*BASE, _row("r.zip", "a", 1.0, 1.0, 1.0)])


def test_the_command_prints_the_choice_and_writes_it(tmp_path: Path, capsys) -> None:
    rows = BASE + [_row("r.zip", s, 1.0, 0.5, 0.01) for s in ("a", "b")]
    results = tmp_path / "results.json"
    results.write_text(json.dumps(rows), encoding="utf-8")
    assert _script().main([str(results), "--out", str(tmp_path / "c.json")]) == 0
    printed = capsys.readouterr().out
    assert "choice: r.zip" in printed and "every run has a choice" in printed
    assert json.loads((tmp_path / "c.json").read_text())["runs"]["r"]["choice"] == "r.zip"
