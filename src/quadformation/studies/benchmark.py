"""The policy benchmark: learned and analytic policies on the same, seeded tasks.

``run_benchmark(["expert", "hover"], "stress", episodes=8, seed=0, out="bench")``
runs every (scenario, policy) pair for ``episodes`` episodes *batched* on one
:class:`~quadformation.task.core.FormationCore` (``num_envs = episodes``; env k
is reset with seed ``seed + k``, so every policy meets the same initial
conditions, parameters and disturbances) and aggregates per-episode metrics
into a mean and a 95 % confidence interval over the episodes.

Every policy runs on the env's default arguments (``action_mode="acceleration"``,
``inner_loop="finite_time"``, relative observations, team reward with unit
formation and centroid weights, ``crash_penalty=10``), the same for every row.

Policies
--------
``resolve_policy(spec, core)`` accepts

* a name of :data:`quadformation.policies.POLICIES` (``expert``, its variants
  ``expert-fast-attitude``, ``expert-no-observer`` and ``expert-observer-layer``,
  ``linear-consensus``, ``hover``);
* a name of ``policies.sb3.LEARNED_POLICIES`` (``"residual-ppo"`` and ``"ippo"``
  with their ``-seed1``/``-seed2``, and ``"ppo"``): the shipped SB3 weights (see
  :func:`weights_path`);
* a path to an SB3 PPO model file (``.zip``). A JSON file with the same stem
  beside it (``model.zip`` → ``model.json``) describes the model::

      {"kind": "residual", "scale": 0.2, "scenario": "paper", ...}

  ``kind`` is ``"residual"`` (action = clip(expert + scale·π(o), −1, 1), the
  expert being :class:`~quadformation.policies.ExpertPolicy` exactly as in
  :mod:`quadformation.envs.residual`) or ``"policy"`` (action = π(o)); ``scale``
  (> 0) is required for ``"residual"``. Optional keys: ``scenario`` (trained
  on), ``action_mode`` and ``absolute_observations`` (checked against the
  benchmark env: a mismatch raises), ``observation_normalization``
  (``{"mean": [...], "var": [...], "epsilon": e, "clip": c}``: the model sees
  ``clip((o − mean)/√(var + e), −c, c)``, the rule of SB3's ``VecNormalize``,
  frozen at the end of training; the expert of a residual model sees the raw
  ``o``), ``hold`` (an int ≥ 1, default 1: π is evaluated every ``hold``
  control periods from the episode's start and held in between), and
  free-form provenance (``command``, ``seed``, ``timesteps``…). Without the
  JSON file the model is a plain policy;
* an object with ``.reset(rows=None)`` and ``.act(obs_rows)``, used as is;
* any callable ``obs_rows (R, obs_dim) float32 -> actions (R, A)`` in [-1, 1]
  (rows env-major: env b, agent i is row ``b·n + i``); it is stateless.

SB3 predictions are deterministic (``predict(..., deterministic=True)``, CPU).
stable-baselines3 and torch are imported only when a model is loaded.

Per-episode metrics (:data:`METRICS`; samples once per control period,
including t = 0, up to and including the step at which the env ended)
---------------------------------------------------------------------------
=========================== ====== ==============================================
key                         unit   definition
=========================== ====== ==============================================
return                      —      Σ over steps of the mean-over-agents reward
convergence_time            s      T*: first time after which max(E_f, E_c) stays
                                   below 0.05 m to the end (None if never, or if
                                   the episode crashed); aggregated over the
                                   episodes that converged
converged_fraction          —      fraction of episodes with a T*
formation_error_rms         m      RMS of E_f over the episode
centroid_error_rms          m      RMS of E_c over the episode
formation_error_rms_final   m      RMS of E_f over the last 10 s
centroid_error_rms_final    m      RMS of E_c over the last 10 s
control_effort              —      mean over steps and agents of ‖a_i‖² (the
                                   normalised action, A components)
peak_thrust                 N      max over steps and agents of the largest
                                   thrust applied within a control period
min_separation              m      min over samples of the distance between two
                                   agents: every pair when n ≤ 20, the graph's
                                   edges (``topology.edges()``) when n > 20
                                   (O(E) instead of O(n²) per step; None for n=1)
crashed                     0/1    the env terminated (tilt, bounds, ground,
                                   collision, non-finite state)
diverged                    0/1    crashed, or the RMS of max(E_f, E_c) over the
                                   last 10 s ≥ ``metrics.DIVERGENCE_ERROR``
=========================== ====== ==============================================

Errors are RMS over the finite samples (a ``non_finite`` crash's last sample
is left out; ``crashed`` records it). Episodes are not auto-reset: an env that
ends is reset in place and ignored for the rest of the batch.

Aggregation (:mod:`quadformation.studies.benchstats`): per metric, over the episodes
with a value, ``mean`` and ``ci95 = mean ± t(0.975, m−1)·s/√m`` (Student t;
scipy's quantile if installed, else a table for df 1…30 and 1.96 beyond). With
one value the interval is ``[mean, mean]``; with none, mean and interval are None.

Outputs (``out`` directory, :mod:`quadformation.studies.benchmark_report`)
-------------------------------------------------------------------
``results.json`` (list of rows), ``results.csv``, ``results.md`` (headline
table), ``plots/final_formation_error.png``, ``plots/return.png`` (bars per
scenario with intervals) and ``plots/errors_<scenario>.png`` (E_f and E_c
against time, mean over episodes, per policy). Deterministic: the same
arguments give byte-identical ``results.json``. matplotlib (Agg, object API),
tqdm, scipy, stable-baselines3 and torch are optional and imported lazily.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..codes import CRASH_REASONS
from ..envs.core import build_core as make_core
from ..policies.analytic import POLICIES
from ..policies.base import BatchPolicy, CallablePolicy  # noqa: F401  (re-exported)
from ..policies.registry import _check_policy_spec, _policy_label, resolve_policy
from ..policies.sb3 import (  # noqa: F401  (re-exported: the benchmark's names before 0.2)
    LEARNED_POLICIES,
    MODEL_KINDS,
    TRAINING_COMMAND,
    ObservationNormalizer,
    SB3Policy,
    read_model_metadata,
    weights_path,
)
from ..scenario import Scenario, list_scenarios, load_scenario
from ..sim import world
from ..task import metrics
from ..task.core import FormationCore
from . import backends
from . import progress as progress_bars
from .benchmark_report import (  # noqa: F401  (re-exported)
    HEADLINE,
    markdown_table,
    write_plots,
    write_results,
)
from .benchstats import METRICS, curve_mean, summarize, t_quantile_975  # noqa: F401  (re-exported)

log = logging.getLogger(__name__)

# -- constants -------------------------------------------------------------------------------
CONVERGENCE_THRESHOLD = metrics.CONVERGENCE_THRESHOLD  # m, T*, as Rollout.metrics'
FINAL_WINDOW = metrics.FINAL_WINDOW  # s, the "last 10 s" window
PAIRWISE_MAX_AGENTS = 20  # above: minimum separation over graph edges only


#: Scenario suites; "all" is filled from ``list_scenarios()`` when resolved.
SUITES: dict[str, list[str]] = {
    "paper": ["paper"],
    # saturation, sensor noise, strong gusts, mass error, a larger team
    "stress": ["saturation", "sensor_noise", "paper_gusts", "mass_error", "hexagon_ring"],
    # [comms] and [[failures]]: lost packets, delays, switching graphs, failed drones
    # (docs/faults.md)
    "faults": [
        "faults_loss",
        "faults_heavy_loss",
        "faults_delay",
        "faults_jitter",
        "faults_switching",
        "faults_schedule",
        "faults_motor_out",
        "faults_drop_out",
        "faults_lost_leader",
    ],
    # Held out from training (written before any learned policy was trained on the
    # suites it holds out from; its hash goes into the weights' JSON): new team sizes,
    # graphs, wind and starts. Never used to choose anything.
    "heldout": ["heldout_ring6_wind", "heldout_chain10", "heldout_star5_gusts"],
    # For choosing hyper-parameters and scales; never reported as a result.
    "validation": ["validation_ring4_wind", "validation_paper_far"],
    "all": list_scenarios(),
}


# -- scenarios -------------------------------------------------------------------------------
def resolve_scenarios(scenarios: str | Sequence[str | Path | Scenario]) -> list[str | Scenario]:
    """Suite names, comma-separated lists and sequences to a list of scenarios.

    Names must be in ``list_scenarios()`` (or be a path to a ``.toml`` file);
    an unknown name raises ValueError naming it, the scenarios and the suites.
    """
    if isinstance(scenarios, str | Path | Scenario):
        scenarios = [scenarios]
    available = list_scenarios()
    out: list[str | Scenario] = []
    for item in scenarios:
        if isinstance(item, Scenario):
            out.append(item)
            continue
        if isinstance(item, Path):
            parts = [str(item)]
        elif isinstance(item, str):
            parts = [p.strip() for p in item.split(",") if p.strip()]
        else:
            raise TypeError(f"scenario={item!r}: expected a name, a path or a Scenario")
        for name in parts:
            if name in SUITES:
                members = available if name == "all" else SUITES[name]
                out.extend(m for m in members if m not in out)
                continue
            if name in available or (name.endswith(".toml") and Path(name).is_file()):
                if name not in out:
                    out.append(name)
                continue
            raise ValueError(
                f"scenario={name!r} is not one of the scenarios {available} nor a suite "
                f"{sorted(SUITES)} (or a path to a .toml file)"
            )
    if not out:
        raise ValueError("no scenarios given")
    return out


def suite_hash(name: str) -> str:
    """SHA-256 of a suite's scenarios, as validated (``Scenario.spec``, in suite order).

    A learned policy's JSON records the hash of the held-out suite it was kept
    away from, so a later edit to that suite shows (``docs/benchmark.md``).
    """
    if name not in SUITES or name == "all":
        raise ValueError(
            f"suite={name!r}: expected one of {sorted(k for k in SUITES if k != 'all')}"
        )
    digest = hashlib.sha256()
    for member in SUITES[name]:
        spec = load_scenario(member).spec
        digest.update(json.dumps(spec, sort_keys=True, default=repr).encode())
    return digest.hexdigest()


def _scenario_label(sc: str | Scenario) -> str:
    if isinstance(sc, Scenario):
        return sc.name
    return Path(sc).stem if sc.endswith(".toml") else sc


# -- episodes --------------------------------------------------------------------------------
def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass
class EpisodeBatch:
    """Logs of one batch of episodes: errors over time (T+1, B), NaN after each end."""

    t: np.ndarray
    formation_error: np.ndarray
    centroid_error: np.ndarray
    episodes: list[dict[str, Any]]


def run_episodes(
    policy: BatchPolicy, core: FormationCore, seed: int, *, window: float = FINAL_WINDOW
) -> EpisodeBatch:
    """Run one episode in each of the core's envs (env k seeded ``seed + k``).

    Steps the whole batch until every env has terminated or been truncated once;
    an env that ends is reset in place (so its state stays finite) and ignored.
    """
    sc = core.scenario
    B, n, A = core.batch, core.n_agents, core.actions.dim
    T = core.max_cycles
    dt = sc.time.control_period
    if n < 2:
        pairs = np.zeros((0, 2), dtype=np.int64)
    elif n <= PAIRWISE_MAX_AGENTS:
        pairs = metrics.all_pairs(n)
    else:
        pairs = sc.topology.edges()
    ef = np.full((T + 1, B), np.nan)
    ec = np.full((T + 1, B), np.nan)
    obs = core.reset(seed=seed)
    policy.reset()
    s = core.state
    assert s is not None
    ef[0], ec[0] = world.team_errors(s, sc)
    alive = np.ones(B, dtype=bool)
    steps = np.zeros(B, dtype=np.int64)
    ret = np.zeros(B)
    effort = np.zeros(B)
    peak = np.full(B, -np.inf)
    min_sep = np.full(B, np.inf)
    if pairs.size:
        min_sep = np.fmin(min_sep, metrics.min_pair_distance(s.x[..., 0:3], pairs))
    reason = np.zeros(B, dtype=np.int64)
    for k in range(T):
        a = np.asarray(policy.act(obs.reshape(B * n, -1)), dtype=np.float32)
        if a.shape != (B * n, A):
            raise ValueError(f"policy returned actions of shape {a.shape}; expected {(B * n, A)}")
        a = a.reshape(B, n, A)
        obs, rew, term, trunc, info = core.step(a)
        m = alive
        ret[m] += rew.mean(axis=1)[m]
        effort[m] += np.einsum("bia,bia->bi", a, a, dtype=np.float64).mean(axis=1)[m]
        peak[m] = np.fmax(peak[m], s.peak[m, :, 0].max(axis=1))
        ef[k + 1, m] = info["formation_error_measured"][m]  # uncapped: NaN stays NaN
        ec[k + 1, m] = info["centroid_error_measured"][m]
        if pairs.size:
            min_sep[m] = np.fmin(min_sep[m], metrics.min_pair_distance(s.x[m, :, 0:3], pairs))
        steps[m] += 1
        ended = m & (term | trunc)
        reason[ended] = info["crash_code"][ended]
        alive = m & ~ended
        if not alive.any():
            break
        if ended.any():
            rows = np.flatnonzero(ended)
            core.reset_rows(rows)
            policy.reset((rows[:, None] * n + np.arange(n)).reshape(-1))
            obs[rows] = core.observe(rows)
    t = np.arange(T + 1) * dt
    episodes = [
        _episode_metrics(
            t[: steps[b] + 1],
            ef[: steps[b] + 1, b],
            ec[: steps[b] + 1, b],
            window=window,
            seed=seed + b,
            steps=int(steps[b]),
            ret=float(ret[b]),
            effort=float(effort[b] / max(1, steps[b])),
            peak=float(peak[b]),
            min_sep=float(min_sep[b]) if pairs.size else math.inf,
            reason=int(reason[b]),
        )
        for b in range(B)
    ]
    return EpisodeBatch(t, ef, ec, episodes)


def _episode_metrics(
    t: np.ndarray,
    ef: np.ndarray,
    ec: np.ndarray,
    *,
    window: float,
    seed: int,
    steps: int,
    ret: float,
    effort: float,
    peak: float,
    min_sep: float,
    reason: int,
) -> dict[str, Any]:
    err = np.maximum(ef, ec)
    ok = np.isfinite(err)
    fin = metrics.final_window(t, window) & ok
    crashed = reason > 0
    steady = metrics.rms(err, fin) if fin.any() else math.inf
    t_star = None if crashed else metrics.convergence_time(t, err, CONVERGENCE_THRESHOLD)
    return {
        "seed": seed,
        "steps": steps,
        "crash_reason": CRASH_REASONS[reason],
        "return": _finite(ret),
        "convergence_time": t_star,
        "converged_fraction": float(t_star is not None),
        "formation_error_rms": _finite(metrics.rms(ef, ok)) if ok.any() else None,
        "centroid_error_rms": _finite(metrics.rms(ec, ok)) if ok.any() else None,
        "formation_error_rms_final": _finite(metrics.rms(ef, fin)) if fin.any() else None,
        "centroid_error_rms_final": _finite(metrics.rms(ec, fin)) if fin.any() else None,
        "control_effort": _finite(effort),
        "peak_thrust": _finite(peak),
        "min_separation": _finite(min_sep),
        "crashed": float(crashed),
        "diverged": float(metrics.diverged(crashed, steady)),
    }


# -- the harness -----------------------------------------------------------------------------
def _progress(total: int, enabled: bool) -> Any:
    return progress_bars.bar(total, "benchmark", "pair", enabled)


@dataclass(frozen=True)
class PairJob:
    """One (scenario, policy) pair of a benchmark: what a backend runs."""

    scenario: Scenario
    scenario_label: str
    policy_label: str
    policy: Any  # a spec for resolve_policy
    episodes: int
    seed: int


Curves = tuple[np.ndarray, np.ndarray, np.ndarray]


def run_pair(job: PairJob, cache: dict[Path, Any] | None = None) -> tuple[dict[str, Any], Curves]:
    """The row of one pair, and its mean E_f, E_c curves (t, E_f, E_c).

    ``cache`` holds the SB3 models loaded so far, by path (a benchmark's pairs
    in one process share it).
    """
    sc = job.scenario
    core = make_core(sc, job.episodes)
    policy = resolve_policy(job.policy, core, _cache=cache)
    batch = run_episodes(policy, core, job.seed)
    row: dict[str, Any] = {
        "policy": job.policy_label,
        "scenario": job.scenario_label,
        "episodes": job.episodes,
        "seed": job.seed,
        "n_agents": sc.n_agents,
        "duration": sc.time.duration,
    }
    for key in METRICS:
        row[key] = summarize(ep[key] for ep in batch.episodes)
    row["per_episode"] = batch.episodes
    curves = (batch.t, curve_mean(batch.formation_error), curve_mean(batch.centroid_error))
    return row, curves


def incompatible_pairs(
    jobs: Sequence[PairJob], cache: dict[Path, Any] | None = None
) -> list[dict[str, str]]:
    """The pairs of ``jobs`` whose learned model cannot run on the scenario:
    ``[{"policy", "scenario", "reason"}]``, the reason the loader's message.

    Each model named by a job (a shipped name or a model file) is loaded on a
    one-env core of each scenario, as :func:`run_pair` will load it; analytic
    policies and callables run on any scenario and are not checked. Without
    stable-baselines3 nothing is checked here (the pair then fails when it runs).
    ``cache``: the models loaded so far, by path (filled in; see :func:`run_pair`).
    """
    cache = {} if cache is None else cache
    cores: dict[str, FormationCore] = {}  # one per scenario, shared by its models
    bad = []
    for job in jobs:
        spec = job.policy
        if not isinstance(spec, str | Path) or (isinstance(spec, str) and spec in POLICIES):
            continue
        if job.scenario_label not in cores:
            cores[job.scenario_label] = make_core(job.scenario, 1)
        try:
            resolve_policy(spec, cores[job.scenario_label], _cache=cache)
        except ImportError:
            continue
        except ValueError as exc:
            bad.append(
                {"policy": job.policy_label, "scenario": job.scenario_label, "reason": str(exc)}
            )
    return bad


def run_benchmark(
    policies: Sequence[Any] | Mapping[str, Any],
    scenarios: str | Sequence[str | Path | Scenario],
    *,
    episodes: int = 8,
    seed: int = 0,
    out: str | Path | None = None,
    progress: bool = True,
    overrides: Mapping[str, Any] | None = None,
    plots: bool = True,
    backend: str = "local",
    address: str | None = None,
    skip_incompatible: bool = False,
) -> list[dict[str, Any]]:
    """Benchmark ``policies`` on ``scenarios``; returns one row per (scenario, policy).

    Args:
        policies: policy specs (see :func:`resolve_policy`), or a mapping
            label -> spec. Labels are the spec strings, or a callable's ``__name__``.
        scenarios: a suite name (``SUITES``), scenario names, a comma-separated
            string of either, ``.toml`` paths or ``Scenario`` objects.
        episodes: episodes per pair, run batched (``num_envs = episodes``).
        seed: episode k of every pair is seeded ``seed + k``.
        out: directory for results.json/.csv/.md and plots/ (None: write nothing).
        progress: a tqdm bar over the pairs (none if tqdm is missing).
        overrides: scenario sections merged into every scenario, e.g.
            ``{"time": {"duration": 5.0}}``.
        plots: draw the plots into ``out/plots`` (needs matplotlib).
        backend: where the pairs run (:data:`quadformation.studies.backends.BACKENDS`):
            ``"local"``, one after another in this process, or ``"ray"``, one
            Ray task per pair. Each pair is seeded the same way on either, so
            the rows are the same.
        address: the Ray cluster to join (``ray.init(address=...)``; ``"auto"``
            on a node of a running cluster); None starts a local Ray, unless
            one is already initialised. Only with ``backend="ray"``.
        skip_incompatible: before any episode runs, every learned model is loaded
            on every scenario (:func:`incompatible_pairs`); a model that cannot
            read a scenario's observations (another in-degree, action mode or
            observation part) fails the whole run with every such pair and its
            reason, unless this is True: the run then leaves those pairs out,
            logs them and writes them to ``skipped.json`` in ``out``.

    Rows: ``{"policy", "scenario", "episodes", "seed", "n_agents", "duration",
    <metric>: {"mean", "ci95": [lo, hi]} for each of METRICS, "per_episode": [...]}``.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes={episodes!r}: expected a whole number >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed={seed!r}: expected a whole number >= 0")
    if isinstance(policies, Mapping):
        labelled = [(str(k), v) for k, v in policies.items()]
    elif isinstance(policies, str | Path) or callable(policies):
        labelled = [(_policy_label(policies), policies)]
    else:
        labelled = [(_policy_label(p), p) for p in policies]
    if not labelled:
        raise ValueError("no policies given")
    labels = [lab for lab, _ in labelled]
    dup = sorted({lab for lab in labels if labels.count(lab) > 1})
    if dup:
        raise ValueError(f"policy labels {dup} repeat; pass a mapping label -> policy")
    for _, spec in labelled:
        _check_policy_spec(spec)
    backends.check(backend, address)
    scs = resolve_scenarios(scenarios)
    over = dict(overrides or {})

    jobs = []
    for sc_spec in scs:
        sc = load_scenario(sc_spec, **over) if over else load_scenario(sc_spec)
        jobs.extend(
            PairJob(sc, _scenario_label(sc_spec), label, spec, episodes, seed)
            for label, spec in labelled
        )

    models: dict[Path, Any] = {}  # loaded once, by the check and the local pairs
    skipped = incompatible_pairs(jobs, models)
    if skipped and not skip_incompatible:
        raise ValueError(
            f"{len(skipped)} (policy, scenario) pair{'s' * (len(skipped) > 1)} cannot run "
            "(skip_incompatible=True, or --skip-incompatible, leaves them out): "
            + "; ".join(f"{s['policy']} on {s['scenario']}: {s['reason']}" for s in skipped)
        )
    if skipped:
        for s in skipped:
            log.warning("benchmark: skipped %s on %s: %s", s["policy"], s["scenario"], s["reason"])
        left_out = {(s["policy"], s["scenario"]) for s in skipped}
        jobs = [j for j in jobs if (j.policy_label, j.scenario_label) not in left_out]

    bar = _progress(len(jobs), progress)

    def done(job: PairJob) -> None:
        if bar is not None:
            bar.set_postfix_str(f"{job.policy_label} @ {job.scenario_label}")
            bar.update(1)
        else:
            log.info("benchmark: %s on %s done", job.policy_label, job.scenario_label)

    try:
        with progress_bars.showing_compiles(bar):
            # Local pairs share one process, so they share the loaded models too.
            fn = functools.partial(run_pair, cache=models) if backend == "local" else run_pair
            results = backends.run(fn, jobs, backend=backend, address=address, done=done)
    finally:
        if bar is not None:
            bar.close()
    rows = [row for row, _ in results]
    curves = {
        (j.scenario_label, j.policy_label): c for j, (_, c) in zip(jobs, results, strict=True)
    }
    if out is not None:
        write_results(rows, out)
        listed = Path(out) / "skipped.json"
        if skipped:
            listed.write_text(json.dumps(skipped, indent=2) + "\n", encoding="utf-8")
        else:  # not one left by an earlier run into the same folder
            listed.unlink(missing_ok=True)
        if plots:
            write_plots(rows, curves, Path(out) / "plots")
    return rows
