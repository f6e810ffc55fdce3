"""The reproduction command: files, table, figures, and the headline verdicts (quick grid)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from quadformation.studies import reproduce as rp

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = (
    "fig2_trajectories_3d.png",
    "fig3_positions.png",
    "fig4_attitudes.png",
    "fig5_adjacent_distances.png",
    "fig6_position_disturbances.png",
    "fig7_attitude_disturbances.png",
)
ROW_KEYS = {
    "gains",
    "plant",
    "derivative",
    "control_period",
    "convergence_time_5cm",
    "convergence_time_1cm",
    "formation_error_rms_final",
    "centroid_error_rms_final",
    "observer_error_rms_position",
    "observer_error_rms_attitude",
    "peak_thrust",
    "peak_tilt_deg",
    "peak_torque",
    "min_separation",
    "crashed",
    "diverged",
    "duration",
}


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("repro")
    return out, rp.reproduce(out, quick=True, progress=False)


def _row(rows: list[dict], gains: str, plant: str, derivative: str, tc: float = 0.01) -> dict:
    (row,) = [
        r
        for r in rows
        if (r["gains"], r["plant"], r["derivative"], r["control_period"])
        == (gains, plant, derivative, tc)
    ]
    return row


def test_quick_grid_writes_metrics_json(quick: tuple[Path, dict]) -> None:
    out, result = quick
    data = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    meta = data["meta"]
    for key in ("package_version", "numpy_version", "date", "command"):
        assert meta[key]
    assert meta["quick"] is True
    rows = data["rows"]
    # quick grid: 2 gains x (3 derivative sources coupled + 1 ideal), Tc = 10 ms
    assert len(rows) == len(rp.configurations(quick=True)) == 8
    for r in rows:
        assert ROW_KEYS <= set(r), ROW_KEYS - set(r)
        assert r["control_period"] == 0.01
        assert r["duration"] <= rp.QUICK_DURATION + 1e-9
        if r["plant"] == "ideal":
            assert r["derivative"] == "n/a"
    assert rows == result["rows"]


def test_quick_grid_writes_tables(quick: tuple[Path, dict]) -> None:
    out, result = quick
    table = (out / "metrics.md").read_text(encoding="utf-8")
    header = "| " + " | ".join(c.replace("|", "\\|") for c in rp.TABLE_COLUMNS) + " |"
    assert header in table
    body = [ln for ln in table.splitlines() if ln.startswith("| paper") or ln.startswith("| fast")]
    assert len(body) == len(result["rows"])
    assert "never" in table  # the diverged runs never converge
    for name in (
        "gain_sweep",
        "observer_sweep",
        "torque_reading",
        "observer_conditions",
        "observer_accuracy",
    ):
        assert (out / f"{name}.md").stat().st_size > 0
        json.loads((out / f"{name}.json").read_text(encoding="utf-8"))
    sweep = result["gain_sweep"]
    assert [r["a_p"] for r in sweep] == list(rp.SWEEP_A_P)


def test_quick_observer_sweep(quick: tuple[Path, dict]) -> None:
    out, result = quick
    rows = result["observer_sweep"]
    cases = [(r["scenario"], (r["rho1"], r["rho2"])) for r in rows]
    assert cases == [(s, rho) for s in rp.SWEEP_SCENARIOS for rho in rp.SWEEP_RHO]
    for r in rows:
        assert r["control_period"] == 0.01
        assert r["duration"] <= rp.QUICK_DURATION + 1e-9
        assert "observer_error_rms_attitude" in r
    table = (out / "observer_sweep.md").read_text(encoding="utf-8")
    assert table.count("| hexagon_ring |") == len(rp.SWEEP_RHO)
    # fast_attitude's (30, 200) converges on hexagon_ring within the quick 20 s (the loss
    # of track of (20, 50) there shows only later, in the full 30 s run)
    ring = {(r["rho1"], r["rho2"]): r for r in rows if r["scenario"] == "hexagon_ring"}
    assert ring[(30.0, 200.0)]["diverged"] is False
    assert ring[(30.0, 200.0)]["convergence_time_5cm"] is not None


def test_quick_grid_writes_figures(quick: tuple[Path, dict]) -> None:
    out, _ = quick
    for cfg in rp.FIGURE_CONFIGS:
        d = out / "figures" / rp.Config(*cfg).label
        for name in FIGURES:
            data = (d / name).read_bytes()
            assert len(data) > 1000 and data.startswith(PNG_MAGIC), d / name
    summary = (out / "figures" / "error_vs_time.png").read_bytes()
    assert summary.startswith(PNG_MAGIC)


def test_headline_verdicts(quick: tuple[Path, dict]) -> None:
    rows = quick[1]["rows"]
    paper = _row(rows, "paper", "coupled", "none")
    assert paper["diverged"] is True
    assert paper["crashed"] == "out_of_bounds"
    assert 1.0 < paper["duration"] < 5.0
    default = _row(rows, "fast_attitude", "coupled", "none")
    assert default["diverged"] is False
    assert default["crashed"] == ""
    assert default["convergence_time_5cm"] is not None
    assert default["convergence_time_5cm"] < 15.0
    ideal = _row(rows, "paper", "ideal", "n/a")
    assert ideal["diverged"] is False


def test_configuration_grid() -> None:
    full = rp.configurations()
    # 2 gains x 3 periods x (3 derivative sources + the ideal plant once)
    assert len(full) == 2 * 3 * 4
    assert len(set(full)) == len(full)
    assert {c.derivative for c in full if c.plant == "ideal"} == {"n/a"}
    assert {c.label for c in full} >= {rp.Config(*c).label for c in rp.FIGURE_CONFIGS}


def test_format_table_placeholders() -> None:
    row = {
        "gains": "paper",
        "plant": "coupled",
        "derivative": "none",
        "control_period": 0.005,
        "convergence_time_5cm": None,
        "convergence_time_1cm": None,
        "formation_error_rms_final": None,
        "centroid_error_rms_final": None,
        "observer_error_rms_position": None,
        "observer_error_rms_attitude": None,
        "peak_thrust": 31.2,
        "peak_tilt_deg": 43.6,
        "peak_torque": 0.156,
        "min_separation": None,
        "crashed": "out_of_bounds",
        "diverged": True,
        "duration": 2.54,
    }
    line = rp.format_table([row]).splitlines()[2]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[3] == "5"
    assert cells[4] == cells[5] == "never"
    assert cells[6] == "—"
    assert cells[-1] == "yes: out_of_bounds at 2.54 s"


def test_module_imports_without_matplotlib() -> None:
    code = (
        "import sys; sys.modules['matplotlib'] = None; sys.modules['tqdm'] = None\n"
        "import quadformation.studies.reproduce as rp\n"
        "assert list(rp._bar([1, 2], True, 'x')) == [1, 2]\n"
    )
    src = str(Path(rp.__file__).resolve().parents[1])
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "PYTHONPATH": src})
