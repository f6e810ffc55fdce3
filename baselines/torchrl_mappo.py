r"""Train MAPPO on the native batched TorchRL env (``quadformation.make_torchrl_env``).

    python baselines/torchrl_mappo.py --smoke                   # one short iteration
    python baselines/torchrl_mappo.py --out results/mappo       # a full run: 100 M frames

What it trains, in the ``acceleration`` action mode (the env's default):

* **Actor** (decentralised, one set of parameters shared by every agent): agent
  i's local observation ``("agents", "observation")`` [i], standardised by running
  statistics, through an MLP (TorchRL's ``MultiAgentMLP`` with ``share_params``)
  to the mean of a ``TanhNormal`` over the action box [-1, 1]; its scale is a
  learned, state-independent parameter. It writes ``("agents", "action")`` and
  ``("agents", "action_log_prob")``.
* **Critic** (centralised): one value per env from the group's observations
  (every agent's, standardised, concatenated), written to each agent as
  ``("agents", "state_value")``. The observations, not the env's ``"state"``:
  the reward is a function of the relative errors they carry (neighbour and
  leader errors) while ``"state"`` holds world-frame positions whose range grows
  with the reference's path and leaves out the formation offsets, and they also
  hold each agent's previous action, the input the attitude loop is still
  working through. One value for the team, because the reward is the team's.
* **Loss**: TorchRL's ``ClipPPOLoss`` on the group's keys, GAE advantages
  (standardised over each batch), rewards divided by a running standard deviation
  of the discounted return (SB3 ``VecNormalize``'s rule), gradient norm clipping.

Two choices differ from the env's defaults, both for training only:

* **Crash penalty.** With the default (10) a crash pays: an episode that ends
  costs the crash step and nothing after it, while staying costs the errors on
  every later step (about 15 per step at the paper's start, so about 1,500 at
  γ = 0.99). The script's default penalty is ``(cap_f + cap_c) / (1 − γ)``, the
  capped errors of docs/env.md over the discount's horizon (38,629 for the
  paper's team at γ = 0.99): no run that stays can cost more, so crashing never
  pays.
* **Episode length.** Episodes last ``--episode-seconds`` (10 s), each env's
  drawn once, uniformly in [T/2, T], from the seed: the envs then stop moving
  through their episodes in lock-step, and resets come more often than every
  40 s (most of what the policy must learn happens in the first seconds).
  Truncations are bootstrapped from the critic, terminations are not.

Exploration starts at a scale of 0.1 (``--init-std``, before the tanh; about
4 m/s² at the env's acceleration scale). Zero-mean noise alone drives the team
away from its reference, the faster the larger it is: at 0.3 most envs of a
batch crashed together, every 4 to 5 s.

Threads: ``--threads`` sets torch's threads for the PPO update. The env's
kernels for 64 envs or more run on numba's threads, which share torch's OpenMP
pool and set its size (``NUMBA_NUM_THREADS``, all cores by default) on every
step, so the script sets it back before each update. One thread is the default:
on two cores, two threads were faster only while nothing else ran, and several
times slower when other processes shared the cores.

Units: a **frame** here is one agent's step in one env (agent-steps, the unit of
the project's other speed and budget figures), so one env step of the paper's
team is 3 frames. ``--frames`` and ``--frames-per-batch`` count them, and
``frames/s`` is the frames collected divided by the wall time of the training
loop: collection, advantages and PPO updates, from the first collection to the
end of the last update (numba's compile, done by a warm-up step before, and
building the env and networks are not in it). The last line of stdout is
``frames/s: <number>`` over the whole run.

Writes, in ``--out``: ``actor.pt`` (the actor's ``state_dict``, normalisation
statistics included) and ``run.json`` (the resolved configuration, the env's
arguments, the versions, the per-iteration log and the final metrics).
``load_actor(out)`` rebuilds the actor from both. Seeded (``torch.manual_seed``,
``env.set_seed``): the same command on the same machine, versions and
``--threads`` gives the same weights. Uses only ``import quadformation as qf``
plus torch, torchrl and tensordict; runs on torchrl 0.11 and 0.15.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import tensordict
import torch
import torchrl
from tensordict import TensorDictBase
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
from torch import nn
from torchrl.modules import MLP, MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

try:  # torchrl >= 0.11 (0.15 keeps only this name)
    from torchrl.collectors import Collector
except ImportError:  # pragma: no cover - older torchrl
    from torchrl.collectors import SyncDataCollector as Collector

import quadformation as qf

GROUP = "agents"
OBS = (GROUP, "observation")
ACTION = (GROUP, "action")
LOG_PROB = (GROUP, "action_log_prob")
VALUE = (GROUP, "state_value")
REWARD = (GROUP, "reward")
INFO = (GROUP, "info")

SMOKE_NUM_ENVS = 64  # the threaded kernels, as in a full run: the smoke compiles what it needs
SMOKE_STEPS = 32  # env steps per env in the smoke's one batch
DEFAULT_NUM_ENVS = 256
DEFAULT_STEPS_PER_BATCH = 100  # env steps per env per batch: 1 s at the 10 ms control period
DEFAULT_FRAMES = 100_000_000  # about an hour on two cores at the rates in docs/torchrl.md
ACTOR_FILE, RECORD_FILE = "actor.pt", "run.json"


# -- command line ----------------------------------------------------------------------------
def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring for units)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scenario", default="paper", help="scenario name or TOML file (default paper)")
    p.add_argument(
        "--num-envs",
        type=int,
        default=None,
        help=f"envs in the batch (default {DEFAULT_NUM_ENVS}; --smoke: {SMOKE_NUM_ENVS})",
    )
    p.add_argument(
        "--frames",
        type=int,
        default=None,
        help=f"total agent-steps to collect (default {DEFAULT_FRAMES:,}; --smoke: one batch)",
    )
    p.add_argument(
        "--frames-per-batch",
        type=int,
        default=None,
        help="agent-steps per collected batch, a multiple of num_envs × n_agents\n"
        f"(default: {DEFAULT_STEPS_PER_BATCH} env steps of every env; --smoke: {SMOKE_STEPS})",
    )
    p.add_argument("--seed", type=int, default=0, help="torch and env seed (default 0)")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch intra-op threads for the PPO update (default 1; see the docstring)",
    )
    p.add_argument(
        "--out", default="results/torchrl_mappo", help="output directory (actor.pt, run.json)"
    )
    p.add_argument("--smoke", action="store_true", help="one short iteration (a quick check)")
    h = p.add_argument_group("hyper-parameters")
    h.add_argument("--lr", type=float, default=3e-4, help="Adam learning rate (default 3e-4)")
    h.add_argument("--epochs", type=int, default=4, help="PPO epochs per batch (default 4)")
    h.add_argument("--minibatches", type=int, default=4, help="minibatches per epoch (default 4)")
    h.add_argument("--gamma", type=float, default=0.99, help="discount (default 0.99)")
    h.add_argument("--lmbda", type=float, default=0.95, help="GAE λ (default 0.95)")
    h.add_argument("--clip-epsilon", type=float, default=0.2, help="PPO clip (default 0.2)")
    h.add_argument("--entropy-coef", type=float, default=0.0, help="entropy bonus (default 0)")
    h.add_argument("--max-grad-norm", type=float, default=1.0, help="gradient clip (default 1)")
    h.add_argument("--hidden", type=int, default=128, help="units per hidden layer (default 128)")
    h.add_argument(
        "--init-std", type=float, default=0.1, help="initial action std, pre-tanh (default 0.1)"
    )
    h.add_argument(
        "--episode-seconds",
        type=float,
        default=10.0,
        help="training episode length T; each env's is drawn in [T/2, T] (default 10)",
    )
    h.add_argument(
        "--crash-penalty",
        type=float,
        default=None,
        help="reward cost of a crash (default (cap_f + cap_c) / (1 - gamma))",
    )
    args = p.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # for the record's command
    return args


def _require(ok: bool, name: str, value: object, allowed: str) -> None:
    """Raise the project's error for a bad command-line value: name, value, what is allowed."""
    if not ok:
        raise ValueError(f"{name}={value!r}; allowed {allowed}")


def resolve(args: argparse.Namespace, n_agents: int) -> argparse.Namespace:
    """Fill the size defaults (the smoke's or a full run's) and check every value."""
    args = argparse.Namespace(**vars(args))
    if args.num_envs is None:
        args.num_envs = SMOKE_NUM_ENVS if args.smoke else DEFAULT_NUM_ENVS
    _require(args.num_envs >= 1, "--num-envs", args.num_envs, ">= 1")
    step = args.num_envs * n_agents  # frames in one env step of the batch
    if args.frames_per_batch is None:
        args.frames_per_batch = step * (SMOKE_STEPS if args.smoke else DEFAULT_STEPS_PER_BATCH)
    _require(
        args.frames_per_batch >= step and args.frames_per_batch % step == 0,
        "--frames-per-batch",
        args.frames_per_batch,
        f"a positive multiple of num_envs × n_agents = {args.num_envs} × {n_agents} = {step}",
    )
    if args.frames is None:
        args.frames = args.frames_per_batch if args.smoke else DEFAULT_FRAMES
    _require(args.frames >= 1, "--frames", args.frames, ">= 1")
    _require(args.seed >= 0, "--seed", args.seed, ">= 0")
    _require(args.threads >= 1, "--threads", args.threads, ">= 1")
    _require(args.lr > 0, "--lr", args.lr, "> 0")
    _require(args.epochs >= 1, "--epochs", args.epochs, ">= 1")
    rows = args.frames_per_batch // n_agents
    _require(
        1 <= args.minibatches <= rows,
        "--minibatches",
        args.minibatches,
        f"1 ... {rows} (the batch's env steps)",
    )
    _require(0 < args.gamma < 1, "--gamma", args.gamma, "0 < gamma < 1")
    _require(0 <= args.lmbda <= 1, "--lmbda", args.lmbda, "0 <= lmbda <= 1")
    _require(args.clip_epsilon > 0, "--clip-epsilon", args.clip_epsilon, "> 0")
    _require(args.entropy_coef >= 0, "--entropy-coef", args.entropy_coef, ">= 0")
    _require(args.max_grad_norm > 0, "--max-grad-norm", args.max_grad_norm, "> 0")
    _require(args.hidden >= 1, "--hidden", args.hidden, ">= 1")
    _require(args.init_std > 0, "--init-std", args.init_std, "> 0")
    _require(args.episode_seconds > 0, "--episode-seconds", args.episode_seconds, "> 0")
    if args.crash_penalty is not None:
        _require(args.crash_penalty >= 0, "--crash-penalty", args.crash_penalty, ">= 0")
    args.iterations = math.ceil(args.frames / args.frames_per_batch)
    return args


# -- env ----------------------------------------------------------------------------------------
def env_kwargs(args: argparse.Namespace, scenario: qf.Scenario, caps: tuple[float, float]) -> dict:
    """The env's keyword arguments: per-env episode lengths drawn from the seed, the crash
    penalty (by default the capped errors over the discount's horizon, see the docstring)."""
    steps = max(1, round(args.episode_seconds / scenario.time.control_period))
    lengths = np.random.default_rng(args.seed).integers(
        max(1, steps // 2), steps + 1, args.num_envs
    )
    penalty = args.crash_penalty
    if penalty is None:
        penalty = (caps[0] + caps[1]) / (1.0 - args.gamma)
    return {"max_cycles": lengths, "crash_penalty": float(penalty)}


def warm_up(env: Any, seed: int) -> None:
    """Compile the env's kernels (numba, on first use) outside the timed loop, then re-seed:
    the collector's first reset then draws the seeded episodes as if nothing had run."""
    td = env.reset()
    td.set(ACTION, torch.zeros(env.full_action_spec[ACTION].shape))
    env.step(td)
    env.set_seed(seed)


# -- networks -----------------------------------------------------------------------------------
class RunningNorm(nn.Module):
    """Standardise the last dimension with running mean and variance.

    The statistics are buffers (saved in the ``state_dict``), changed only by
    :meth:`update`, in place: once per batch, before its PPO epochs, so they are
    fixed through the epochs and the loss module (which holds these same
    tensors) sees them. The stored log-probabilities are the collector's, so the
    PPO ratio also covers the change of statistics. The output is clipped to
    ±clip; an entry that has been constant so far maps to 0, not to a huge number.
    """

    def __init__(self, size: int, clip: float = 10.0) -> None:
        super().__init__()
        self.clip = clip
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the rows of ``x`` (..., size) into the statistics (Chan et al.'s pairwise rule)."""
        x = x.reshape(-1, self.mean.numel()).to(torch.float64)
        n = float(x.shape[0])
        mean, var = x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = mean - self.mean
        m2 = self.var * self.count + var * n + delta**2 * self.count * n / total
        self.mean.add_(delta * n / total)
        self.var.copy_(m2 / total)
        self.count.fill_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        scale = torch.rsqrt(self.var + 1e-8).to(x.dtype)
        return ((x - self.mean.to(x.dtype)) * scale).clamp(-self.clip, self.clip)


class TeamValue(nn.Module):
    """Centralised critic: every agent's observation (..., n, d) → one value per env,
    repeated for each agent (..., n, 1), the shape of the group's rewards."""

    def __init__(self, obs_dim: int, n_agents: int, hidden: int) -> None:
        super().__init__()
        self.norm = RunningNorm(obs_dim)
        self.mlp = MLP(
            in_features=n_agents * obs_dim,
            out_features=1,
            num_cells=[hidden, hidden],
            activation_class=nn.Tanh,
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        value = self.mlp(self.norm(obs).flatten(-2, -1))
        return value.unsqueeze(-2).expand(*obs.shape[:-1], 1)


def build_actor(
    obs_dim: int, action_dim: int, n_agents: int, hidden: int, init_std: float
) -> ProbabilisticActor:
    """The shared decentralised actor: local observation → TanhNormal over [-1, 1]^A.

    The mean's last layer starts at 1 % of its default scale, so the first
    policy commands about zero acceleration and explores through the scale.
    """
    mlp = MultiAgentMLP(
        n_agent_inputs=obs_dim,
        n_agent_outputs=action_dim,
        n_agents=n_agents,
        centralized=False,
        share_params=True,
        num_cells=[hidden, hidden],
        activation_class=nn.Tanh,
    )
    weights = [p for name, p in mlp.named_parameters() if name.endswith("weight")]
    biases = [p for name, p in mlp.named_parameters() if name.endswith("bias")]
    with torch.no_grad():
        weights[-1].mul_(0.01)
        biases[-1].zero_()
    net = nn.Sequential(
        RunningNorm(obs_dim),
        mlp,
        AddStateIndependentNormalScale(
            action_dim, scale_mapping="exp", init_value=math.log(init_std)
        ),
    )
    module = TensorDictModule(net, in_keys=[OBS], out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    return ProbabilisticActor(
        module,
        in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[ACTION],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True,
    )


def build_critic(obs_dim: int, n_agents: int, hidden: int) -> TensorDictModule:
    """The centralised critic as a TensorDictModule on the group's observations."""
    return TensorDictModule(TeamValue(obs_dim, n_agents, hidden), in_keys=[OBS], out_keys=[VALUE])


def running_norms(*modules: nn.Module) -> list[RunningNorm]:
    """Every :class:`RunningNorm` inside the given modules."""
    return [m for module in modules for m in module.modules() if isinstance(m, RunningNorm)]


def saved_state(actor: nn.Module) -> dict[str, torch.Tensor]:
    """The actor's ``state_dict``, tensors only: torchrl 0.11 adds two non-tensor entries
    (``__batch_size``, ``__device``) to a ``MultiAgentMLP``'s, which 0.15 rejects."""
    return {k: v for k, v in actor.state_dict().items() if isinstance(v, torch.Tensor)}


def load_actor(out: str | Path) -> tuple[ProbabilisticActor, dict]:
    """The actor a run saved in ``out`` (``actor.pt`` + ``run.json``) and the run's record.

    Loads in torchrl 0.11 and 0.15 whichever saved it: the non-tensor entries this
    torchrl expects are taken from the fresh actor itself, every tensor must match.
    """
    out = Path(out)
    record = json.loads((out / RECORD_FILE).read_text(encoding="utf-8"))
    actor = build_actor(**record["actor"])
    state = torch.load(out / ACTOR_FILE, weights_only=True)
    own = actor.state_dict()
    state.update({k: v for k, v in own.items() if not isinstance(v, torch.Tensor)})
    actor.load_state_dict(state)
    return actor, record


# -- training -----------------------------------------------------------------------------------
class ReturnScale:
    """Divide rewards by a running standard deviation of the discounted return.

    Each env keeps its running return ``R ← γ·R + r`` (zeroed when its episode
    ends); the variance of R over all steps seen so far scales the rewards the
    critic and the advantages see (SB3 ``VecNormalize``'s reward rule). The
    logged rewards are the env's own.
    """

    def __init__(self, num_envs: int, gamma: float) -> None:
        self.gamma = gamma
        self.returns = torch.zeros(num_envs, dtype=torch.float64)
        self.stats = RunningNorm(1)

    def __call__(self, batch: TensorDictBase) -> None:
        reward = batch.get(("next", *REWARD))  # (B, T, n, 1), the team's: all agents alike
        team = reward[..., 0, 0].to(torch.float64)
        done = batch.get(("next", "done"))[..., 0]
        seen = torch.empty_like(team)
        for t in range(team.shape[1]):
            self.returns = self.returns * self.gamma + team[:, t]
            seen[:, t] = self.returns
            self.returns = torch.where(done[:, t], 0.0, self.returns)
        self.stats.update(seen.reshape(-1, 1))
        scale = float(torch.rsqrt(self.stats.var + 1e-8))
        batch.set(("next", *REWARD), reward * scale)


def standardise_advantage(batch: TensorDictBase, key: Any) -> None:
    """The advantages at ``key`` to zero mean and unit variance over the whole batch
    (every env, step and agent), once before the epochs."""
    adv = batch.get(key)
    batch.set(key, (adv - adv.mean()) / adv.std().clamp_min(1e-8))


def collector_options() -> dict[str, Any]:
    """Keyword arguments for this torchrl's ``Collector``: torchrl 0.15 warns that a
    policy without ``InitTracker`` may get one from 0.16 on; this policy keeps no state
    across steps and needs none, so the script opts out where the option exists."""
    if "auto_register_policy_transforms" in inspect.signature(Collector.__init__).parameters:
        return {"auto_register_policy_transforms": False}
    return {}


def batch_metrics(batch: TensorDictBase) -> dict[str, float]:
    """The env's own numbers over a collected batch: mean reward per agent-step, mean team
    errors (m), crashes and episodes ended."""
    nxt = batch.get("next")
    return {
        "reward": float(nxt.get(REWARD).mean()),
        "formation_error": float(nxt.get((*INFO, "formation_error")).mean()),
        "centroid_error": float(nxt.get((*INFO, "centroid_error")).mean()),
        "crashes": int(nxt.get("terminated").sum()),
        "episodes": int(nxt.get("done").sum()),
    }


def ppo_update(
    loss: ClipPPOLoss,
    optim: torch.optim.Optimizer,
    batch: TensorDictBase,
    args: argparse.Namespace,
    generator: torch.Generator,
) -> dict[str, float]:
    """``args.epochs`` passes of clipped PPO over the batch's env steps in shuffled
    minibatches; the mean of each loss term over the last epoch."""
    keys = loss.tensor_keys
    # Only what the loss reads: gathering every entry of the batch for each minibatch
    # would be a large part of the update's time.
    flat = batch.select(OBS, ACTION, LOG_PROB, keys.advantage, keys.value_target).reshape(-1)
    params = [p for group in optim.param_groups for p in group["params"]]
    sums: dict[str, float] = {}
    for epoch in range(args.epochs):
        order = torch.randperm(flat.shape[0], generator=generator)
        for idx in torch.tensor_split(order, args.minibatches):
            out = loss(flat[idx])
            terms = {k: v for k, v in out.items() if k.startswith("loss_")}
            optim.zero_grad()
            sum(terms.values()).backward()
            torch.nn.utils.clip_grad_norm_(params, args.max_grad_norm)
            optim.step()
            if epoch == args.epochs - 1:
                for k, v in terms.items():
                    sums[k] = sums.get(k, 0.0) + float(v.detach()) / args.minibatches
    return sums


def log_line(it: int, args: argparse.Namespace, frames: int, m: dict, rate: float) -> str:
    """One iteration's log line."""
    return (
        f"iter {it}/{args.iterations}  frames {frames:,}  reward {m['reward']:.4g}  "
        f"formation_error {m['formation_error']:.4g} m  centroid_error {m['centroid_error']:.4g} m"
        f"  crashes {m['crashes']}  episodes {m['episodes']}  "
        f"loss_actor {m['loss_objective']:.3g}  loss_critic {m['loss_critic']:.3g}  "
        f"frames/s {rate:,.0f}"
    )


def make_loss(
    actor: ProbabilisticActor, critic: TensorDictModule, args: argparse.Namespace
) -> ClipPPOLoss:
    """TorchRL's clipped PPO loss on the group's keys, with GAE as its value estimator."""
    loss = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=args.clip_epsilon,
        entropy_bonus=args.entropy_coef > 0,
        entropy_coeff=args.entropy_coef,
        critic_coeff=1.0,
        normalize_advantage=False,  # done once per batch in standardise_advantage
    )
    loss.set_keys(
        reward=REWARD,
        action=ACTION,
        sample_log_prob=LOG_PROB,
        value=VALUE,
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
    return loss


def run_iterations(
    env: Any,
    actor: ProbabilisticActor,
    critic: TensorDictModule,
    args: argparse.Namespace,
    n_agents: int,
) -> tuple[list[dict[str, Any]], float]:
    """Collect and update ``args.iterations`` times, printing a log line each; the
    per-iteration records and the loop's wall time (s)."""
    loss = make_loss(actor, critic, args)
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr)
    generator = torch.Generator().manual_seed(args.seed)
    norms = running_norms(actor, critic)
    rewards = ReturnScale(args.num_envs, args.gamma)
    env_steps = args.frames_per_batch // n_agents  # the collector counts env steps
    warm_up(env, args.seed)
    t0 = time.perf_counter()
    collector = Collector(
        env,
        actor,
        frames_per_batch=env_steps,
        total_frames=args.iterations * env_steps,
        device="cpu",
        **collector_options(),
    )
    history: list[dict[str, Any]] = []
    frames, t_iter = 0, t0
    for it, batch in enumerate(collector, start=1):
        metrics = batch_metrics(batch)
        for norm in norms:
            norm.update(batch.get(OBS))
        rewards(batch)
        with torch.no_grad():
            loss.value_estimator(
                batch,
                params=loss.critic_network_params,
                target_params=loss.target_critic_network_params,
            )
        standardise_advantage(batch, loss.tensor_keys.advantage)
        torch.set_num_threads(args.threads)  # the env's threaded kernels reset it (see --threads)
        metrics.update(ppo_update(loss, optim, batch, args, generator))
        collector.update_policy_weights_()
        frames += batch.numel() * n_agents
        now = time.perf_counter()
        rate = batch.numel() * n_agents / (now - t_iter)
        t_iter = now
        history.append({"iteration": it, "frames": frames, **metrics, "frames_per_s": rate})
        print(log_line(it, args, frames, metrics, rate), flush=True)
    wall = time.perf_counter() - t0
    collector.shutdown()
    return history, wall


def versions() -> dict[str, str]:
    """The versions a run used."""
    return {
        "quadformation": qf.__version__,
        "torch": torch.__version__,
        "torchrl": torchrl.__version__,
        "tensordict": tensordict.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def train(args: argparse.Namespace) -> dict[str, Any]:
    """Build the env and the networks, train, save in ``args.out``; return the run's record."""
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    probe = qf.make_torchrl_env(args.scenario, num_envs=1)
    n_agents = probe.n_agents
    args = resolve(args, n_agents)
    kwargs = env_kwargs(args, probe.core.scenario, probe.core.error_caps)
    env = qf.make_torchrl_env(args.scenario, num_envs=args.num_envs, **kwargs)
    env.set_seed(args.seed)
    obs_dim = env.full_observation_spec[OBS].shape[-1]
    action_dim = env.full_action_spec[ACTION].shape[-1]
    actor_kwargs = {
        "obs_dim": obs_dim,
        "action_dim": action_dim,
        "n_agents": n_agents,
        "hidden": args.hidden,
        "init_std": args.init_std,
    }
    actor = build_actor(**actor_kwargs)
    critic = build_critic(obs_dim, n_agents, args.hidden)
    history, wall = run_iterations(env, actor, critic, args, n_agents)
    frames = history[-1]["frames"]
    record = {
        "command": " ".join(["python baselines/torchrl_mappo.py", *args.argv]),
        "config": vars(args),
        "env": {
            "scenario": args.scenario,
            "num_envs": args.num_envs,
            "action_mode": "acceleration",
            "crash_penalty": kwargs["crash_penalty"],
            "max_cycles": kwargs["max_cycles"].tolist(),
        },
        "actor": actor_kwargs,
        "versions": versions(),
        "final_metrics": {
            **history[-1],
            "total_frames": frames,
            "wall_seconds": wall,
            "frames_per_s": frames / wall,
        },
        "history": history,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.save(saved_state(actor), out / ACTOR_FILE)
    (out / RECORD_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return record


def main(argv: list[str] | None = None) -> int:
    record = train(parse(argv))
    print(f"frames/s: {record['final_metrics']['frames_per_s']:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
