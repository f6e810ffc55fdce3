r"""Compare a result file recomputed on this machine with the committed one, at the
tolerances docs/reproduction.md ("Results on other machines") states for another
x86-64 machine or compile target.

    python benchmarks/compare_results.py results/repro/metrics.json \
        docs/results/reproduction_metrics.json
    python benchmarks/compare_results.py results/benchmark/results.json \
        docs/results/policy_benchmark.json

* A table of ``quadformation reproduce`` (its ``metrics.json`` or another of its
  JSON tables) or of ``quadformation family``, row by row in order: every value
  within a relative 1e-6 (absolute 1e-12 near zero); strings, flags and
  missing values equal.
* Rows of ``quadformation benchmark`` (its ``results.json``) or ``faults``: the analytic
  policies' means within a relative 1e-6 and their converged fractions equal.
  The learned policies' (the names of ``policies.sb3.LEARNED_POLICIES`` and model
  files) means within 5 %, but the final-10 s errors (millimetres, noisier) within
  10 %, and the converged fraction and T* reported only: one episode that crosses
  the convergence threshold a step earlier or later moves them by a step, not by
  a relative amount. Intervals are not compared; crash and divergence fractions
  are equal for all.

Prints how many rows and values were compared, the largest relative difference
of each kind and every value outside its tolerance; exits 1 if any is (or if a
committed row is missing), else 0.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

ANALYTIC_RTOL = 1e-6
LEARNED_RTOL = 0.05
LEARNED_FINAL_RTOL = 0.10
ABS_TOL = 1e-12
COUNTS = ("crashed", "diverged")  # equal for every policy
THRESHOLD = ("converged_fraction", "convergence_time")  # learned: reported only


def _learned(policy: str) -> bool:
    from quadformation.policies.sb3 import LEARNED_POLICIES

    return policy in LEARNED_POLICIES or policy.endswith(".zip")


def _rel(got: float, want: float) -> float:
    if got == want:
        return 0.0
    return abs(got - want) / max(abs(want), ABS_TOL)


def _within(got: float, want: float, rtol: float) -> bool:
    if rtol == math.inf:  # reported only
        return True
    if math.isnan(want) or math.isnan(got):
        return math.isnan(want) and math.isnan(got)
    return abs(got - want) <= max(rtol * abs(want), ABS_TOL)


def _values(kind: str, row: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    """``{name: (value, class)}`` of a row: class "analytic", "learned" or "exact"."""
    if kind == "table":
        return {k: (v, "analytic") for k, v in row.items()}
    learned = _learned(row["policy"])
    out: dict[str, tuple[Any, str]] = {}
    for k, v in row.items():
        if not (isinstance(v, dict) and "mean" in v):
            continue
        if k in COUNTS or (k == "converged_fraction" and not learned):
            cls = "exact"
        elif not learned:
            cls = "analytic"
        elif k in THRESHOLD:
            cls = "learned, threshold (reported only)"
        else:
            cls = "learned, final-10 s" if k.endswith("_final") else "learned"
        out[k] = (v["mean"], cls)
    return out


def compare(got: Any, want: Any) -> dict[str, Any]:
    """Rows of ``want`` (the committed file) against the same rows of ``got``."""
    if isinstance(want, dict) and ("rows" in want or "members" in want):
        # A table of `quadformation reproduce` or `family`: the same command writes
        # its rows in the same order, and a row's labels (strings, flags) are
        # compared as values; so are the file's own scalars (a family's solved share).
        kind = "table"
        field = "rows" if "rows" in want else "members"

        def table(d: dict[str, Any]) -> dict[tuple[Any, ...], dict[str, Any]]:
            top = {k: v for k, v in d.items() if not isinstance(v, dict | list)}
            return {("file",): top, **{(i,): r for i, r in enumerate(d.get(field, []))}}

        got_rows, want_rows = table(got), table(want)
    elif isinstance(want, list):
        kind = "benchmark"
        got_rows = {(r["policy"], r["scenario"]): r for r in got}
        want_rows = {(r["policy"], r["scenario"]): r for r in want}
    else:
        raise ValueError("not a table of quadformation reproduce or family, nor benchmark rows")
    tolerance = {
        "analytic": ANALYTIC_RTOL, "learned": LEARNED_RTOL, "exact": 0.0,
        "learned, final-10 s": LEARNED_FINAL_RTOL, "learned, threshold (reported only)": math.inf,
    }  # fmt: skip
    largest: dict[str, tuple[float, str]] = {}
    outside, missing, compared = [], [], 0
    for key, w in want_rows.items():
        g = got_rows.get(key)
        if g is None:
            missing.append(key)
            continue
        got_values = _values(kind, g)
        label = "/".join(map(str, key)) if kind == "benchmark" else f"row {key[0]}"
        if key == ("file",):
            label = "file"
        for name, (value, cls) in _values(kind, w).items():
            other = got_values.get(name, (None, cls))[0]
            compared += 1
            where = f"{label}: {name}"
            if isinstance(value, float) and isinstance(other, float):
                rel = _rel(other, value)
                if cls not in largest or rel > largest[cls][0]:
                    largest[cls] = (rel, where)
                ok = _within(other, value, tolerance[cls])
            else:
                ok = other == value
            if not ok:
                outside.append(f"{where}: {other!r} against {value!r} ({cls})")
    return {
        "kind": kind, "rows": len(set(want_rows) - {("file",)}) - len(missing),
        "values": compared,
        "largest": largest, "outside": outside, "missing": missing,
    }  # fmt: skip


def report(result: dict[str, Any]) -> str:
    lines = [f"{result['kind']}: {result['rows']} rows, {result['values']} values compared"]
    for cls, (rel, where) in result["largest"].items():
        at = f" ({where})" if rel > 0 else ""
        lines.append(f"  largest relative difference, {cls}: {rel:.3g}{at}")
    for key in result["missing"]:
        lines.append(f"  missing row: {key}")
    for line in result["outside"]:
        lines.append(f"  outside tolerance: {line}")
    ok = not result["outside"] and not result["missing"]
    lines.append("all within tolerance" if ok else "NOT all within tolerance")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("recomputed", type=Path, help="the file this machine wrote")
    p.add_argument("committed", type=Path, help="the committed file (docs/results/...)")
    args = p.parse_args(argv)
    result = compare(
        json.loads(args.recomputed.read_text(encoding="utf-8")),
        json.loads(args.committed.read_text(encoding="utf-8")),
    )
    print(report(result))
    return 0 if not result["outside"] and not result["missing"] else 1


if __name__ == "__main__":
    sys.exit(main())
