"""The command line: argument errors are clear, subcommands run."""

from __future__ import annotations

from pathlib import Path

import pytest

from quadformation.cli import main


def test_scenarios_lists_paper(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    assert "paper" in capsys.readouterr().out


def test_simulate_prints_metrics(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--scenario", "paper", "--plant", "ideal"]) == 0
    assert '"convergence_time_5cm"' in capsys.readouterr().out


def test_unknown_scenario_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--scenario", "nope"]) == 2
    err = capsys.readouterr().err
    assert "'nope'" in err and "paper" in err


def test_render_gif_headless(tmp_path: Path) -> None:
    out = tmp_path / "run.gif"
    assert main(["render", "--scenario", "paper", "--seconds", "0.5", "--out", str(out)]) == 0
    assert out.stat().st_size > 0


def test_render_flies_on_after_a_drone_leaves(tmp_path: Path) -> None:
    src = Path(__file__).resolve().parents[1] / "envs" / "faults_drop_out.toml"
    scenario = tmp_path / "early_drop.toml"
    scenario.write_text(src.read_text().replace("time = 10.0", "time = 0.1"))
    out = tmp_path / "drop.gif"
    argv = ["render", "--scenario", str(scenario), "--seconds", "0.3", "--out", str(out)]
    assert main(argv) == 0
    assert out.stat().st_size > 0
