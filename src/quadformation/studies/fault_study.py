"""The fault study: the expert's error against packet loss, delay and graph switching.

``quadformation faults --out results/faults`` flies the expert (and, for
reference, the linear consensus law) on the paper's setup with one fault
dimension varied at a time:

* ``loss``: ``packet_loss`` = ``leader_loss`` = p, every link;
* ``neighbour_loss``: ``packet_loss`` = p, leader links intact;
* ``leader_loss``: ``leader_loss`` = p, neighbour links intact;
* ``delay``: ``delay`` = ``leader_delay`` = d seconds, every link;
* ``motor_out``: agent 2's thrust capped at a fraction of T_max from 10 s on;
* ``drop_out``: agent k leaves the team at 10 s.

Each point is a benchmark pair (:func:`quadformation.studies.benchmark.run_pair`):
``episodes`` episodes seeded ``seed + k``, the benchmark's metrics, the mean
and its 95 % interval. It writes ``faults.json`` (the rows) and
``faults.png`` (final-10 s RMS errors against each fault), and runs on any
backend of :mod:`quadformation.studies.backends`. ``docs/faults.md`` shows the
committed run.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..scenario import load_scenario
from . import backends
from .benchmark import PairJob, run_pair

FAIL_TIME = 10.0  # s, when the failures of the sweep happen


def _comms(*keys: str):
    return lambda v: {"comms": {k: v for k in keys}}


def _motor_out(v: float) -> dict[str, Any]:
    if v >= 1.0:
        return {}
    return {"failures": [{"agent": 2, "time": FAIL_TIME, "kind": "motor_out", "fraction": v}]}


def _drop_out(v: float) -> dict[str, Any]:
    return {"failures": [{"agent": int(v), "time": FAIL_TIME, "kind": "drop_out"}]}


#: Fault dimension -> (the values swept, their unit or meaning, value -> scenario overrides).
SWEEPS: dict[str, tuple[tuple[float, ...], str, Any]] = {
    "loss": ((0.0, 0.1, 0.3, 0.6, 0.8, 0.9), "probability", _comms("packet_loss", "leader_loss")),
    "neighbour_loss": ((0.0, 0.3, 0.6, 0.9), "probability", _comms("packet_loss")),
    "leader_loss": ((0.0, 0.3, 0.6, 0.9), "probability", _comms("leader_loss")),
    "delay": ((0.0, 0.01, 0.02, 0.05, 0.1, 0.2), "s", _comms("delay", "leader_delay")),
    "motor_out": ((1.0, 0.5, 0.3, 0.26, 0.2), "fraction of T_max", _motor_out),
    "drop_out": ((0, 1, 2), "agent", _drop_out),
}
POLICIES = ("expert", "linear-consensus")
QUICK = {"time": {"duration": 12.0}}


def jobs(
    episodes: int = 4,
    seed: int = 0,
    policies: Sequence[str] = POLICIES,
    overrides: dict[str, Any] | None = None,
) -> list[PairJob]:
    """One benchmark pair per (fault dimension, value, policy), on the paper's setup."""
    out = []
    for name, (values, _, make) in SWEEPS.items():
        for v in values:
            sc = load_scenario("paper", **make(v), **(overrides or {}))
            label = f"{name}={v:g}"
            out.extend(PairJob(sc, label, p, p, episodes, seed) for p in policies)
    return out


def run(
    out: str | Path,
    *,
    episodes: int = 4,
    seed: int = 0,
    quick: bool = False,
    backend: str = "local",
    address: str | None = None,
    plot: bool = True,
) -> list[dict[str, Any]]:
    """Run the sweep; write ``faults.json`` (and ``faults.png``) in ``out``."""
    todo = jobs(episodes, seed, overrides=QUICK if quick else None)
    results = backends.run(run_pair, todo, backend=backend, address=address)
    rows = []
    for job, (row, _) in zip(todo, results, strict=True):
        name, value = job.scenario_label.split("=")
        row = {"fault": name, "value": float(value), **row}
        row.pop("per_episode")
        rows.append(row)
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    (d / "faults.json").write_text(json.dumps(rows, indent=2, allow_nan=False) + "\n")
    if plot:
        write_plot(rows, d / "faults.png")
    return rows


def write_plot(rows: Sequence[dict[str, Any]], path: str | Path, dpi: int = 110) -> Path:
    """Final-10 s RMS E_f and E_c against each fault, one panel per dimension."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(17.0, 3.4))
    axes = fig.subplots(1, len(SWEEPS), squeeze=False)[0]
    for ax, (name, (_, unit, _)) in zip(axes, SWEEPS.items(), strict=True):
        for policy, style in zip(POLICIES, ("-", "--"), strict=True):
            pts = [r for r in rows if r["fault"] == name and r["policy"] == policy]
            if not pts:
                continue
            x = [r["value"] for r in pts]
            for key, label in (
                ("formation_error_rms_final", "E_f"),
                ("centroid_error_rms_final", "E_c"),
            ):
                y = [r[key]["mean"] for r in pts]
                ax.plot(x, y, style, marker="o", ms=3, label=f"{policy} {label}")
        ax.set_yscale("log")
        ax.set_xlabel(f"{name.replace('_', ' ')} ({unit})")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("final-10 s RMS error (m)")
    axes[-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    return Path(path)
