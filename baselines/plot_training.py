"""Plot the SB3 training logs (progress.csv) of the shipped baselines: the return,
the formation error at the end of the training episodes, and the critic's fit,
against env agent-steps.

python baselines/plot_training.py --out docs/figures/training_curves.png
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: The shipped models whose logs are drawn (baselines/weights/<name>/progress.csv).
MODELS = (
    "residual_ppo", "residual_ppo_seed1", "residual_ppo_seed2",
    "ippo", "ippo_seed1", "ippo_seed2", "ppo_scratch", "ppo_scratch_seed1", "ppo_scratch_seed2",
)  # fmt: skip
#: train_residual.py's EpisodeErrors column: E_f on the last step of the episodes that ended.
ERROR = "rollout/ep_final_formation_error"


def read(path: Path) -> dict[str, list[float]]:
    cols: dict[str, list[float]] = {}
    with path.open(encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            for k, v in row.items():
                cols.setdefault(k, []).append(float(v) if v not in ("", None) else float("nan"))
    return cols


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default="docs/figures/training_curves.png")
    args = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(17, 3.8), dpi=90)
    for name in MODELS:
        log = HERE / "weights" / name / "progress.csv"
        if not log.is_file():
            print(f"missing {log}", file=sys.stderr)
            return 2
        cols = read(log)
        meta = json.loads((HERE / "weights" / f"{name}.json").read_text(encoding="utf-8"))
        hold = meta.get("hold", 1)  # one learner step = `hold` env steps
        steps = [s * hold for s in cols["time/total_timesteps"]]
        label = f"{name} (hold {hold})" if hold > 1 else name
        nan = [float("nan")] * len(steps)
        axes[0].plot(steps, cols["rollout/ep_rew_mean"], label=label)
        # Logs written before the error callback (EpisodeErrors) have no error column.
        if ERROR in cols:
            axes[1].plot(steps, cols[ERROR], label=label)
        axes[2].plot(steps, cols.get("train/explained_variance", nan), label=label)
    axes[0].set(xlabel="env agent-steps", ylabel="episode return (per row)", title="return")
    axes[0].set_yscale("symlog")
    axes[1].set(xlabel="env agent-steps", ylabel="E_f at episode end (m)",
                title="formation error at episode end")  # fmt: skip
    axes[1].set_yscale("log")
    axes[2].set(xlabel="env agent-steps", ylabel="explained variance", title="critic fit")
    for ax in axes:
        ax.grid(alpha=0.3)
    # One legend for the three panels, beside them: inside, it covered the curves.
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right")
    fig.tight_layout(rect=(0, 0, 0.84, 1))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
