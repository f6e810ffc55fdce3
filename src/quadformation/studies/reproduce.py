"""Reproduce Section 4 of the paper: a grid of configurations, metrics, tables, figures.

:func:`reproduce` runs every configuration of the grid

    gains ("paper", "fast_attitude") × plant ("coupled", "ideal")
        × Φ_d derivative source ("none", "levant", "linear")
        × control period T_c (1, 5, 10 ms)

on the ``"paper"`` scenario (the ideal plant has no attitude loop, so it runs once
per gains and period with derivative "n/a"), and writes to ``out``::

    metrics.json             one row per configuration + a provenance block
    metrics.md               the same as a markdown table
    gain_sweep.{json,md}     attitude-gain sweep of :func:`attitude_gain_sweep`
    observer_sweep.{json,md} attitude-observer sweep of :func:`observer_gain_sweep`
    torque_reading.{json,md} Table 1's attitude disturbance read as a torque
    observer_conditions.{json,md}
                             (21)/(31) checked on the measured disturbance rates
    observer_accuracy.{json,md}
                             observer errors against the discretisation floor
    figures/<label>/fig2..fig7_*.png   the paper's Figures 2-7 per headline run
    figures/error_vs_time.png          max(E_f, E_c) of the headline runs

Every number in docs/reproduction.md comes from these files. The tables are
drawn by :mod:`quadformation.studies.reproduce_tables`, the figures by
:mod:`quadformation.studies.reproduce_plots` (their names are re-exported here).
matplotlib (Agg) and tqdm are imported lazily; the module imports with numpy alone.
"""

from __future__ import annotations

import json
import math
import shlex
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..control.gains import PRESETS, check_observer_gains
from ..scenario import load_scenario
from ..task import metrics
from . import progress as progress_bars
from .reproduce_plots import plot_error_vs_time, plot_rollout
from .reproduce_tables import (
    TABLE_COLUMNS,  # noqa: F401  (re-exported)
    format_gain_sweep,
    format_observer_accuracy,
    format_observer_conditions,
    format_observer_sweep,
    format_table,
    format_torque_reading,
    ms,
)
from .rollout import PLANTS as rollout_plants
from .rollout import Rollout, simulate

GAINS = ("paper", "fast_attitude")
PLANTS = tuple(rollout_plants)  # "coupled", "ideal": simulate's plants
DERIVATIVES = ("none", "levant", "linear")
CONTROL_PERIODS = (0.001, 0.005, 0.01)  # s
QUICK_DURATION = 20.0  # s
WINDOW = metrics.FINAL_WINDOW  # s, final window of Rollout.metrics()
NO_DERIVATIVE = "n/a"  # label of the ideal plant's derivative source

# The configurations drawn as the paper's Figures 2-7; the first two are the headline.
FIGURE_CONFIGS = (
    ("fast_attitude", "coupled", "none", 0.01),
    ("paper", "coupled", "none", 0.01),
    ("paper", "ideal", NO_DERIVATIVE, 0.01),
)
SWEEP_A_P = (3.5, 25.0, 100.0, 400.0, 1600.0)  # attitude gain a_p of (32)
# Attitude observer (30) gains (ρ1, ρ2) and the scenarios of observer_gain_sweep().
SWEEP_RHO = ((5.0, 2.0), (10.0, 20.0), (20.0, 50.0), (30.0, 100.0), (30.0, 200.0), (40.0, 400.0))
SWEEP_SCENARIOS = ("paper", "hexagon_ring", "randomized_params")


@dataclass(frozen=True)
class Config:
    """One configuration of the grid. ``derivative`` is "n/a" for the ideal plant."""

    gains: str
    plant: str
    derivative: str
    control_period: float  # s

    @property
    def label(self) -> str:
        """File-system label, e.g. ``fast_attitude_coupled_none_10ms``."""
        d = "na" if self.derivative == NO_DERIVATIVE else self.derivative
        return f"{self.gains}_{self.plant}_{d}_{ms(self.control_period)}ms"

    @property
    def title(self) -> str:
        """Human label, e.g. ``gains=fast_attitude, plant=coupled, Φ̇_d: none, Tc=10 ms``."""
        return (
            f"gains={self.gains}, plant={self.plant}, Φ_d derivative: {self.derivative}, "
            f"Tc={ms(self.control_period)} ms"
        )


def configurations(quick: bool = False) -> list[Config]:
    """The grid (``quick``: control period 10 ms only)."""
    periods = (0.01,) if quick else CONTROL_PERIODS
    out = []
    for g in GAINS:
        for plant in PLANTS:
            derivs = DERIVATIVES if plant == "coupled" else (NO_DERIVATIVE,)
            for d in derivs:
                for tc in periods:
                    out.append(Config(g, plant, d, tc))
    return out


def run_configuration(cfg: Config, *, duration: float | None = None) -> Rollout:
    """Run one configuration on the ``"paper"`` scenario."""
    return simulate(
        "paper",
        plant=cfg.plant,
        gains=cfg.gains,
        derivative=None if cfg.derivative == NO_DERIVATIVE else cfg.derivative,
        control_period=cfg.control_period,
        duration=duration,
    )


def reproduce(out: str | Path, *, quick: bool = False, progress: bool = True) -> dict[str, Any]:
    """Run the reproduction grid and write metrics, tables and figures under ``out``.

    Args:
        out: output directory (created).
        quick: control period 10 ms only and a 20 s duration (for tests).
        progress: show a tqdm bar over the runs (no bar if tqdm is missing).

    Returns:
        ``{"meta", "rows", "gain_sweep", "observer_sweep", "torque_reading",
        "observer_conditions", "observer_accuracy"}``;
        ``meta`` and ``rows`` are what ``metrics.json`` holds.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    duration = QUICK_DURATION if quick else None
    grid = configurations(quick)
    meta = _meta(out, quick, duration)

    rows: list[dict[str, Any]] = []
    kept: dict[Config, Rollout] = {}
    keep = {Config(*c) for c in FIGURE_CONFIGS}
    for cfg in _bar(grid, progress, "reproduction grid"):
        ro = run_configuration(cfg, duration=duration)
        rows.append(_row(cfg, ro))
        if cfg in keep:
            kept[cfg] = ro
    result: dict[str, Any] = {"meta": meta, "rows": rows}
    _write_json(out / "metrics.json", result)
    (out / "metrics.md").write_text(format_table(rows, meta), encoding="utf-8")

    sweep = attitude_gain_sweep(duration=duration, progress=progress)
    _write_json(out / "gain_sweep.json", {"meta": meta, "rows": sweep})
    (out / "gain_sweep.md").write_text(format_gain_sweep(sweep, meta), encoding="utf-8")

    obs_sweep = observer_gain_sweep(duration=duration, progress=progress)
    _write_json(out / "observer_sweep.json", {"meta": meta, "rows": obs_sweep})
    (out / "observer_sweep.md").write_text(format_observer_sweep(obs_sweep, meta), encoding="utf-8")

    torque = torque_reading(duration=duration, progress=progress)
    _write_json(out / "torque_reading.json", {"meta": meta, "rows": torque})
    (out / "torque_reading.md").write_text(format_torque_reading(torque, meta), encoding="utf-8")

    conditions = observer_conditions(kept)
    _write_json(out / "observer_conditions.json", {"meta": meta, "rows": conditions})
    (out / "observer_conditions.md").write_text(
        format_observer_conditions(conditions, meta), encoding="utf-8"
    )

    accuracy = observer_accuracy(kept)
    _write_json(out / "observer_accuracy.json", {"meta": meta, "rows": accuracy})
    (out / "observer_accuracy.md").write_text(
        format_observer_accuracy(accuracy, meta), encoding="utf-8"
    )

    fig_dir = out / "figures"
    for cfg in _bar(list(kept), progress, "figures"):
        plot_rollout(kept[cfg], fig_dir / cfg.label, cfg.title)
    plot_error_vs_time({cfg.title: kept[cfg] for cfg in kept}, fig_dir / "error_vs_time.png")

    result.update(
        gain_sweep=sweep,
        observer_sweep=obs_sweep,
        torque_reading=torque,
        observer_conditions=conditions,
        observer_accuracy=accuracy,
    )
    return result


# ----------------------------------------------------------------- experiments
def attitude_gain_sweep(
    a_p_values: Sequence[float] = SWEEP_A_P,
    *,
    base: str = "fast_attitude",
    control_period: float = 0.01,
    duration: float | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Sweep the attitude gain a_p of (32) with a_d = 2√a_p, coupled plant.

    Every other gain (position loop, attitude observer ρ1, ρ2, derivative source)
    is the ``base`` preset's. One row per a_p with the rollout's metrics.
    """
    rows = []
    for a_p in _bar(list(a_p_values), progress, "attitude gain sweep"):
        a_d = 2.0 * math.sqrt(a_p)
        g = PRESETS[base].replace(a_p=float(a_p), a_d=a_d)
        ro = simulate(
            "paper",
            plant="coupled",
            gains=g,
            control_period=control_period,
            duration=duration,
        )
        rows.append(
            {
                "base": base,
                "a_p": float(a_p),
                "a_d": a_d,
                "rho1": g.rho1,
                "rho2": g.rho2,
                "control_period": control_period,
                **ro.metrics(WINDOW),
            }
        )
    return rows


def observer_gain_sweep(
    rho_values: Sequence[tuple[float, float]] = SWEEP_RHO,
    scenarios: Sequence[str] = SWEEP_SCENARIOS,
    *,
    base: str = "fast_attitude",
    control_period: float = 0.01,
    duration: float | None = None,
    seed: int = 0,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Sweep the attitude observer (30) gains ρ1, ρ2 over several scenarios, coupled plant.

    Every other gain (position loop, attitude loop, position observer, derivative
    source, cone limit) is the ``base`` preset's; each scenario runs for its own
    duration (or ``duration``) with randomisation ``seed``. One row per
    (scenario, ρ1, ρ2) with the rollout's metrics, grouped by scenario.
    """
    cases = [(name, rho) for name in scenarios for rho in rho_values]
    rows = []
    for name, (rho1, rho2) in _bar(cases, progress, "observer gain sweep"):
        g = PRESETS[base].replace(rho1=float(rho1), rho2=float(rho2))
        ro = simulate(
            name,
            plant="coupled",
            gains=g,
            control_period=control_period,
            duration=duration,
            seed=seed,
        )
        rows.append(
            {
                "base": base,
                "scenario": name,
                "n_agents": ro.scenario.n_agents,
                "seed": seed,
                "rho1": g.rho1,
                "rho2": g.rho2,
                "control_period": control_period,
                **ro.metrics(WINDOW),
            }
        )
    return rows


def torque_reading(
    *, control_period: float = 0.01, duration: float | None = None, progress: bool = False
) -> list[dict[str, Any]]:
    """Table 1's attitude disturbance read literally, as a torque (N·m), coupled plant.

    Runs ``load_scenario("paper").replace(disturbance={"attitude_unit": "torque"})``
    with each preset and reports the metrics and the measured rate of d'.
    """
    sc = load_scenario("paper").replace(disturbance={"attitude_unit": "torque"})
    rows = []
    for g in _bar(list(GAINS), progress, "torque reading"):
        ro = simulate(
            sc, plant="coupled", gains=g, control_period=control_period, duration=duration
        )
        rate = _max_rate(ro.t, ro.dprime_true)
        problems = check_observer_gains(
            PRESETS[g],
            position_rate_bound=_max_rate(ro.t, ro.delta_true),
            attitude_rate_bound=rate,
            warn=False,
        )
        rows.append(
            {
                "gains": g,
                "plant": "coupled",
                "derivative": PRESETS[g].derivative,
                "control_period": control_period,
                "attitude_unit": "torque",
                "max_abs_dprime": _max_abs(ro.dprime_true),
                "max_rate_dprime": rate,
                "condition_31_holds": not any(p.startswith("(31)") for p in problems),
                "problems": problems,
                **ro.metrics(WINDOW),
            }
        )
    return rows


def observer_conditions(rollouts: dict[Config, Rollout]) -> list[dict[str, Any]]:
    """Check (21) and (31) on the measured rates of the true lumped disturbances.

    For each preset, the rate bounds M2 (of δ) and L2 (of d') are the largest
    |finite difference| over agents and axes of ``delta_true`` / ``dprime_true``,
    over the whole run and over the final window, from each rollout given, and
    from Table 1 alone (max amplitude × frequency, no controller term).
    """
    rows: list[dict[str, Any]] = []
    sc = load_scenario("paper")
    table1 = {
        "position": _sinusoid_rate_bound(sc.position_disturbance),
        "attitude": _sinusoid_rate_bound(sc.attitude_disturbance),
    }
    # (rates from, window, M2, L2, steady state, presets to check)
    sources: list[tuple[str, str, float, float, bool, tuple[str, ...]]] = [
        ("Table 1 (analytic, no τ term)", "-", table1["position"], table1["attitude"], True, GAINS)
    ]
    for cfg, ro in rollouts.items():
        diverged = bool(ro.metrics(WINDOW)["diverged"])
        fin = metrics.final_window(ro.t, WINDOW)
        # d' of the ideal plant has no τ term: its rates bound both presets' observers.
        presets = GAINS if cfg.plant == "ideal" else (cfg.gains,)
        sources.append(
            (
                cfg.title,
                "overall",
                _max_rate(ro.t, ro.delta_true),
                _max_rate(ro.t, ro.dprime_true),
                True,
                presets,
            )
        )
        sources.append(
            (
                cfg.title,
                f"final {WINDOW:g} s",
                _max_rate(ro.t[fin], ro.delta_true[fin]),
                _max_rate(ro.t[fin], ro.dprime_true[fin]),
                not diverged,
                presets,
            )
        )
    for name, window, m2, l2, meaningful, check in sources:
        for preset in check:
            g = PRESETS[preset]
            problems = check_observer_gains(
                g, position_rate_bound=m2, attitude_rate_bound=l2, warn=False
            )
            rows.append(
                {
                    "gains": preset,
                    "rates_from": name,
                    "window": window,
                    "steady_state": meaningful,
                    "lambda1": g.lambda1,
                    "lambda2": g.lambda2,
                    "rho1": g.rho1,
                    "rho2": g.rho2,
                    "position_rate_bound": m2,
                    "attitude_rate_bound": l2,
                    "condition_21_holds": not any(p.startswith("(21)") for p in problems),
                    "condition_31_holds": not any(p.startswith("(31)") for p in problems),
                    "problems": problems,
                }
            )
    return rows


def observer_accuracy(rollouts: dict[Config, Rollout]) -> list[dict[str, Any]]:
    """Observer error against the signal and the discretisation floor, final window.

    Per rollout and channel (position δ, attitude d'): per-component RMS of the
    true signal and of the error, the largest per-component mean error (bias),
    and the per-step resolution of the discrete observer: λ2·Tc for (20) (run at
    the control period by the expert) and ρ2·h for (30) (run at the physics step
    h by the world in acceleration mode). Empty for a diverged run.
    """
    rows = []
    for cfg, ro in rollouts.items():
        fin = metrics.final_window(ro.t, WINDOW)
        diverged = bool(ro.metrics(WINDOW)["diverged"])
        g = PRESETS[cfg.gains]
        h = ro.scenario.time.physics_step
        for channel, est, true, floor, ok in (
            ("position δ (20)", ro.delta_hat, ro.delta_true, g.lambda2 * cfg.control_period, True),
            ("attitude d' (30)", ro.dprime_hat, ro.dprime_true, g.rho2 * h, cfg.plant != "ideal"),
        ):
            err = (est - true)[fin]
            if diverged or not ok:
                stats = dict.fromkeys(("signal_rms", "error_rms", "max_bias"), None)
            else:
                stats = {
                    "signal_rms": float(np.sqrt(np.nanmean(true[fin] ** 2))),
                    "error_rms": float(np.sqrt(np.nanmean(err**2))),
                    "max_bias": float(np.nanmax(np.abs(np.nanmean(err, axis=0)))),
                }
            rows.append(
                {
                    "configuration": cfg.title,
                    "gains": cfg.gains,
                    "plant": cfg.plant,
                    "channel": channel,
                    "step_resolution": floor,
                    "diverged": diverged,
                    "observer_run": ok,
                    **stats,
                }
            )
    return rows


# ------------------------------------------------------------------ helpers
def _bar(items: list[Any], enabled: bool, desc: str) -> Iterator[Any]:
    return progress_bars.iterate(items, desc, "run", enabled)


def _row(cfg: Config, ro: Rollout) -> dict[str, Any]:
    row = {
        "gains": cfg.gains,
        "plant": cfg.plant,
        "derivative": cfg.derivative,
        "control_period": cfg.control_period,
        **ro.metrics(WINDOW),
    }
    if cfg.plant == "ideal":
        row["notes"] = "ideal plant: no attitude loop, observer (30) not run, no torque"
    return row


def _max_rate(t: np.ndarray, x: np.ndarray) -> float:
    """Largest |Δx/Δt| over time, agents and axes, ignoring non-finite samples."""
    if len(t) < 2:
        return float("nan")
    dx = np.diff(x, axis=0) / np.diff(t).reshape(-1, *([1] * (x.ndim - 1)))
    dx = np.abs(dx[np.isfinite(dx)])
    return float(dx.max()) if dx.size else float("nan")


def _max_abs(x: np.ndarray) -> float:
    x = np.abs(x[np.isfinite(x)])
    return float(x.max()) if x.size else float("nan")


def _sinusoid_rate_bound(channel: Any) -> float:
    """max over axes of Σ amplitude·frequency of a channel's sinusoids (Table 1)."""
    total = np.zeros(3)
    for comp in getattr(channel, "components", ()):
        amp = np.asarray(getattr(comp, "amplitude", np.zeros(3)), dtype=np.float64)
        freq = np.asarray(getattr(comp, "frequency", np.zeros(3)), dtype=np.float64)
        total = total + np.abs(amp * freq)
    return float(total.max())


def _meta(out: Path, quick: bool, duration: float | None) -> dict[str, Any]:
    sc = load_scenario("paper")
    argv = getattr(sys, "orig_argv", sys.argv)
    return {
        "package": "quadformation",
        "package_version": __version__,
        "numpy_version": np.__version__,
        "python_version": sys.version.split()[0],
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "command": shlex.join(argv),
        "call": f"reproduce({str(out)!r}, quick={quick})",
        "scenario": "paper",
        "quick": quick,
        "duration": duration if duration is not None else sc.time.duration,
        "physics_step": sc.time.physics_step,
        "integrator": sc.time.integrator,
        "metrics_window": WINDOW,
        "divergence_error": metrics.DIVERGENCE_ERROR,
    }


def _write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(_clean(obj), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


__all__ = [
    "CONTROL_PERIODS",
    "DERIVATIVES",
    "FIGURE_CONFIGS",
    "GAINS",
    "PLANTS",
    "Config",
    "attitude_gain_sweep",
    "configurations",
    "format_observer_sweep",
    "format_table",
    "observer_accuracy",
    "observer_conditions",
    "observer_gain_sweep",
    "plot_error_vs_time",
    "plot_rollout",
    "reproduce",
    "run_configuration",
    "torque_reading",
]
