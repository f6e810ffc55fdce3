r"""Choose one checkpoint of each training run on validation, by a rule fixed before training.

    python baselines/choose_checkpoint.py results/checkpoints/results.json \
        [--base expert] [--out choice.json]

Reads the rows of a ``quadformation benchmark`` run (its ``results.json``) that
holds a base policy (``--base``, default the expert) and the checkpoints of
one or more training runs: models named ``<run>_step<N>.zip`` as
``train_residual.py --checkpoint-every`` writes them, and the final
``<run>.zip``. Rule (docs/benchmark.md, "Checkpoints chosen on validation"):

* a checkpoint is *eligible* if, on every scenario of the file, no episode
  crashed or diverged, its final-10 s RMS formation error is at most 1.5× the
  base's, and its RMS formation error and RMS centroid error are both below
  the base's;
* each run's *choice* is its eligible checkpoint with the lowest score, the
  mean over the scenarios of RMS E_f / base's + RMS E_c / base's (the final
  model wins a tie); a run with no eligible checkpoint has none.

Prints one line per checkpoint and the choice of each run; ``--out`` writes
the same as JSON. Exit status 0 whether or not every run has a choice (the
verdict is in the output).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path
from typing import Any

FINAL_RATIO = 1.5  # final-10 s RMS formation error, at most this times the base's
_NAME = re.compile(r"^(?P<run>.+?)(?:_step(?P<step>\d+))?\.zip$")


def checkpoint_of(policy: str) -> tuple[str, float] | None:
    """``(run, step)`` of a model's benchmark name (the final model's step is inf, so
    that it sorts last), or None for a name that is no model file."""
    m = _NAME.match(Path(policy).name)
    if m is None:
        return None
    return m["run"], math.inf if m["step"] is None else float(m["step"])


def assess(rows: list[dict[str, Any]], base: str = "expert") -> dict[str, Any]:
    """The rule on benchmark ``rows``: per run, each checkpoint's ratios, eligibility
    and score (in step order, the final model's step null), and the choice (None
    if no checkpoint is eligible)."""
    by = {(r["policy"], r["scenario"]): r for r in rows}
    scenarios = sorted({r["scenario"] for r in rows})
    missing = [s for s in scenarios if (base, s) not in by]
    if missing:
        raise ValueError(f"base policy {base!r} has no rows on {missing}")
    runs: dict[str, list[dict[str, Any]]] = {}
    for policy in sorted({r["policy"] for r in rows if r["policy"] != base}):
        key = checkpoint_of(policy)
        if key is None:
            raise ValueError(f"policy {policy!r} is no model file (<run>[_step<N>].zip)")
        absent = [s for s in scenarios if (policy, s) not in by]
        if absent:
            raise ValueError(f"policy {policy!r} has no rows on {absent}")
        checks, score = [], 0.0
        for s in scenarios:
            row, ref = by[(policy, s)], by[(base, s)]
            ef = row["formation_error_rms"]["mean"] / ref["formation_error_rms"]["mean"]
            ec = row["centroid_error_rms"]["mean"] / ref["centroid_error_rms"]["mean"]
            final = (
                row["formation_error_rms_final"]["mean"] / ref["formation_error_rms_final"]["mean"]
            )
            flies = row["crashed"]["mean"] == 0 and row["diverged"]["mean"] == 0
            checks.append(
                {"scenario": s, "e_f": ef, "e_c": ec, "final": final, "flies": flies,
                 "passes": flies and final <= FINAL_RATIO and ef < 1.0 and ec < 1.0}
            )  # fmt: skip
            score += (ef + ec) / len(scenarios)
        runs.setdefault(key[0], []).append(
            {"policy": policy, "step": key[1], "scenarios": checks, "score": score,
             "eligible": all(c["passes"] for c in checks)}
        )  # fmt: skip
    out: dict[str, Any] = {"base": base, "scenarios": scenarios, "runs": {}}
    for run, points in sorted(runs.items()):
        points.sort(key=lambda p: p["step"])
        eligible = [p for p in points if p["eligible"]]
        # The lowest score; on a tie the later checkpoint (the final model last).
        choice = min(eligible, key=lambda p: (p["score"], -p["step"])) if eligible else None
        for point in points:  # the final model's step is written as null
            point["step"] = None if point["step"] == math.inf else int(point["step"])
        out["runs"][run] = {
            "checkpoints": points,
            "choice": None if choice is None else choice["policy"],
        }
    out["every_run_has_a_choice"] = all(r["choice"] for r in out["runs"].values())
    return out


def report(result: dict[str, Any]) -> str:
    """One line per checkpoint (E_f, E_c and final ratios per scenario), then the choices."""
    lines = [f"base: {result['base']}; scenarios: {', '.join(result['scenarios'])}"]
    for run, r in result["runs"].items():
        lines.append(f"\n{run}")
        for p in r["checkpoints"]:
            cells = " | ".join(
                f"E_f {c['e_f']:.3f} E_c {c['e_c']:.3f} final {c['final']:.2f}"
                + ("" if c["flies"] else " CRASH/DIVERGED")
                for c in p["scenarios"]
            )
            mark = "eligible" if p["eligible"] else "-"
            lines.append(f"  {p['policy']:<32} {cells} | score {p['score']:.3f} {mark}")
        lines.append(f"  choice: {r['choice'] or 'none (no eligible checkpoint)'}")
    verdict = "every run has a choice" if result["every_run_has_a_choice"] else "not every run"
    lines.append(f"\n{verdict}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("results", type=Path, help="results.json of a quadformation benchmark run")
    p.add_argument("--base", default="expert", help="the policy the ratios are to (expert)")
    p.add_argument("--out", type=Path, help="also write the assessment as JSON")
    args = p.parse_args(argv)
    result = assess(json.loads(args.results.read_text(encoding="utf-8")), args.base)
    print(report(result))
    if args.out:
        args.out.write_text(json.dumps(result, indent=2, default=str) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
