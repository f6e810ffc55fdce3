r"""Train the residual-PPO baseline, or a learned-only PPO (ippo, ppo), with SB3.

Residual: action = clip(expert + scale · π(o), −1, 1) (``quadformation.envs.residual``),
with one shared policy over every agent of every env (the SB3 VecEnv presents
agents as rows). From scratch (``--scratch``): action = π(o), held for ``--hold``
periods (default 1: every period).

    python baselines/train_residual.py --pooled hop --reward-mode local \
        --base expert-observer-layer --threads 1 \
        --out baselines/weights/residual_ppo.zip               # the shipped residual-ppo
    python baselines/train_residual.py --scratch --policy error --hold 5 --gamma 0.995 \
        --reward-shape bounded --error-scale 1 --reward-mode local --timesteps 25000000 \
        --log-std-init -2.5 --lr 3e-4 --n-steps 256 --epochs 5 --error-integral 5 \
        --disturbance-estimate 0.5 --pooled hop --threads 1 \
        --out baselines/weights/ippo.zip                       # the shipped ippo (--seed 0)
    python baselines/train_residual.py --scratch --raw-obs --timesteps 4000000 --n-steps 256 \
        --lr 3e-4 --log-std-init -0.5 --target-kl 0.02 --threads 1 \
        --out baselines/weights/ppo_scratch.zip                # the shipped ppo

The defaults with ``--pooled hop --reward-mode local --base expert-observer-layer``
are the shipped residual's (``--seed 0``; the shipped seeds 1 and 2 differ only in
``--seed``): the 'error' actor of
``quadformation.policies.learn`` (zero at the formation), each residual held for
10 control periods, scale 0.75 of the action box, faded out below 0.5 m of
observed position error
(``--gate-radius``), on the training scenario's expert (the ``default`` preset,
with the boundary layer in observer (20)),
reading its neighbours pooled into two sums split by hops to the leader.
docs/benchmark.md tells why.

``--threads N`` sets both torch's threads and numba's (the env's kernels for 64
envs or more run on numba's threads, which share torch's OpenMP pool). With
``--threads 1``, seeds run side by side on a 2-core machine each at about the
speed of one alone.

Writes the model (.zip), its metadata (.json, read by ``quadformation benchmark``)
and a training log (progress.csv; TensorBoard with --tensorboard); with
``--checkpoint-every N``, also the model as it stood every N learner steps × rows
(``<out>_step<N>.zip`` and .json), which ``baselines/choose_checkpoint.py`` chooses
between on a validation run. Uses only the public API. Needs the ``rl`` extra.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

import quadformation as qf
from quadformation.envs.memory import MemoryVecEnv
from quadformation.envs.pooling import PooledVecEnv
from quadformation.envs.residual import HoldVecEnv, ResidualVecEnv
from quadformation.policies.analytic import OBSERVER_LAYER
from quadformation.policies.learn import ErrorResidualPolicy, policy_kwargs_for
from quadformation.studies.benchmark import suite_hash
from quadformation.task.pooling import POOLINGS, pooled_layout

HERE = Path(__file__).resolve().parent


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenario", default="train_mix", help="training scenario (default train_mix)")
    p.add_argument(
        "--timesteps",
        type=int,
        default=5_000_000,
        help="learner steps × rows (each is --hold env agent-steps)",
    )
    p.add_argument("--num-envs", type=int, default=64, help="envs per batch (rows = envs × agents)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scale", type=float, default=0.75, help="residual scale (fraction of the box)")
    p.add_argument("--scratch", action="store_true", help="PPO from scratch (no expert)")
    p.add_argument("--penalty", type=float, default=1.0, help="reward cost of ‖residual‖²")
    p.add_argument(
        "--hold",
        type=int,
        default=None,
        help="control periods each learner action is held (default 10; --scratch: 1)",
    )
    p.add_argument(
        "--gate-radius",
        type=float,
        default=0.5,
        help="the residual's dead-zone radius, m (quadformation.policies.error_gate):\n"
        "the residual fades out below this observed position error (default: 0.5;\n"
        "0 for no gate)",
    )
    p.add_argument(
        "--base",
        default="expert",
        choices=["expert", "expert-observer-layer"],
        help="the residual's base policy: the training scenario's expert (default), or\n"
        "that expert with the boundary layer of quadformation.policies.analytic.\n"
        "OBSERVER_LAYER in observer (20) (recorded as base_observer_layer in the JSON)",
    )
    p.add_argument(
        "--followers-only",
        action="store_true",
        help="the residual acts only on agents without a leader link (b_i = 0);\n"
        "the leader-linked agents fly the expert (ResidualVecEnv followers_only)",
    )
    p.add_argument("--episode-seconds", type=float, default=20.0, help="training episode length")
    p.add_argument("--n-steps", type=int, default=128)
    p.add_argument("--batch-size", type=int, default=8192)
    p.add_argument("--epochs", type=int, default=3)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--log-std-init", type=float, default=-1.0)
    p.add_argument("--target-kl", type=float, default=0.02)
    p.add_argument("--reward-mode", default="team", choices=["team", "local"])
    p.add_argument(
        "--centroid-weight",
        type=float,
        default=1.0,
        help="weight of the centroid error in the training reward (the env's centroid_weight)",
    )
    p.add_argument(
        "--reward-shape",
        default="linear",
        choices=["linear", "bounded"],
        help="the env's reward_shape (quadformation.task.reward): 'bounded' pays\n"
        "s/(s + e) per error term, so that flying on always beats crashing",
    )
    p.add_argument("--error-scale", type=float, default=1.0, help="the env's error_scale s, m")
    p.add_argument("--sde", action="store_true", help="state-dependent exploration (gSDE)")
    p.add_argument(
        "--raw-obs",
        action="store_true",
        help="feed raw observations to an MlpPolicy (default: VecNormalize running statistics,\n"
        "frozen into the model's JSON at the end). The 'error' policy always sees raw\n"
        "observations: it scales them itself and a shifted mean would move its zero",
    )
    p.add_argument(
        "--policy",
        default=None,
        choices=["error", "mlp"],
        help="network: 'error' (quadformation.policies.learn.ErrorResidualPolicy, zero at the\n"
        "formation) or 'mlp' (SB3's MlpPolicy on the whole observation); default:\n"
        "'error' for the residual, 'mlp' with --scratch",
    )
    p.add_argument(
        "--error-integral",
        type=float,
        default=0.0,
        metavar="TAU",
        help="with --scratch: append each agent's leaky error integral, leak time constant\n"
        "TAU s (quadformation.task.memory), to the observation; the 'error' actor reads\n"
        "it (default 0: none)",
    )
    p.add_argument(
        "--disturbance-estimate",
        type=float,
        default=0.0,
        metavar="TAU_D",
        help="with --scratch: append each agent's disturbance estimate, filter time\n"
        "constant TAU_D s (quadformation.task.memory), after it (default 0: none)",
    )
    p.add_argument(
        "--pooled",
        nargs="?",
        const="sum",
        default=None,
        choices=POOLINGS,
        help="the learner sees each agent's neighbour slots summed into one ('sum', the\n"
        "default of a bare --pooled), or into two split by hops to the leader ('hop';\n"
        "'hop_normalised' divides them by the agent's heard weight, as the expert does)\n"
        "(quadformation.task.pooling): the model then runs on any graph and numbering",
    )
    p.add_argument(
        "--edge",
        action="store_true",
        help="the residual's actor is the edge actor: one MLP on each neighbour slot's\n"
        "errors, summed (quadformation.policies.learn.EdgeMlpExtractor): its residuals\n"
        "sum to zero over a team on an undirected graph, and it runs on any graph",
    )
    p.add_argument(
        "--edge-leader",
        action="store_true",
        help="with --edge: the actor also reads the agent's leader error and leader\n"
        "velocity error, through a second MLP added to the slots' sum",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=2,
        help="torch's and numba's threads (default 2; 1 to run seeds side by side)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=0,
        help="also save the model every N learner steps × rows, as <out>_step<N>.zip with "
        "its .json (0, the default: only at the end); for choosing a checkpoint on validation",
    )
    p.add_argument("--out", default=str(HERE / "weights" / "residual_ppo.zip"))
    p.add_argument("--tensorboard", action="store_true")
    return p.parse_args(argv)


class EpisodeErrors(BaseCallback):
    """Logs the errors at the end of the episodes that ended in each rollout.

    ``rollout/ep_final_formation_error`` and ``rollout/ep_final_centroid_error``
    (m): the mean, over the rows that ended, of E_f and E_c on their episode's
    last step (the SB3 VecEnv puts them in those rows' infos; capped on a crash
    step). ``rollout/ep_crash_fraction``: the share of ended rows that crashed.
    Reads the infos only: the training is the same with or without it.
    """

    def __init__(self) -> None:
        super().__init__()
        self._sums = np.zeros(3)
        self._count = 0

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        for r in np.flatnonzero(self.locals["dones"]):
            info = infos[r]
            crashed = float(info.get("crash_code", 0) != 0)
            self._sums += (info["formation_error"], info["centroid_error"], crashed)
            self._count += 1
        return True

    def _on_rollout_end(self) -> None:
        if self._count:
            mean = self._sums / self._count
            self.logger.record("rollout/ep_final_formation_error", float(mean[0]))
            self.logger.record("rollout/ep_final_centroid_error", float(mean[1]))
            self.logger.record("rollout/ep_crash_fraction", float(mean[2]))
        self._sums[:] = 0.0
        self._count = 0


class Checkpoints(BaseCallback):
    """Calls ``save(timesteps)`` each time the learner passes another ``every``
    steps × rows, before ``total`` (the final model is saved after training)."""

    def __init__(self, every: int, total: int, save: Callable[[int], None]) -> None:
        super().__init__()
        self._every, self._total, self._save = every, total, save
        self._next = every

    def _on_step(self) -> bool:
        if self._next < self._total and self.num_timesteps >= self._next:
            self._save(self.num_timesteps)
            while self._next <= self.num_timesteps:
                self._next += self._every
        return True


def _preset_of(gains: qf.Gains) -> str:
    """The name of the preset ``gains`` is (the training scenario's expert)."""
    from quadformation.control.gains import PRESETS

    for name, preset in PRESETS.items():
        if preset == gains:
            return name
    raise ValueError(f"the training scenario's gains are no preset: {gains}")


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    if args.hold is None:
        args.hold = 1 if args.scratch else 10
    if args.policy is None:
        args.policy = "mlp" if args.scratch else "error"
    if args.threads < 1:
        raise SystemExit(f"--threads={args.threads}: must be >= 1")
    if args.checkpoint_every < 0:
        raise SystemExit(f"--checkpoint-every={args.checkpoint_every}: must be >= 0 (0: none)")
    torch.set_num_threads(args.threads)
    # The env's threaded kernels size the OpenMP pool torch shares to numba's
    # thread count at every step; numba's pool cannot grow past its start size.
    before = numba.get_num_threads()
    numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    try:
        return _train(args)
    finally:  # a caller in the same process (the tests) keeps its own setting
        numba.set_num_threads(before)


def _train(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    # Episode lengths differ per env (uniform in [T/2, T]) so that the batch does
    # not move through the episode in lock-step: with equal lengths every
    # rollout would hold one phase of the episode only, and the critic, which
    # does not see time, would chase a moving target.
    steps = round(args.episode_seconds / qf.load_scenario(args.scenario).time.control_period)
    lengths = np.random.default_rng(args.seed).integers(steps // 2, steps + 1, args.num_envs)
    venv = qf.make_sb3_vec_env(
        args.scenario,
        num_envs=args.num_envs,
        max_cycles=lengths,
        reward_mode=args.reward_mode,
        centroid_weight=args.centroid_weight,
        reward_shape=args.reward_shape,
        error_scale=args.error_scale,
    )
    venv.seed(args.seed)
    for flag, value in (
        ("--error-integral", args.error_integral),
        ("--disturbance-estimate", args.disturbance_estimate),
    ):
        if not (0.0 <= value < float("inf")):
            raise SystemExit(f"{flag}={value}: must be finite and >= 0 (s)")
        if value and not args.scratch:
            raise SystemExit(f"{flag} applies with --scratch only (the expert reads raw obs)")
    if args.edge and (args.scratch or args.pooled or args.policy != "error"):
        raise SystemExit("--edge is an actor of the residual: not with --scratch, --pooled "
                         "or --policy mlp")  # fmt: skip
    if args.edge_leader and not args.edge:
        raise SystemExit("--edge-leader is a term of the edge actor: pass --edge too")
    if args.base != "expert" and args.scratch:
        raise SystemExit("--base applies to the residual only (not with --scratch)")
    if args.followers_only and args.scratch:
        raise SystemExit("--followers-only applies to the residual only (not with --scratch)")
    leak, tau_d = args.error_integral or None, args.disturbance_estimate or None
    memory = leak is not None or tau_d is not None
    if memory:
        venv_in = MemoryVecEnv(venv, leak, tau_d)
        width = venv_in.memory.width
    else:
        venv_in, width = venv, 0
    env = (
        HoldVecEnv(venv_in, args.hold)
        if args.scratch
        else ResidualVecEnv(
            venv,
            scale=args.scale,
            base=args.base,
            penalty=args.penalty,
            hold=args.hold,
            gate_radius=args.gate_radius or None,
            followers_only=args.followers_only,
        )
    )
    if args.pooled:  # outermost: the expert, the gate and the memory read the full view
        env = PooledVecEnv(env, args.pooled)
    # Returns are normalised for the critic (training-time only). An MlpPolicy's
    # observations are standardised with running statistics unless --raw-obs
    # (raw, they mix metres, m/s and radians over two orders of magnitude); the
    # statistics are frozen into the JSON at the end and applied by the
    # benchmark's loader. The residual wrapper's expert sits inside and sees
    # raw observations, as does the 'error' actor (it scales them itself).
    normalize = not args.raw_obs and args.policy == "mlp"
    env = VecNormalize(VecMonitor(env), norm_obs=normalize, norm_reward=True, gamma=args.gamma)
    if args.policy == "mlp":
        policy, policy_kwargs = "MlpPolicy", {"net_arch": [128, 128]}
    else:
        # Flying alone (--scratch), the actor also reads the reference's acceleration.
        layout = pooled_layout(venv.core.layout, args.pooled) if args.pooled else venv.core.layout
        policy_kwargs = policy_kwargs_for(
            layout, feedforward=args.scratch, memory=width, edge=args.edge,
            edge_leader=args.edge_leader,
        )  # fmt: skip
        policy = ErrorResidualPolicy
    model = PPO(
        policy,
        env,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.epochs,
        learning_rate=args.lr,
        gamma=args.gamma,
        gae_lambda=args.gae_lambda,
        ent_coef=args.ent_coef,
        target_kl=args.target_kl,
        use_sde=args.sde,
        policy_kwargs={**policy_kwargs, "log_std_init": args.log_std_init},
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    if not args.scratch:
        # Start as the expert: zero-mean residual (last layer of the actor at zero).
        with torch.no_grad():
            for p in model.policy.action_net.parameters():
                p.zero_()
    log_dir = out.with_suffix("")
    formats = ["csv", "stdout"] + (["tensorboard"] if args.tensorboard else [])
    model.set_logger(configure(str(log_dir), formats))
    t0 = time.time()

    def save(path: Path, timesteps: int) -> None:
        """The model at ``path`` and its metadata beside it (.json)."""
        model.save(path)
        meta = _metadata(args, timesteps, time.time() - t0, leak, tau_d)
        if normalize:
            meta["observation_normalization"] = {
                "mean": env.obs_rms.mean.tolist(),
                "var": env.obs_rms.var.tolist(),
                "epsilon": float(env.epsilon),
                "clip": float(env.clip_obs),
            }
        if path != out:
            meta["checkpoint_of"] = out.name
        path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")

    callbacks: list[BaseCallback] = [EpisodeErrors()]
    if args.checkpoint_every:
        callbacks.append(
            Checkpoints(
                args.checkpoint_every,
                args.timesteps,
                lambda n: save(out.with_name(f"{out.stem}_step{n}{out.suffix}"), n),
            )
        )
    model.learn(total_timesteps=args.timesteps, callback=callbacks, progress_bar=False)
    model.logger.close()  # flush and close progress.csv
    save(out, args.timesteps)
    print(f"saved {out} after {time.time() - t0:.0f} s")
    return 0


def _metadata(
    args: argparse.Namespace, timesteps: int, wall: float, leak: float | None, tau_d: float | None
) -> dict[str, Any]:
    """What ``quadformation benchmark`` needs to rebuild the model's setting, and how it
    was trained (the observation statistics are the caller's)."""
    meta = {
        "kind": "policy" if args.scratch else "residual",
        "scale": None if args.scratch else args.scale,
        "hold": args.hold,
        "gate_radius": None if args.scratch else (args.gate_radius or None),
        # The expert the residual was trained on: the benchmark rebuilds that base.
        "base_gains": None if args.scratch else _preset_of(qf.load_scenario(args.scenario).gains),
        "scenario": args.scenario,
        "episode_seconds": args.episode_seconds,
        "timesteps": timesteps,
        "seed": args.seed,
        "wall_seconds": round(wall, 1),
        "hyperparameters": {
            k: getattr(args, k)
            for k in ("num_envs", "n_steps", "batch_size", "epochs", "lr", "gamma",
                      "gae_lambda", "ent_coef", "log_std_init", "target_kl", "reward_mode",
                      "centroid_weight", "reward_shape", "error_scale", "sde",
                      "penalty", "raw_obs", "policy")
        },
        "command": "python baselines/train_residual.py " + " ".join(sys.argv[1:]),
        # The held-out suite this model was kept away from, as it stood (docs/benchmark.md).
        "heldout_hash": suite_hash("heldout"),
        "error_integral": None if leak is None else {"leak_seconds": leak},
        "disturbance_estimate": None if tau_d is None else {"filter_seconds": tau_d},
        "pooled_slots": {None: None, "sum": True}.get(args.pooled, args.pooled),
        "followers_only": args.followers_only or None,
        # The base's observer (20) boundary layer (m/s), on top of base_gains.
        "base_observer_layer": OBSERVER_LAYER
        if not args.scratch and args.base == "expert-observer-layer"
        else None,
        "actor": ("edge_leader" if args.edge_leader else "edge") if args.edge else None,
        "versions": {"quadformation": qf.__version__, "torch": torch.__version__,
                     "numpy": np.__version__},
    }  # fmt: skip
    if args.scratch:  # residual-only settings do not apply
        del meta["scale"]
        del meta["gate_radius"]
        del meta["hyperparameters"]["penalty"]
    for entry in (
        "error_integral", "disturbance_estimate", "pooled_slots", "followers_only", "actor",
        "base_observer_layer",
    ):  # fmt: skip
        if meta[entry] is None:
            del meta[entry]
    return meta


if __name__ == "__main__":
    sys.exit(main())
