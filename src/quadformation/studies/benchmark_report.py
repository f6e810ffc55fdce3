"""The benchmark's outputs: results.json, results.csv, the results.md table and the plots.

:func:`write_results` writes the rows as JSON, CSV (mean and interval per metric)
and :func:`markdown_table` (the :data:`HEADLINE` columns, mean ± 95 % half-width);
:func:`write_plots` draws the bar charts with intervals and the error-vs-time
curves (matplotlib's object API, imported on the first plot).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..task import metrics
from .benchstats import METRICS

# Headline columns of results.md: (metric, column title).
HEADLINE = (
    ("formation_error_rms", "RMS E_f (m)"),
    ("centroid_error_rms", "RMS E_c (m)"),
    ("formation_error_rms_final", "final-10s RMS E_f (m)"),
    ("convergence_time", "T* (s) [converged]"),
    ("return", "return"),
    ("diverged", "crash/diverged"),
)


def write_results(rows: Sequence[Mapping[str, Any]], out: str | Path) -> None:
    """results.json, results.csv and results.md in ``out`` (created if needed)."""
    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    (d / "results.json").write_text(json.dumps(list(rows), indent=2, allow_nan=False) + "\n")
    with (d / "results.csv").open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        head = ["policy", "scenario", "episodes", "seed"]
        for key in METRICS:
            head += [f"{key}_mean", f"{key}_ci95_lo", f"{key}_ci95_hi"]
        w.writerow(head)
        for r in rows:
            line = [r["policy"], r["scenario"], r["episodes"], r["seed"]]
            for key in METRICS:
                lo, hi = r[key]["ci95"]
                line += ["" if v is None else repr(v) for v in (r[key]["mean"], lo, hi)]
            w.writerow(line)
    (d / "results.md").write_text(markdown_table(rows))


def _pm(stat: Mapping[str, Any]) -> str:
    mean, (lo, hi) = stat["mean"], stat["ci95"]
    if mean is None:
        return "—"
    half = (hi - lo) / 2
    # identical episodes (a scenario without randomisation) leave round-off only
    half = 0.0 if half <= 1e-12 * max(1.0, abs(mean)) else half
    return f"{mean:.3g} ± {half:.2g}"


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The headline table: mean ± 95 % half-width per (scenario, policy)."""
    titles = ["scenario", "policy", *(title for _, title in HEADLINE)]
    lines = ["| " + " | ".join(titles) + " |", "|" + "---|" * len(titles)]
    for r in rows:
        cells = [r["scenario"], r["policy"]]
        for key, _ in HEADLINE:
            if key == "convergence_time":
                k = round(r["converged_fraction"]["mean"] * r["episodes"])
                cells.append(f"{_pm(r[key])} [{k}/{r['episodes']}]")
            elif key == "diverged":
                k = round(r[key]["mean"] * r["episodes"])
                cells.append(f"{k}/{r['episodes']}")
            else:
                cells.append(_pm(r[key]))
        lines.append("| " + " | ".join(cells) + " |")
    note = (
        f"\nmean ± half-width of the 95 % t-interval over episodes (seeds "
        f"{rows[0]['seed']}…{rows[0]['seed'] + rows[0]['episodes'] - 1}); T* over converged "
        "episodes [converged/episodes]; crash/diverged: episodes that crashed or whose "
        f"final-10s RMS max(E_f, E_c) ≥ {metrics.DIVERGENCE_ERROR} m.\n"
        if rows
        else ""
    )
    return "\n".join(lines) + "\n" + note


def seed_table(rows: Sequence[Mapping[str, Any]], groups: Mapping[str, Sequence[str]]) -> str:
    """Learned rows across training seeds: per scenario and group (a name for the
    policies in ``groups[name]``, one per seed), the mean over seeds of each
    policy's episode mean, and [min, max] over seeds. Crash/diverged: the
    episodes of all seeds together."""
    by = {(r["scenario"], r["policy"]): r for r in rows}
    keys = [k for k, _ in HEADLINE if k not in ("convergence_time", "diverged")]
    titles = [
        "scenario",
        "policy (seeds)",
        *(t for k, t in HEADLINE if k in keys),
        "crash/diverged",
    ]
    lines = ["| " + " | ".join(titles) + " |", "|" + "---|" * len(titles)]
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        for name, members in groups.items():
            runs = [by[(scenario, m)] for m in members if (scenario, m) in by]
            if len(runs) != len(members):
                continue
            cells = [scenario, f"{name} ({len(runs)})"]
            for key in keys:
                means = [r[key]["mean"] for r in runs]
                if any(m is None for m in means):
                    cells.append("—")
                    continue
                cells.append(f"{np.mean(means):.3g} [{min(means):.3g}, {max(means):.3g}]")
            bad = sum(round(r["diverged"]["mean"] * r["episodes"]) for r in runs)
            cells.append(f"{bad}/{sum(r['episodes'] for r in runs)}")
            lines.append("| " + " | ".join(cells) + " |")
    note = (
        "\nmean over training seeds of each seed's mean over episodes "
        "[lowest, highest seed]; crash/diverged over every seed's episodes.\n"
    )
    return "\n".join(lines) + "\n" + note


def write_plots(
    rows: Sequence[Mapping[str, Any]],
    curves: Mapping[tuple[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]],
    directory: str | Path,
    dpi: int = 110,
) -> list[Path]:
    """Bar charts with intervals and error-vs-time curves, as PNGs in ``directory``."""
    from matplotlib.figure import Figure

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    scen = list(dict.fromkeys(r["scenario"] for r in rows))
    pols = list(dict.fromkeys(r["policy"] for r in rows))
    by = {(r["scenario"], r["policy"]): r for r in rows}
    written = []
    for key, ylabel, fname in (
        ("formation_error_rms_final", "final-10s RMS formation error (m)", "final_formation_error"),
        ("return", "return", "return"),
    ):
        fig = Figure(figsize=(max(5.0, 2.0 + 1.1 * len(scen)) + 1.8, 3.6))
        ax = fig.add_subplot()
        width = 0.8 / len(pols)
        for j, pol in enumerate(pols):
            x, y, lo, hi = [], [], [], []
            for i, s in enumerate(scen):
                r = by.get((s, pol))
                if r is None or r[key]["mean"] is None:
                    continue
                m, (a, b) = r[key]["mean"], r[key]["ci95"]
                x.append(i - 0.4 + (j + 0.5) * width)
                y.append(m)
                lo.append(m - a)
                hi.append(b - m)
            if x:
                ax.bar(x, y, width, yerr=[lo, hi], capsize=3, label=pol)
        ax.set_xticks(range(len(scen)), scen, rotation=20, ha="right")
        ax.set_ylabel(ylabel)
        # policies differ by orders of magnitude (hover vs the expert): log axes
        heights = np.abs([b.get_height() for b in ax.patches])
        if heights.size and heights.min() > 0 and heights.max() > 100 * heights.min():
            ax.set_yscale("log" if key != "return" else "symlog")
        if ax.get_legend_handles_labels()[0]:  # beside the axes, clear of the bars
            ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
        fig.tight_layout()
        p = d / f"{fname}.png"
        fig.savefig(p, dpi=dpi)
        written.append(p)
    for s in scen:
        fig = Figure(figsize=(9.8, 3.4))
        axes = fig.subplots(1, 2, sharex=True)
        for pol in pols:
            if (s, pol) not in curves:
                continue
            t, e_f, e_c = curves[(s, pol)]
            for ax, e in zip(axes, (e_f, e_c), strict=True):
                ax.plot(t, e, label=pol, linewidth=1.0)
        for ax, title in zip(
            axes, ("formation error E_f (m)", "centroid error E_c (m)"), strict=True
        ):
            lines = [ln.get_ydata() for ln in ax.get_lines()]
            data = np.concatenate(lines) if lines else np.zeros(0)
            if data.size and np.all(data[np.isfinite(data)] > 0):
                ax.set_yscale("log")
            ax.axhline(metrics.CONVERGENCE_THRESHOLD, color="0.5", linestyle=":", linewidth=0.8)
            ax.set_title(title, fontsize="medium")
            ax.set_xlabel("t (s)")
        if axes[0].get_legend_handles_labels()[0]:  # beside the axes, clear of the curves
            axes[1].legend(
                *axes[0].get_legend_handles_labels(),
                fontsize="small",
                loc="upper left",
                bbox_to_anchor=(1.02, 1.0),
            )
        fig.suptitle(f"{s}: mean over episodes", fontsize="medium")
        fig.tight_layout()
        p = d / f"errors_{s}.png"
        fig.savefig(p, dpi=dpi)
        written.append(p)
    return written


__all__ = ["HEADLINE", "markdown_table", "seed_table", "write_plots", "write_results"]
