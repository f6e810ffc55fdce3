"""Reproduce Section 4 of the paper: a grid of configurations, metrics, tables, figures.

:func:`reproduce` runs every configuration of the grid

    gains ("paper", "default") × plant ("coupled", "ideal")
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

Every number in docs/reproduction.md comes from these files. matplotlib (Agg)
and tqdm are imported lazily; the module imports with numpy alone.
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

from . import __version__, metrics
from . import progress as progress_bars
from .control.gains import PRESETS, check_observer_gains
from .rollout import PLANTS as rollout_plants
from .rollout import Rollout, simulate
from .scenario import load_scenario

GAINS = ("paper", "default")
PLANTS = tuple(rollout_plants)  # "coupled", "ideal": simulate's plants
DERIVATIVES = ("none", "levant", "linear")
CONTROL_PERIODS = (0.001, 0.005, 0.01)  # s
QUICK_DURATION = 20.0  # s
WINDOW = metrics.FINAL_WINDOW  # s, final window of Rollout.metrics()
NO_DERIVATIVE = "n/a"  # label of the ideal plant's derivative source

# The configurations drawn as the paper's Figures 2-7; the first two are the headline.
FIGURE_CONFIGS = (
    ("default", "coupled", "none", 0.01),
    ("paper", "coupled", "none", 0.01),
    ("paper", "ideal", NO_DERIVATIVE, 0.01),
)
SWEEP_A_P = (3.5, 25.0, 100.0, 400.0, 1600.0)  # attitude gain a_p of (32)
# Attitude observer (30) gains (ρ1, ρ2) and the scenarios of observer_gain_sweep().
SWEEP_RHO = ((5.0, 2.0), (10.0, 20.0), (20.0, 50.0), (30.0, 100.0), (30.0, 200.0), (40.0, 400.0))
SWEEP_SCENARIOS = ("paper", "hexagon_ring", "randomized_params")

TABLE_COLUMNS = (
    "gains",
    "plant",
    "derivative",
    "Tc ms",
    "T*5cm s",
    "T*1cm s",
    "RMS E_f final m",
    "RMS E_c final m",
    "RMS obs err δ",
    "RMS obs err d'",
    "peak T N",
    "peak tilt deg",
    "peak |τ|",
    "min sep m",
    "diverged / crash reason",
)


@dataclass(frozen=True)
class Config:
    """One configuration of the grid. ``derivative`` is "n/a" for the ideal plant."""

    gains: str
    plant: str
    derivative: str
    control_period: float  # s

    @property
    def label(self) -> str:
        """File-system label, e.g. ``default_coupled_none_10ms``."""
        d = "na" if self.derivative == NO_DERIVATIVE else self.derivative
        return f"{self.gains}_{self.plant}_{d}_{_ms(self.control_period)}ms"

    @property
    def title(self) -> str:
        """Human label, e.g. ``gains=default, plant=coupled, Φ̇_d: none, Tc=10 ms``."""
        return (
            f"gains={self.gains}, plant={self.plant}, Φ_d derivative: {self.derivative}, "
            f"Tc={_ms(self.control_period)} ms"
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
    base: str = "default",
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
    base: str = "default",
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


def format_observer_accuracy(
    rows: Sequence[dict[str, Any]], meta: dict[str, Any] | None = None
) -> str:
    """The observer accuracy rows as a markdown table."""
    cols = (
        "configuration",
        "channel",
        "per-step resolution",
        "RMS true signal",
        "RMS error",
        "max |mean error|",
        "note",
    )
    lines = _md_head(cols)
    for r in rows:
        note = (
            "diverged"
            if r["diverged"]
            else ("observer not run (ideal plant)" if not r["observer_run"] else "")
        )
        cells = [
            r["configuration"],
            r["channel"],
            _num(r["step_resolution"]),
            _num(r["signal_rms"]),
            _num(r["error_rms"]),
            _num(r["max_bias"]),
            note,
        ]
        lines.append(_md_row(cells))
    note = (
        f"\n\nPer-component values (m/s² for δ, rad/s² for d') over the final {WINDOW:g} s."
        " Per-step resolution: λ2·Tc for the position observer (20), ρ2·h (physics step h)"
        " for the attitude observer (30).\n"
    )
    return _header(meta, "Observer accuracy") + "\n".join(lines) + note


# ------------------------------------------------------------------- tables
def format_table(rows: Sequence[dict[str, Any]], meta: dict[str, Any] | None = None) -> str:
    """The grid as a markdown table (None as "—", convergence never reached as "never")."""
    lines = _md_head(TABLE_COLUMNS)
    for r in rows:
        ideal = r["plant"] == "ideal"
        cells = [
            r["gains"],
            r["plant"],
            r["derivative"],
            _ms(r["control_period"]),
            _time(r["convergence_time_5cm"]),
            _time(r["convergence_time_1cm"]),
            _num(r["formation_error_rms_final"]),
            _num(r["centroid_error_rms_final"]),
            _num(r["observer_error_rms_position"]),
            "n/a" if ideal else _num(r["observer_error_rms_attitude"]),
            _num(r["peak_thrust"]),
            _num(r["peak_tilt_deg"], 3),
            "n/a" if ideal else _num(r["peak_torque"]),
            _num(r["min_separation"]),
            _status(r),
        ]
        lines.append(_md_row(cells))
    return _header(meta, "Reproduction grid") + "\n".join(lines) + "\n" + _TABLE_NOTES


_TABLE_NOTES = f"""
T*: first time after which max(E_f, E_c) stays below 5 cm / 1 cm to the end
("never": not below at the end, or the run crashed). RMS over the final
{WINDOW:g} s; E_f formation error, E_c centroid error (m). Observer errors: RMS over
the final window of ‖δ̂ − δ‖ (m/s², all agents and axes) and ‖d̂' − d'‖ (rad/s²)
over the samples with an estimate.
peak |τ| is the largest rotor-force difference τ of (32) (N). Ideal plant: no
attitude loop, so no attitude observer and no torque ("n/a"). Diverged: crashed,
non-finite, or steady error above {metrics.DIVERGENCE_ERROR:g} m; for a crashed run
the "final window" is the last {WINDOW:g} s before the crash (or the whole run).
"""


def format_gain_sweep(rows: Sequence[dict[str, Any]], meta: dict[str, Any] | None = None) -> str:
    """The attitude-gain sweep as a markdown table."""
    cols = (
        "a_p",
        "a_d",
        "ρ1",
        "ρ2",
        "Tc ms",
        "T*5cm s",
        "T*1cm s",
        "RMS E_f final m",
        "RMS E_c final m",
        "peak tilt deg",
        "peak |τ|",
        "diverged / crash reason",
    )
    lines = _md_head(cols)
    for r in rows:
        cells = [
            f"{r['a_p']:g}",
            f"{r['a_d']:.3g}",
            f"{r['rho1']:g}",
            f"{r['rho2']:g}",
            _ms(r["control_period"]),
            _time(r["convergence_time_5cm"]),
            _time(r["convergence_time_1cm"]),
            _num(r["formation_error_rms_final"]),
            _num(r["centroid_error_rms_final"]),
            _num(r["peak_tilt_deg"], 3),
            _num(r["peak_torque"]),
            _status(r),
        ]
        lines.append(_md_row(cells))
    base = rows[0]["base"] if rows else "default"
    note = (
        f"\n\nCoupled plant, a_d = 2√a_p, every other gain from the {base!r} preset "
        "(position loop and position observer as printed; attitude observer ρ1, ρ2 as shown).\n"
    )
    return _header(meta, "Attitude-gain sweep") + "\n".join(lines) + note


def format_observer_sweep(
    rows: Sequence[dict[str, Any]], meta: dict[str, Any] | None = None
) -> str:
    """The attitude-observer sweep as a markdown table."""
    cols = (
        "scenario",
        "ρ1",
        "ρ2",
        "Tc ms",
        "T*5cm s",
        "T*1cm s",
        "RMS E_f final m",
        "RMS E_c final m",
        "RMS obs err d'",
        "duration s",
        "diverged / crash reason",
    )
    lines = _md_head(cols)
    for r in rows:
        cells = [
            r["scenario"],
            f"{r['rho1']:g}",
            f"{r['rho2']:g}",
            _ms(r["control_period"]),
            _time(r["convergence_time_5cm"]),
            _time(r["convergence_time_1cm"]),
            _num(r["formation_error_rms_final"]),
            _num(r["centroid_error_rms_final"]),
            _num(r["observer_error_rms_attitude"]),
            f"{r['duration']:g}",
            _status(r),
        ]
        lines.append(_md_row(cells))
    base = rows[0]["base"] if rows else "default"
    seed = rows[0]["seed"] if rows else 0
    note = (
        f"\n\nCoupled plant, every gain except ρ1, ρ2 from the {base!r} preset, seed {seed};"
        f" each scenario at its own duration. RMS over the final {WINDOW:g} s; RMS obs err d':"
        " ‖d̂' − d'‖ (rad/s², all agents and axes) over that window.\n"
    )
    return _header(meta, "Attitude-observer sweep") + "\n".join(lines) + note


def format_torque_reading(
    rows: Sequence[dict[str, Any]], meta: dict[str, Any] | None = None
) -> str:
    """The torque reading of Table 1's attitude disturbance as a markdown table."""
    cols = (
        "gains",
        "Tc ms",
        "max |d'| rad/s²",
        "max |ḋ'| rad/s³",
        "ρ2",
        "(31) holds",
        "T*5cm s",
        "RMS E_f final m",
        "peak tilt deg",
        "diverged / crash reason",
    )
    lines = _md_head(cols)
    for r in rows:
        cells = [
            r["gains"],
            _ms(r["control_period"]),
            _num(r["max_abs_dprime"]),
            _num(r["max_rate_dprime"]),
            f"{PRESETS[r['gains']].rho2:g}",
            "yes" if r["condition_31_holds"] else "no",
            _time(r["convergence_time_5cm"]),
            _num(r["formation_error_rms_final"]),
            _num(r["peak_tilt_deg"], 3),
            _status(r),
        ]
        lines.append(_md_row(cells))
    note = (
        '\n\nScenario `paper` with `disturbance.attitude_unit = "torque"`: d of Table 1 in N·m,'
        " divided by the true inertia. Coupled plant, derivative source of the preset."
        " max |ḋ'|: largest finite difference of the true lumped d' over the run.\n"
    )
    return _header(meta, "Table 1 attitude disturbance read as a torque") + "\n".join(lines) + note


def format_observer_conditions(
    rows: Sequence[dict[str, Any]], meta: dict[str, Any] | None = None
) -> str:
    """The observer gain conditions as a markdown table."""
    cols = (
        "gains",
        "rates from",
        "window",
        "M2 = max|δ̇| m/s³",
        "(21) λ1, λ2",
        "(21) holds",
        "L2 = max|ḋ'| rad/s³",
        "(31) ρ1, ρ2",
        "(31) holds",
    )
    lines = _md_head(cols)
    for r in rows:
        flag = "" if r["steady_state"] else " (diverged run: no steady state)"
        cells = [
            r["gains"],
            r["rates_from"],
            r["window"] + flag,
            _num(r["position_rate_bound"]),
            f"{r['lambda1']:g}, {r['lambda2']:g}",
            "yes" if r["condition_21_holds"] else "no",
            _num(r["attitude_rate_bound"]),
            f"{r['rho1']:g}, {r['rho2']:g}",
            "yes" if r["condition_31_holds"] else "no",
        ]
        lines.append(_md_row(cells))
    note = (
        "\n\nRates: largest |finite difference| over agents and axes of the logged true lumped"
        " disturbances (sampled at Tc). Conditions as in `control.gains.observer_condition`:"
        " k2 > bound and k1 > √(2/(k2 − bound))·(k2 + bound).\n"
    )
    return _header(meta, "Observer gain conditions (21)/(31)") + "\n".join(lines) + note


# ------------------------------------------------------------------ figures
def plot_rollout(ro: Rollout, directory: str | Path, title: str, *, dpi: int = 110) -> list[Path]:
    """The paper's Figures 2-7 for one rollout, as PNGs in ``directory``.

    A crashed or diverged run is drawn up to its last finite sample, with the
    crash time and reason in every title and a vertical line at the crash.
    Positions are labelled x, y, z (world frame, z up); legends sit outside the
    axes so they cover no data.
    """
    plt = _pyplot()
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    sc = ro.scenario
    n = sc.n_agents
    ok = np.all(np.isfinite(ro.positions.reshape(len(ro.t), -1)), axis=1)
    last = int(np.flatnonzero(ok)[-1]) + 1 if ok.any() else 1
    t = ro.t[:last]
    pos = ro.positions[:last]
    ref = ro.reference[:last]
    status = _status(ro.metrics(WINDOW))
    full_title = f"{title}\n{'DIVERGED: ' + status if status != 'no' else 'converged'}"
    crash_t = float(ro.t[-1]) if ro.crashed else None
    colors = [f"C{i}" for i in range(n)]
    paths = []

    def mark_crash(ax: Any) -> None:
        if crash_t is not None:
            ax.axvline(crash_t, color="red", lw=1.0, ls=":", label=f"crash ({ro.crashed})")

    def save(fig: Any, name: str) -> None:
        if fig.get_layout_engine() is None:
            fig.tight_layout()
        p = directory / name
        fig.savefig(p, dpi=dpi)
        plt.close(fig)
        paths.append(p)

    # Figure 2: 3-D trajectories.
    fig = plt.figure(figsize=(8.5, 6.0), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    for i in range(n):
        ax.plot(
            pos[:, i, 0], pos[:, i, 1], pos[:, i, 2], color=colors[i], lw=1.2, label=sc.agents[i]
        )
        ax.scatter(*pos[0, i], color=colors[i], marker="o", s=30)
        ax.scatter(*pos[-1, i], color=colors[i], marker="x", s=30)
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1.0, label="leader reference χ_d")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    fig.legend(loc="outside right upper", fontsize=9, title="o start, x end", title_fontsize=9)
    ax.set_title("Fig. 2: 3-D trajectories\n" + full_title, fontsize=9)
    save(fig, "fig2_trajectories_3d.png")

    # Figure 3: positions.
    fig, axes = plt.subplots(3, 1, figsize=(9.0, 7.0), sharex=True, layout="constrained")
    for k, (ax, name) in enumerate(zip(axes, ("x", "y", "z"), strict=True)):
        for i in range(n):
            ax.plot(t, pos[:, i, k], color=colors[i], lw=1.1, label=sc.agents[i])
        ax.plot(t, ref[:, k], "k--", lw=1.0, label="leader reference χ_d")
        mark_crash(ax)
        ax.set_ylabel(f"{name} [m]")
        ax.grid(alpha=0.3)
    _outside_legend(fig, axes[0], loc="outside right upper")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Fig. 3: positions\n" + full_title, fontsize=9)
    save(fig, "fig3_positions.png")

    # Figure 4: attitudes.
    att = np.degrees(ro.attitudes[:last])
    fig, axes = plt.subplots(3, 1, figsize=(9.0, 7.0), sharex=True, layout="constrained")
    for k, (ax, name) in enumerate(zip(axes, ("φ", "θ", "ψ"), strict=True)):
        for i in range(n):
            ax.plot(t, att[:, i, k], color=colors[i], lw=1.1, label=sc.agents[i])
        mark_crash(ax)
        ax.set_ylabel(f"{name} [deg]")
        ax.grid(alpha=0.3)
    _outside_legend(fig, axes[0], loc="outside right upper")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Fig. 4: attitudes\n" + full_title, fontsize=9)
    save(fig, "fig4_attitudes.png")

    # Figure 5: adjacent distances along the graph edges.
    edges = sc.topology.edges()
    dist = metrics.adjacent_distances(pos, edges)
    side = (
        float(np.linalg.norm(sc.offsets[edges[0, 0]] - sc.offsets[edges[0, 1]]))
        if len(edges)
        else math.sqrt(3.0)
    )
    fig, ax = plt.subplots(figsize=(8.0, 4.5))
    for e, (i, j) in enumerate(edges):
        ax.plot(t, dist[:, e], lw=1.2, label=f"‖p_{i} − p_{j}‖ ({sc.agents[i]}–{sc.agents[j]})")
    ax.axhline(side, color="k", ls="--", lw=1.0, label=f"desired {side:.4g} m (√3)")
    mark_crash(ax)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Fig. 5: adjacent distances\n" + full_title, fontsize=9)
    save(fig, "fig5_adjacent_distances.png")

    # Figures 6 and 7: estimated vs true lumped disturbances. One style for every
    # panel (the column title names the agent): the raw estimate as a light band
    # (it chatters every sample), the true value thin black, its moving mean on top.
    ideal = ro.config.get("plant") == "ideal"
    for fname, est, true, sym, unit, figno, extra in (
        (
            "fig6_position_disturbances.png",
            ro.delta_hat,
            ro.delta_true,
            r"\delta",
            "m/s²",
            6,
            _resolution_note(ro),
        ),
        (
            "fig7_attitude_disturbances.png",
            ro.dprime_hat,
            ro.dprime_true,
            "d'",
            "rad/s²",
            7,
            "\n(ideal plant: no attitude loop, observer (30) not run, estimate ≡ 0)"
            if ideal
            else "",
        ),
    ):
        axes_names = ("x", "y", "z") if figno == 6 else (r"\phi", r"\theta", r"\psi")
        hat = r"\hat{\delta}" if figno == 6 else r"\hat{d}'"
        avg_s = 1.0  # s, moving mean that shows the estimate under its chatter
        avg = max(1, round(avg_s / float(ro.t[1] - ro.t[0]))) if len(ro.t) > 1 else 1
        fig, axes = plt.subplots(
            3, n, figsize=(11.0, 8.0), sharex=True, squeeze=False, layout="constrained"
        )
        for i in range(n):
            for k in range(3):
                ax = axes[k, i]
                ax.plot(
                    t,
                    est[:last, i, k],
                    color="tab:blue",
                    lw=0.7,
                    alpha=0.55,
                    zorder=1,
                    label=f"estimate ${hat}$, every sample (chatters)",
                )
                ax.plot(
                    t,
                    _moving_mean(est[:last, i, k], avg),
                    color="tab:orange",
                    lw=1.8,
                    zorder=4,
                    label=f"${hat}$, {avg_s:g} s moving mean",
                )
                # Solid and thin: the true d' chatters with the torque, and a dashed
                # line would turn it into a band hiding the moving mean.
                ax.plot(t, true[:last, i, k], color="k", lw=0.9, zorder=3, label=f"true ${sym}$")
                mark_crash(ax)
                ax.grid(alpha=0.3)
                if i == 0:
                    comp = sym[:-1] if sym.endswith("'") else sym
                    prime = "'" if sym.endswith("'") else ""
                    ax.set_ylabel(f"${comp}{prime}_{{{axes_names[k]}}}$ [{unit}]")
                if k == 0:
                    ax.set_title(sc.agents[i], fontsize=9)
                if k == 2:
                    ax.set_xlabel("time [s]")
                _robust_ylim(ax, t, true[:last, i, k], est[:last, i, k])
        _outside_legend(fig, axes[0, 0], loc="outside lower center", ncol=4)
        name = "position disturbances δ" if figno == 6 else "attitude lumped disturbances d'"
        fig.suptitle(f"Fig. {figno}: estimated vs true {name}\n{full_title}{extra}", fontsize=9)
        save(fig, fname)
    return paths


def _outside_legend(fig: Any, ax: Any, *, loc: str, ncol: int = 1) -> None:
    """A figure legend of ``ax``'s lines outside every axes (constrained layout), with
    opaque, thick handles so each style reads at the figures' 110 dpi."""
    handles, labels = ax.get_legend_handles_labels()
    leg = fig.legend(handles, labels, loc=loc, ncol=ncol, fontsize=9, framealpha=1.0)
    for h in leg.legend_handles:
        if hasattr(h, "set_linewidth"):
            h.set_linewidth(2.2)
        if hasattr(h, "set_alpha"):
            h.set_alpha(1.0)


def _resolution_note(ro: Rollout) -> str:
    """Fig. 6's subtitle: why δ̂ chatters around δ instead of following it.

    The Euler-discretised observer (20) moves δ̂ by exactly ±λ2·Tc per control
    period; when Table 1's sinusoid is smaller than that step, δ̂ can only chatter
    between two multiples of it (docs/reproduction.md, section 6).
    """
    gains = ro.config.get("gains", {})
    lam2 = gains.get("lambda2")
    tc = ro.config.get("control_period")
    if not gains.get("position_observer", True) or lam2 is None or tc is None:
        return ""
    res = float(lam2) * float(tc)
    comps = getattr(ro.scenario.position_disturbance, "components", ())
    amps = [float(a) for c in comps for a in np.atleast_1d(getattr(c, "amplitude", ())) if a > 0.0]
    only_sines = bool(amps) and all(hasattr(c, "amplitude") for c in comps)
    if only_sines and max(amps) < res:
        size = f"{min(amps) * 1e3:g}–{max(amps) * 1e3:g} mm/s²"
        return (
            f"\n$\\hat{{\\delta}}$ moves by ±λ2·Tc = {res:g} m/s² per control period, more than"
            f" the true δ ({size}): it chatters at the discrete observer's resolution\n"
            "instead of following δ. Expected, not an observer failure"
            " (docs/reproduction.md, section 6)."
        )
    return (
        f"\n$\\hat{{\\delta}}$ moves by ±λ2·Tc = {res:g} m/s² per control period"
        " (the observer's resolution)."
    )


def plot_error_vs_time(rollouts: dict[str, Rollout], path: str | Path, *, dpi: int = 110) -> Path:
    """max(E_f, E_c) against time, log scale, one line per rollout (crash marked x)."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8.5, 4.8))
    for c, (name, ro) in enumerate(rollouts.items()):
        err = np.maximum(ro.formation_error, ro.centroid_error)
        ok = np.isfinite(err)
        lbl = name + (f" — crashed: {ro.crashed} at {ro.t[-1]:.2f} s" if ro.crashed else "")
        ax.semilogy(ro.t[ok], err[ok], color=f"C{c}", lw=1.2, label=lbl)
        if ro.crashed and ok.any():
            j = int(np.flatnonzero(ok)[-1])
            ax.semilogy(ro.t[j], err[j], "x", color=f"C{c}", ms=9, mew=2)
    ax.axhline(metrics.CONVERGENCE_THRESHOLD, color="grey", ls="--", lw=0.8, label="5 cm")
    ax.axhline(metrics.FINE_CONVERGENCE_THRESHOLD, color="grey", ls=":", lw=0.8, label="1 cm")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("max(E_f, E_c) [m]")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    ax.set_title("Formation / centroid error of the headline configurations", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


# ------------------------------------------------------------------ helpers
def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _bar(items: list[Any], enabled: bool, desc: str) -> Iterator[Any]:
    return progress_bars.iterate(items, desc, "run", enabled)


def _robust_ylim(ax: Any, t: np.ndarray, *series: np.ndarray) -> None:
    """Fit the y-axis to both series after the initial transient (first 10 % of the
    run), so a chattering estimate and a small true signal stay readable; the
    transient is clipped at the axis, not removed."""
    late = t >= t[0] + 0.1 * (t[-1] - t[0])
    vals = np.concatenate([s[late][np.isfinite(s[late])] for s in series])
    if vals.size == 0:
        return
    lo, hi = float(vals.min()), float(vals.max())
    pad = 0.1 * max(hi - lo, 1e-6)
    ax.set_ylim(lo - pad, hi + pad)


def _moving_mean(x: np.ndarray, width: int) -> np.ndarray:
    """Trailing moving mean over ``width`` samples, skipping NaN (NaN where none is finite)."""
    ok = np.isfinite(x)
    c = np.cumsum(np.concatenate([[0.0], np.where(ok, x, 0.0)]))
    m = np.cumsum(np.concatenate([[0], ok.astype(np.int64)]))
    idx = np.arange(1, x.size + 1)
    lo = np.maximum(idx - width, 0)
    count = m[idx] - m[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, (c[idx] - c[lo]) / np.maximum(count, 1), np.nan)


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


def _header(meta: dict[str, Any] | None, title: str) -> str:
    if meta is None:
        return ""
    return (
        f"<!-- {title}: quadformation {meta['package_version']}, numpy {meta['numpy_version']},"
        f" {meta['date']}, duration {meta['duration']:g} s, command: {meta['command']} -->\n\n"
    )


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


def _ms(tc: float) -> str:
    return f"{tc * 1000:g}"


def _time(v: float | None) -> str:
    return "never" if v is None else f"{v:.2f}"


def _num(v: Any, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:.{digits}g}"


def _md_row(cells: Sequence[str]) -> str:
    """A markdown table row; a literal "|" inside a cell is escaped."""
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


def _md_head(cols: Sequence[str]) -> list[str]:
    return [_md_row(cols), "|" + "|".join("---" for _ in cols) + "|"]


def _status(r: dict[str, Any]) -> str:
    if r.get("crashed"):
        return f"yes: {r['crashed']} at {r['duration']:.2f} s"
    if r.get("diverged"):
        return f"yes: steady error > {metrics.DIVERGENCE_ERROR:g} m"
    return "no"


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
