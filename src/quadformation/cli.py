"""The quadformation command line: reproduce the paper, benchmark and render policies."""

from __future__ import annotations

import argparse
import json
import re
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .control.gains import PRESETS
from .policies.analytic import POLICIES as ANALYTIC_POLICIES
from .studies.backends import BACKENDS

# reST markup that help texts taken from docstrings may carry: roles (:func:`x`),
# ``literals`` and `interpreted text`.
_REST_ROLE = re.compile(r":(?:py:)?[a-z]+:`(~?)([^`]*)`")
_REST_LITERAL = re.compile(r"``([^`]*)``|`([^`]*)`")


def plain_text(text: str) -> str:
    """``text`` without reST markup: roles and backticks dropped, the names kept."""
    text = _REST_ROLE.sub(
        lambda m: m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2), text
    )
    return _REST_LITERAL.sub(lambda m: m.group(1) if m.group(1) is not None else m.group(2), text)


class _PlainHelpFormatter(argparse.HelpFormatter):
    """Shows descriptions and argument help as plain text (see :func:`plain_text`)."""

    def _format_text(self, text: str) -> str:
        return super()._format_text(plain_text(text))

    def _expand_help(self, action: argparse.Action) -> str:
        return plain_text(super()._expand_help(action))

    def _split_lines(self, text: str, width: int) -> list[str]:
        # Keep hyphenated names (expert-no-observer) on one line.
        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose help is plain text; subcommands inherit the class."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _PlainHelpFormatter)
        super().__init__(*args, **kwargs)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def _policy_names() -> list[str]:
    """The policy names of the benchmark: the registry's (analytic, then learned)."""
    from .policies.registry import policy_names

    return policy_names()


def _add_backend_arguments(parser: argparse.ArgumentParser, jobs: str) -> None:
    """``--backend`` and ``--address`` of a study whose jobs ``studies.backends`` runs."""
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help=f"where {jobs} run: in this process, or one Ray task each "
        "(needs the ray extra; same results) (default: %(default)s)",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="with --backend ray: the cluster to join ('auto' on one of its nodes, or "
        "host:6379); default: a local Ray",
    )


def _reproduce(args: argparse.Namespace) -> int:
    from .studies.reproduce import reproduce

    reproduce(args.out, quick=args.quick, progress=not args.no_progress)
    print(f"wrote {Path(args.out) / 'metrics.md'}")
    print((Path(args.out) / "metrics.md").read_text())
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    from .studies.benchmark import run_benchmark

    run_benchmark(
        [p for p in args.policies.split(",") if p],
        args.scenarios,
        episodes=args.episodes,
        seed=args.seed,
        out=args.out,
        progress=not args.no_progress,
        backend=args.backend,
        address=args.address,
        skip_incompatible=args.skip_incompatible,
    )
    print((Path(args.out) / "results.md").read_text())
    skipped = Path(args.out) / "skipped.json"
    if args.skip_incompatible and skipped.is_file():
        pairs = json.loads(skipped.read_text(encoding="utf-8"))
        print(
            f"left out {len(pairs)} (policy, scenario) pair{'s' * (len(pairs) > 1)} that "
            f"cannot run (the reasons: {skipped}):"
        )
        for pair in pairs:
            print(f"  {pair['policy']} on {pair['scenario']}")
    return 0


def _faults(args: argparse.Namespace) -> int:
    from .studies.fault_study import run

    rows = run(
        args.out,
        episodes=args.episodes,
        seed=args.seed,
        quick=args.quick,
        backend=args.backend,
        address=args.address,
    )
    for r in rows:
        e_f, e_c = r["formation_error_rms_final"]["mean"], r["centroid_error_rms_final"]["mean"]
        print(
            f"{r['fault']:>15} {r['value']:<5g} {r['policy']:<17} E_f {e_f:.4g} m  E_c {e_c:.4g} m"
        )
    print(f"wrote {Path(args.out) / 'faults.json'}")
    return 0


def _family(args: argparse.Namespace) -> int:
    from .studies.family import run

    report = run(
        args.out,
        draws=args.draws,
        seed=args.seed,
        graph_weight=args.graph_weight,
        gains=args.gains,
        backend=args.backend,
        address=args.address,
    )
    print(f"solved {report['solved_fraction']:.0%} of {report['draws']} draws")
    print(f"wrote {Path(args.out) / 'family.json'}")
    return 0


def _render(args: argparse.Namespace) -> int:
    import numpy as np

    from .formation_v0 import parallel_env
    from .policies.base import AgentDictPolicy
    from .policies.registry import resolve_policy
    from .studies.render import render_frames, write_video

    overrides = {"time": {"duration": args.seconds}} if args.seconds else {}
    env = parallel_env(scenario=args.scenario, **overrides)
    obs, _ = env.reset(seed=args.seed)
    # The benchmark's resolver: the same names, model paths and checks.
    policy = AgentDictPolicy(resolve_policy(args.policy, env.core), env)
    every = max(1, round(1.0 / (args.fps * env.scenario.time.control_period)))
    # Record the whole rollout first, so the video's axes can hold all of it.
    states = [env.core.state.x[0].copy()]
    times = [float(env.core.state.t[0])]
    while env.agents:
        # A drone that left the team ([[failures]]) has no observation and takes no action.
        obs, *_ = env.step(policy(obs))
        if env.agents:
            states.append(env.core.state.x[0].copy())
            times.append(float(env.core.state.t[0]))
    scenario = env.scenario
    env.close()
    frames = render_frames(scenario, np.stack(states), np.asarray(times), every=every)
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
    from .studies.rollout import simulate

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


def _compile(args: argparse.Namespace) -> int:
    from ._compile import TARGET_VECTOR_BITS, target_cpu
    from .studies.warmup import compile_all

    cpu, _ = target_cpu()
    print(f"compiling every kernel for {cpu} ({TARGET_VECTOR_BITS}-bit vectors)", flush=True)
    total = compile_all(lambda line: print(f"  {line}", flush=True))
    print(f"done in {total:.0f} s; later processes on this machine load them from the cache")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="quadformation", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("reproduce", help="reproduce the paper's Section 4 (figures + metrics)")
    r.add_argument("--out", default="results", help="output directory (default: results)")
    r.add_argument("--quick", action="store_true", help="reduced grid and duration (smoke run)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=_reproduce)

    names = ", ".join(_policy_names())
    b = sub.add_parser("benchmark", help="benchmark policies on scenario suites")
    b.add_argument(
        "--policies",
        default=",".join(ANALYTIC_POLICIES),
        help=f"comma-separated policies, each one of {names} or a path to an SB3 model "
        "(.zip) (default: %(default)s)",
    )
    b.add_argument(
        "--scenarios",
        default="paper",
        help="a suite (paper, stress, faults, heldout, validation, all) or scenarios a,b,c "
        "(default: %(default)s)",
    )
    b.add_argument(
        "--episodes", type=int, default=8, help="episodes per policy and scenario (default: 8)"
    )
    b.add_argument("--seed", type=int, default=0, help="episode k is reset with seed + k")
    b.add_argument(
        "--out", default="results/benchmark", help="output directory (default: %(default)s)"
    )
    _add_backend_arguments(b, "the (scenario, policy) pairs")
    b.add_argument(
        "--skip-incompatible",
        action="store_true",
        help="leave out the pairs whose model cannot read the scenario's observations "
        "(another in-degree or action mode), listed in OUT/skipped.json; without it "
        "the run stops before any episode, naming them",
    )
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    b.set_defaults(func=_benchmark)

    f = sub.add_parser(
        "faults",
        help="the expert's error against packet loss, delay, leader loss and failed drones "
        "(faults.json/png)",
    )
    f.add_argument(
        "--out", default="results/faults", help="output directory (default: %(default)s)"
    )
    f.add_argument("--episodes", type=int, default=4, help="episodes per point (default: 4)")
    f.add_argument("--seed", type=int, default=0, help="episode k is reset with seed + k")
    f.add_argument(
        "--quick", action="store_true", help="12 s episodes instead of the paper's 40 s (smoke run)"
    )
    _add_backend_arguments(f, "the sweep's points")
    f.set_defaults(func=_faults)

    fam = sub.add_parser(
        "family",
        help="the expert on a generated family of scenarios (n 4-12, ring/chain/random graphs, "
        "wind, random starts): the fraction solved (family.json)",
    )
    fam.add_argument("--out", default="results/family", help="output directory")
    fam.add_argument("--draws", type=int, default=100, help="members drawn (default: 100)")
    fam.add_argument("--seed", type=int, default=0, help="member k is drawn from seed + k")
    fam.add_argument(
        "--graph-weight",
        type=float,
        default=1.0,
        help="every edge's weight a_ij (the family's: 1); the same members are drawn",
    )
    fam.add_argument(
        "--gains",
        default="default",
        choices=sorted(PRESETS),
        help="the expert's gain preset (default: default); the same members are drawn",
    )
    _add_backend_arguments(fam, "the members")
    fam.set_defaults(func=_family)

    v = sub.add_parser(
        "render",
        help="record a video of a policy flying a scenario",
        description="Fly one episode with a policy and write it as a video: the drones, "
        "their thrust axes and trails, the team centroid, the formation slots and the "
        "leader reference, on axes fixed over the whole episode.",
    )
    v.add_argument(
        "--scenario",
        default="paper",
        help="a shipped scenario (list them with: quadformation scenarios) or a path to "
        "a TOML scenario file (default: paper)",
    )
    v.add_argument(
        "--policy",
        default="expert",
        help=f"the policy that flies: one of {names} (the names quadformation benchmark "
        "takes; residual-ppo and ppo are the shipped SB3 weights and need the rl extra), "
        "or a path to an SB3 model (.zip) (default: expert)",
    )
    v.add_argument(
        "--out",
        default="run.mp4",
        help="output file, .mp4 (H.264) or .gif; the suffix picks the format (default: run.mp4)",
    )
    v.add_argument(
        "--fps",
        type=_positive_int,
        default=25,
        help="frames per second of the video; one frame is drawn every "
        "round(1 / (fps * control period)) env steps (default: 25)",
    )
    v.add_argument(
        "--seconds",
        type=float,
        default=None,
        help="episode length override in seconds (default: the scenario's duration)",
    )
    v.add_argument(
        "--seed",
        type=int,
        default=0,
        help="reset seed: initial conditions, parameters, disturbances, noise (default: 0)",
    )
    v.set_defaults(func=_render)

    c = sub.add_parser(
        "compile",
        help="compile every numba kernel for this CPU ahead of time (for docker images, "
        "cluster nodes and CI); later processes load them from numba's cache",
    )
    c.set_defaults(func=_compile)

    s = sub.add_parser("scenarios", help="list the shipped scenarios")
    s.set_defaults(func=_scenarios)

    m = sub.add_parser("simulate", help="run the expert once and print its metrics")
    m.add_argument(
        "--scenario", default="paper", help="scenario name or TOML path (default: paper)"
    )
    m.add_argument(
        "--plant",
        default="coupled",
        choices=["coupled", "ideal"],
        help="coupled: attitude loop in the plant; ideal: the thrust vector applied exactly",
    )
    m.add_argument("--gains", default=None, help="default or paper (default: the scenario's)")
    m.add_argument(
        "--derivative",
        default=None,
        choices=["none", "levant", "linear"],
        help="source of the desired attitude's derivatives (default: the gains')",
    )
    m.add_argument(
        "--control-period",
        type=float,
        default=None,
        help="control period in seconds (default: the scenario's)",
    )
    m.add_argument("--seed", type=int, default=None, help="reset seed (default: unseeded)")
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
