"""The ``quadformation`` command line."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path


def _reproduce(args: argparse.Namespace) -> int:
    from .reproduce import reproduce

    reproduce(args.out, quick=args.quick, progress=not args.no_progress)
    print(f"wrote {Path(args.out) / 'metrics.md'}")
    print((Path(args.out) / "metrics.md").read_text())
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    from .benchmark import run_benchmark

    run_benchmark(
        [p for p in args.policies.split(",") if p],
        args.scenarios,
        episodes=args.episodes,
        seed=args.seed,
        out=args.out,
        progress=not args.no_progress,
    )
    print((Path(args.out) / "results.md").read_text())
    return 0


def _render(args: argparse.Namespace) -> int:
    from .formation_v0 import parallel_env
    from .policies import make_policy
    from .render import write_video

    overrides = {"time": {"duration": args.seconds}} if args.seconds else {}
    env = parallel_env(scenario=args.scenario, render_mode="rgb_array", **overrides)
    obs, _ = env.reset(seed=args.seed)
    policy = make_policy(args.policy, env)
    every = max(1, round(1.0 / (args.fps * env.scenario.time.control_period)))
    frames = [env.render()]
    k = 0
    while env.agents:
        obs, *_ = env.step(policy(obs))
        k += 1
        if k % every == 0 and env.agents:
            frames.append(env.render())
    env.close()
    path = write_video(frames, args.out, fps=args.fps)
    print(f"wrote {path} ({len(frames)} frames)")
    return 0


def _scenarios(args: argparse.Namespace) -> int:
    from .scenario import list_scenarios, load_scenario

    for name in list_scenarios():
        sc = load_scenario(name)
        print(f"{name:24s} n={sc.n_agents:<4d} {sc.description}")
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from .rollout import simulate

    r = simulate(
        args.scenario,
        plant=args.plant,
        gains=args.gains,
        derivative=args.derivative,
        control_period=args.control_period,
        seed=args.seed,
    )
    print(json.dumps(r.metrics(), indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadformation", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("reproduce", help="reproduce the paper's Section 4 (figures + metrics)")
    r.add_argument("--out", default="results", help="output directory (default: results)")
    r.add_argument("--quick", action="store_true", help="reduced grid and duration (smoke run)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=_reproduce)

    b = sub.add_parser("benchmark", help="benchmark policies on scenario suites")
    b.add_argument("--policies", default="expert,expert-no-observer,linear-consensus,hover")
    b.add_argument("--scenarios", default="paper", help="suite (paper, stress, all) or a,b,c")
    b.add_argument("--episodes", type=int, default=8)
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--out", default="results/benchmark")
    b.add_argument("--no-progress", action="store_true")
    b.set_defaults(func=_benchmark)

    v = sub.add_parser("render", help="record a video of a policy flying a scenario")
    v.add_argument("--scenario", default="paper")
    v.add_argument("--policy", default="expert")
    v.add_argument("--out", default="run.mp4", help=".mp4 or .gif")
    v.add_argument("--fps", type=int, default=25)
    v.add_argument("--seconds", type=float, default=None, help="episode length override (s)")
    v.add_argument("--seed", type=int, default=0)
    v.set_defaults(func=_render)

    s = sub.add_parser("scenarios", help="list the shipped scenarios")
    s.set_defaults(func=_scenarios)

    m = sub.add_parser("simulate", help="run the expert once and print its metrics")
    m.add_argument("--scenario", default="paper")
    m.add_argument("--plant", default="coupled", choices=["coupled", "ideal"])
    m.add_argument("--gains", default=None, help="default or paper (default: the scenario's)")
    m.add_argument("--derivative", default=None, choices=["none", "levant", "linear"])
    m.add_argument("--control-period", type=float, default=None)
    m.add_argument("--seed", type=int, default=None)
    m.set_defaults(func=_simulate)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"quadformation {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
