"""The reproduction's figures: the paper's Figures 2-7 and the error-vs-time summary.

:func:`plot_rollout` draws Figures 2-7 of one :class:`~quadformation.studies.rollout.Rollout`
(trajectories, positions, attitudes, adjacent distances, estimated vs true
disturbances) and :func:`plot_error_vs_time` the headline runs' max(E_f, E_c);
their matplotlib helpers (legends, axis limits, moving means, Fig. 6's
resolution note) live here too. matplotlib (Agg) is imported on the first plot.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..task import metrics
from .reproduce_tables import status
from .rollout import Rollout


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
    verdict = status(ro.metrics(metrics.FINAL_WINDOW))
    full_title = f"{title}\n{'DIVERGED: ' + verdict if verdict != 'no' else 'converged'}"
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

    def per_axis(
        x: np.ndarray, names: tuple[str, ...], unit: str, reference: np.ndarray | None
    ) -> Any:
        """Three stacked panels of (T, n, 3) ``x`` against time, the agents' lines in
        each (and the leader's reference, if given)."""
        fig, axes = plt.subplots(3, 1, figsize=(9.0, 7.0), sharex=True, layout="constrained")
        for k, (ax, name) in enumerate(zip(axes, names, strict=True)):
            for i in range(n):
                ax.plot(t, x[:, i, k], color=colors[i], lw=1.1, label=sc.agents[i])
            if reference is not None:
                ax.plot(t, reference[:, k], "k--", lw=1.0, label="leader reference χ_d")
            mark_crash(ax)
            ax.set_ylabel(f"{name} [{unit}]")
            ax.grid(alpha=0.3)
        _outside_legend(fig, axes[0], loc="outside right upper")
        axes[-1].set_xlabel("time [s]")
        return fig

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
    fig = per_axis(pos, ("x", "y", "z"), "m", ref)
    fig.suptitle("Fig. 3: positions\n" + full_title, fontsize=9)
    save(fig, "fig3_positions.png")

    # Figure 4: attitudes.
    fig = per_axis(np.degrees(ro.attitudes[:last]), ("φ", "θ", "ψ"), "deg", None)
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


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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


__all__ = ["plot_error_vs_time", "plot_rollout"]
