r"""Train BenchMARL's MAPPO on a quadformation task (``quadformation.benchmarl``).

    python baselines/benchmarl_mappo.py --smoke                           # one short iteration
    python baselines/benchmarl_mappo.py --task paper --frames 3000000 --out results/benchmarl

The experiment is BenchMARL's own: ``QuadformationTask.<TASK>.get_from_yaml()``
(the task's shipped config: the env's defaults), ``MappoConfig`` and
``MlpConfig`` (actor and critic) and ``ExperimentConfig`` from BenchMARL's YAML
files, with these changes: every device is the CPU, the collection runs
``--n-envs`` envs as one batch (the task's env is vectorised) and
``--frames-per-batch`` frames per iteration, the loggers are BenchMARL's CSV
logger only, and the experiment's folder is under ``--out``. MAPPO's critic
reads the task's ``"state"`` (BenchMARL's rule when a task has one).

``--smoke`` runs one small iteration (16 envs × 32 steps, 4 passes over 4 minibatches of 128
frames, evaluation and logging off) to check that everything fits together.

Units: a **frame** is BenchMARL's: one step of one env, all its agents (an
env step of the paper's three-drone team is three agent-steps). The script
times ``experiment.run()`` (collection and training, each iteration's
evaluation and logging too when they are on); building the experiment and a
warm-up step that loads numba's compiled kernels are before the clock starts.
The last line of stdout is ``frames/s: <number>``, the frames collected over
that wall time; the line before it gives the same rate in agent-steps/s.

Needs the ``benchmarl`` extra (``pip install 'quadformation[benchmarl]'``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import torch
from benchmarl.algorithms import MappoConfig
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models import MlpConfig

from quadformation.benchmarl import QuadformationTask

DEFAULT_N_ENVS = 64  # the threaded step kernel's smallest batch
DEFAULT_FRAMES_PER_BATCH = 6400  # 100 steps (1 s of flight) of each of 64 envs
DEFAULT_FRAMES = 3_000_000  # BenchMARL's default experiment length
SMOKE_N_ENVS = 16
SMOKE_FRAMES_PER_BATCH = 512  # 32 steps of each of 16 envs
SMOKE_MINIBATCH = 128
TASKS = [task.name.lower() for task in QuadformationTask]


def positive_int(text: str) -> int:
    """An argparse type: a whole number >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number >= 1")
    return value


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", default="paper", choices=TASKS, help="the task (default paper)")
    p.add_argument(
        "--frames",
        type=positive_int,
        default=DEFAULT_FRAMES,
        help=f"env steps to collect in all (default {DEFAULT_FRAMES:,}; --smoke: one batch)",
    )
    p.add_argument(
        "--frames-per-batch",
        type=positive_int,
        default=DEFAULT_FRAMES_PER_BATCH,
        help="env steps per iteration, a multiple of --n-envs "
        f"(default {DEFAULT_FRAMES_PER_BATCH})",
    )
    p.add_argument(
        "--n-envs",
        type=positive_int,
        default=DEFAULT_N_ENVS,
        help=f"envs stepped as one batch (default {DEFAULT_N_ENVS})",
    )
    p.add_argument("--seed", type=int, default=0, help="the experiment's seed (default 0)")
    p.add_argument(
        "--threads",
        type=positive_int,
        default=1,
        help="torch intra-op threads (default 1: BenchMARL's networks are small; on a busy\n"
        "2-core machine a second thread made each optimiser step many times slower)",
    )
    p.add_argument(
        "--out",
        default="results/benchmarl",
        help="BenchMARL's save folder: each run makes its experiment folder in it",
    )
    p.add_argument("--smoke", action="store_true", help="one short iteration (a quick check)")
    args = p.parse_args(argv)
    if args.smoke:
        args.n_envs, args.frames_per_batch = SMOKE_N_ENVS, SMOKE_FRAMES_PER_BATCH
        args.frames = args.frames_per_batch
    if args.frames_per_batch % args.n_envs:
        p.error(
            f"--frames-per-batch={args.frames_per_batch} is not a multiple of "
            f"--n-envs={args.n_envs}"
        )
    return args


def experiment_config(args: argparse.Namespace) -> ExperimentConfig:
    """BenchMARL's default experiment, on the CPU, with the run's sizes (see the docstring)."""
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.on_policy_n_envs_per_worker = args.n_envs
    cfg.on_policy_collected_frames_per_batch = args.frames_per_batch
    cfg.max_n_frames = args.frames
    cfg.loggers = ["csv"]
    cfg.render = False
    cfg.save_folder = str(Path(args.out).resolve())
    if args.smoke:
        cfg.max_n_frames, cfg.max_n_iters = None, 1
        cfg.on_policy_minibatch_size = SMOKE_MINIBATCH
        cfg.on_policy_n_minibatch_iters = SMOKE_FRAMES_PER_BATCH // SMOKE_MINIBATCH
        cfg.evaluation = False
        cfg.evaluation_episodes = 1  # BenchMARL builds its test env even with evaluation off
        cfg.loggers = []
        cfg.create_json = False
    elif cfg.evaluation:
        # BenchMARL's interval, rounded to whole iterations (its config requires a multiple).
        per_batch = args.frames_per_batch
        cfg.evaluation_interval = max(per_batch, cfg.evaluation_interval // per_batch * per_batch)
    cfg.checkpoint_at_end = not args.smoke
    return cfg


def warm_up(task: Any, n_envs: int, seed: int) -> None:
    """Step a throwaway env of the run's batch size once, so that numba's kernels (compiled or
    loaded from its cache) are ready before the clock starts."""
    env = task.get_env_fun(num_envs=n_envs, continuous_actions=True, seed=seed, device="cpu")()
    env.rand_step(env.reset())
    env.close()


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    torch.set_num_threads(args.threads)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    task = QuadformationTask[args.task.upper()].get_from_yaml()
    warm_up(task, args.n_envs, args.seed)
    experiment = Experiment(
        task=task,
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=args.seed,
        config=experiment_config(args),
    )
    n_agents = sum(len(agents) for agents in experiment.group_map.values())
    start = time.perf_counter()
    experiment.run()
    wall = time.perf_counter() - start
    frames = experiment.total_frames
    print(f"task {args.task}: {frames} frames in {experiment.n_iters_performed} iteration(s)")
    print(f"experiment folder: {experiment.folder_name}")
    print(f"wall {wall:.2f} s; agent-steps/s: {frames * n_agents / wall:.1f}")
    print(f"frames/s: {frames / wall:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
