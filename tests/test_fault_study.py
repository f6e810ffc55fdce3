"""The fault study: its pairs, the committed sweep recomputed, its files."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from quadformation.studies import fault_study
from quadformation.studies.benchmark import run_pair

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "docs" / "results" / "faults.json"
ANALYTIC_RTOL = 1e-6  # as tests/test_portable_results.py: the expert on another host


def test_one_pair_per_fault_value_and_policy_with_its_comms() -> None:
    jobs = fault_study.jobs(episodes=2)
    want = sum(len(v) for v, _, _ in fault_study.SWEEPS.values()) * len(fault_study.POLICIES)
    assert len(jobs) == want
    by = {(j.scenario_label, j.policy_label): j for j in jobs}
    delay = by[("delay=0.05", "expert")].scenario.comms
    assert delay.delay == (0.05, 0.05) and delay.leader_delay == (0.05, 0.05)
    assert delay.packet_loss == 0.0
    leader = by[("leader_loss=0.6", "linear-consensus")].scenario.comms
    assert leader.leader_loss == 0.6 and leader.packet_loss == 0.0
    assert not by[("loss=0", "expert")].scenario.comms.active
    (motor,) = by[("motor_out=0.3", "expert")].scenario.failures
    assert (motor.agent, motor.time, motor.kind, motor.fraction) == (2, 10.0, "motor_out", 0.3)
    assert not by[("motor_out=1", "expert")].scenario.failures
    (drop,) = by[("drop_out=1", "expert")].scenario.failures
    assert (drop.agent, drop.kind) == (1, "drop_out")


@pytest.mark.parametrize(
    "point", ["loss=0.3", "delay=0.05", "leader_loss=0.9", "motor_out=0.2", "drop_out=1"]
)
def test_committed_sweep_points_recompute(point: str) -> None:
    rows = json.loads(COMMITTED.read_text("utf-8"))
    fault, value = point.split("=")
    (want,) = [
        r for r in rows if (r["fault"], r["value"], r["policy"]) == (fault, float(value), "expert")
    ]
    (job,) = [
        j
        for j in fault_study.jobs(episodes=want["episodes"], seed=want["seed"])
        if (j.scenario_label, j.policy_label) == (point, "expert")
    ]
    got, _ = run_pair(job)
    for key in ("formation_error_rms_final", "centroid_error_rms_final", "return", "crashed"):
        assert got[key]["mean"] == pytest.approx(want[key]["mean"], rel=ANALYTIC_RTOL), key


def test_docs_table_shows_every_committed_point() -> None:
    sys.path.insert(0, str(ROOT / "docs"))
    try:
        import hooks
    finally:
        sys.path.pop(0)
    table = hooks.faults_table(COMMITTED)
    rows = json.loads(COMMITTED.read_text("utf-8"))
    assert len(table.splitlines()) == 2 + len({(r["fault"], r["value"]) for r in rows})
    e = next(r for r in rows if (r["fault"], r["value"], r["policy"]) == ("delay", 0.1, "expert"))
    assert f"{e['centroid_error_rms_final']['mean']:.3g}" in table


def test_run_writes_the_rows_and_the_figure(tmp_path, monkeypatch) -> None:
    sweep = {"loss": ((0.5,), "probability", fault_study.SWEEPS["neighbour_loss"][2])}
    monkeypatch.setattr(fault_study, "SWEEPS", sweep)
    monkeypatch.setattr(fault_study, "QUICK", {"time": {"duration": 1.0}})
    rows = fault_study.run(tmp_path, episodes=2, quick=True)
    assert [(r["fault"], r["value"], r["policy"]) for r in rows] == [
        ("loss", 0.5, "expert"),
        ("loss", 0.5, "linear-consensus"),
    ]
    assert json.loads((tmp_path / "faults.json").read_text()) == rows
    assert (tmp_path / "faults.png").stat().st_size > 1000
