r"""Multi-agent PPO with RLlib on quadformation's ParallelEnv: one policy shared by all agents.

The env is ``quadformation.formation_v0.parallel_env(scenario=...)`` behind RLlib's own
``ParallelPettingZooEnv`` wrapper, registered with ``register_env``. Every agent
(``drone_0 … drone_{n-1}``) maps to one policy, ``"shared"`` (parameter sharing),
trained by RLlib's PPO on its current API stack (RLModule, Learner, EnvRunner).
Observations pass through RLlib's ``MeanStdFilter`` (running mean and standard
deviation per agent): raw, they mix metres, m/s and radians. Sampling runs in
``--num-env-runners`` Ray actors; the learner runs in this process.

    python baselines/rllib_ppo.py --smoke                       # one small iteration
    python baselines/rllib_ppo.py --iterations 200 --out results/rllib_ppo
    python baselines/rllib_ppo.py --address auto --num-env-runners 16   # on a Ray cluster

Without ``--address`` it starts a local Ray with this machine's CPUs; with one it
joins that cluster (``ray.init(address=...)``); every node needs this package and
``ray[rllib]`` installed (``pip install "quadformation[rllib]"``). The hyperparameters
are plumbing defaults, not tuned ones.

Before Ray starts, the driver builds the env once and steps it, so that numba's
kernels are compiled (or loaded) into the on-disk cache: the env runners of this
machine then load them instead of each compiling its own copy.

Prints one line per iteration and, last, ``frames/s: <number>``: the env-agent steps
(one per agent per env step) sampled during the training iterations, divided by the
wall time of those iterations (``Algorithm.train()`` calls: sampling and learning;
Ray's start-up, the build and the checkpoint are not counted). Writes an RLlib
checkpoint to ``--out`` (``Algorithm.from_checkpoint(out)`` restores it). Needs the
``rllib`` extra, in a venv of its own (ray pins gymnasium).
"""

from __future__ import annotations

import argparse
import math
import numbers
import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

ENV_NAME = "quadformation_formation_v0"
POLICY_ID = "shared"
SMOKE = {"train_batch_size": 240, "minibatch_size": 240, "max_cycles": 100}  # env steps


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line; ``--smoke`` fills in what it implies for options left unset."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenario", default="paper", help="preset name or TOML path (default paper)")
    p.add_argument("--iterations", type=int, default=None, help="training iterations (default 100)")
    p.add_argument("--num-env-runners", type=int, default=2, help="sampling actors (default 2)")
    p.add_argument(
        "--num-envs-per-env-runner", type=int, default=1, help="envs each runner steps (default 1)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of RLlib, torch and the envs")
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join (head:6379, or auto on a node of it);\n"
        "default: start a local Ray with this machine's CPUs",
    )
    p.add_argument("--out", default="results/rllib_ppo", help="checkpoint directory")
    p.add_argument(
        "--train-batch-size",
        type=int,
        default=None,
        help="env steps per iteration (each has one step per agent; default 4000)",
    )
    p.add_argument(
        "--minibatch-size", type=int, default=None, help="steps per SGD minibatch (default 512)"
    )
    p.add_argument("--epochs", type=int, default=None, help="SGD passes per batch (default 10)")
    p.add_argument("--lr", type=float, default=3e-4, help="Adam's step size (default 3e-4)")
    p.add_argument(
        "--max-cycles",
        type=int,
        default=None,
        help="episode length in control periods (default: the scenario's duration)",
    )
    p.add_argument(
        "--smoke",
        action="store_true",
        help=f"one iteration of {SMOKE['train_batch_size']} env steps, one SGD pass,\n"
        f"{SMOKE['max_cycles']}-step episodes (options given explicitly still apply)",
    )
    args = p.parse_args(argv)
    defaults = {"iterations": 100, "train_batch_size": 4000, "minibatch_size": 512, "epochs": 10}
    if args.smoke:
        defaults.update(iterations=1, epochs=1, **SMOKE)
    for name, value in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    _check(args)
    return args


def _check(args: argparse.Namespace) -> None:
    """Reject counts below their minimum, naming the option, its value and what is allowed."""
    minima = {
        "iterations": 1,
        "num_env_runners": 1,
        "num_envs_per_env_runner": 1,
        "train_batch_size": 1,
        "minibatch_size": 1,
        "epochs": 1,
        "seed": 0,
    }
    for name, low in minima.items():
        value = getattr(args, name)
        if value < low:
            flag = "--" + name.replace("_", "-")
            raise SystemExit(f"{flag}={value}; allowed: an int >= {low}")
    if args.max_cycles is not None and args.max_cycles < 1:
        raise SystemExit(f"--max-cycles={args.max_cycles}; allowed: an int >= 1 (or unset)")
    if not (math.isfinite(args.lr) and args.lr > 0):
        raise SystemExit(f"--lr={args.lr}; allowed: a finite number > 0")


def env_config(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments of ``formation_v0.parallel_env``, as RLlib's ``env_config``."""
    config: dict[str, Any] = {"scenario": args.scenario}
    if args.max_cycles is not None:
        config["max_cycles"] = args.max_cycles
    return config


def make_env(config: Mapping[str, Any]) -> Any:
    """The env creator given to ``register_env``: RLlib's wrapper over one ParallelEnv.

    ``config`` is RLlib's ``EnvContext`` (a dict of ``env_config`` plus the runner's
    index); only its keys are passed on. Imported here, inside each runner process.
    """
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from quadformation import formation_v0

    return ParallelPettingZooEnv(formation_v0.parallel_env(**dict(config)))


def warm_compile_cache(config: Mapping[str, Any]) -> None:
    """Reset and step one env here, so that its kernels are in numba's cache before the
    runners start (a bad scenario or argument fails here too, before Ray starts)."""
    from quadformation import formation_v0

    env = formation_v0.parallel_env(**dict(config))
    env.reset(seed=0)
    env.step({a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents})
    env.close()


def map_to_shared_policy(agent_id: str, episode: Any, **kwargs: Any) -> str:
    """RLlib's ``policy_mapping_fn``: every agent acts with the one shared policy."""
    return POLICY_ID


def cpus_per_env_runner(args: argparse.Namespace) -> float:
    """One CPU per runner; on a local Ray with fewer CPUs than runners, a fair share, so
    that every runner is scheduled (Ray would otherwise wait for CPUs forever)."""
    if args.address is not None:
        return 1.0
    cpus = os.cpu_count() or 1
    return min(1.0, cpus / args.num_env_runners)


def build_config(args: argparse.Namespace) -> Any:
    """The PPOConfig: the registered env, the runners, one shared policy, PPO settings."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.connectors.env_to_module import MeanStdFilter
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config(args))
        .env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=args.num_envs_per_env_runner,
            num_cpus_per_env_runner=cpus_per_env_runner(args),
            env_to_module_connector=lambda env, spaces, device: MeanStdFilter(multi_agent=True),
        )
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=map_to_shared_policy)
        # Separate actor and critic networks: the critic's loss is orders of magnitude
        # larger than the policy's (see vf_clip_param) and would drive a shared trunk.
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[128, 128], vf_share_layers=False))
        .training(
            train_batch_size_per_learner=args.train_batch_size,
            minibatch_size=args.minibatch_size,
            num_epochs=args.epochs,
            lr=args.lr,
            gamma=0.99,
            lambda_=0.95,
            # Returns are thousands to tens of thousands in magnitude (the reward is minus
            # the errors in metres, every step): RLlib's default clip of 10 would freeze
            # the critic's loss.
            vf_clip_param=1e6,
        )
        .debugging(seed=args.seed)
    )


def agent_steps(result: Mapping[str, Any]) -> int:
    """Env-agent steps sampled in one iteration, from RLlib's result dict (a number, or a
    dict of numbers per agent)."""
    sampled = result["env_runners"]["num_agent_steps_sampled"]
    if isinstance(sampled, Mapping):
        return int(sum(sampled.values()))
    return int(sampled)


def _fmt(value: Any) -> str:
    """A metric for the progress line ('-' where RLlib has none yet)."""
    return f"{value:.4g}" if isinstance(value, numbers.Real) else "-"


def train(algo: Any, iterations: int) -> tuple[int, float]:
    """Run the iterations, printing one line each; returns (agent steps, wall seconds)."""
    total_steps, total_wall = 0, 0.0
    for it in range(1, iterations + 1):
        t0 = time.perf_counter()
        result = algo.train()
        wall = time.perf_counter() - t0
        steps = agent_steps(result)
        total_steps += steps
        total_wall += wall
        runners = result["env_runners"]
        learner = result.get("learners", {}).get(POLICY_ID, {})
        print(
            f"iteration {it}: {runners['num_env_steps_sampled']} env steps, {steps} agent steps"
            f" in {wall:.1f} s; episode return mean {_fmt(runners.get('episode_return_mean'))}"
            f", episodes {_fmt(runners.get('num_episodes'))}"
            f"; total loss {_fmt(learner.get('total_loss'))}",
            flush=True,
        )
    return total_steps, total_wall


def _ship_this_module_by_value() -> None:
    """Let Ray pickle this file's functions (the env creator, the mapping) by value when
    it is imported rather than run: the runners, on any node, do not have it on their path."""
    if __name__ != "__main__":
        from ray import cloudpickle

        cloudpickle.register_pickle_by_value(sys.modules[__name__])


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    import ray
    from ray.tune.registry import register_env

    t_start = time.perf_counter()
    _ship_this_module_by_value()
    warm_compile_cache(env_config(args))
    if args.address is None:
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False)
    else:
        ray.init(address=args.address)
    try:
        register_env(ENV_NAME, make_env)
        algo = build_config(args).build_algo()
        steps, wall = train(algo, args.iterations)
        out = Path(algo.save_to_path(Path(args.out).resolve()))
        algo.stop()
    finally:
        ray.shutdown()
    # Printed after the shutdown: Ray forwards the runners' output to this stdout
    # asynchronously, and nothing may follow the last line.
    print(f"checkpoint: {out}; {time.perf_counter() - t_start:.1f} s in all", flush=True)
    print(f"frames/s: {steps / wall:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
