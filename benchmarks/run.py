"""Speed benchmarks of quadformation against MPE2 and VMAS, in one run, on one machine.

    python benchmarks/run.py [--quick] [--out results/bench.json] [--plot PATH] [--peers all]
                             [--target host|avx2]

Prints a markdown table and writes JSON (machine, versions, date, every number).
Every ratio in the table is against the peer measured in the same run, in the
same process, its windows interleaved with ours. A peer that is not installed
(the ``bench`` extra: ``mpe2``, ``vmas``) or is left out with ``--peers`` is
skipped: its rows say so and the goals that need it are marked "n/a".
Scenario: ``paper`` (n = 3), default action mode (acceleration through the
simulated finite-time attitude loop), 1 ms physics, 10 ms control period (10
substeps per env step). Every timing is the best of several interleaved windows
(the fastest window is the one least disturbed by other processes), after a
warm-up that triggers every numba compilation. ``--quick`` is a smoke test of
the script (small batches, short windows); its numbers are not the goals'.

Sections (numbers as in issue 5):
 1. one ParallelEnv, n = 3, PettingZoo dict API vs MPE2 ``simple_spread_v3`` (N = 3,
    continuous actions, its ``parallel_env``): env-steps/s.
 2. B = 4096 × n = 3: agent-steps/s of ``FormationCore.step``, the SB3 VecEnv, the
    Gymnasium VectorEnv (``gymnasium.make_vec``) and, where torchrl is installed, the
    native TorchRL env (``make_torchrl_env``, row 2e) vs VMAS ``drone`` (debug scenario, 10
    substeps) on the CPU, timed with 2 and with 1 torch threads; the ratio uses VMAS's
    faster setting.
 3. one env, n = 10, 100, 1000 on a ring: cost per agent-step (core and ParallelEnv).
 4. expert: agent-actions/s at B·n = 12,288 rows, latency of one call at n = 3.
 5. resident memory added by B = 4096 × n = 3 (core + SB3 VecEnv), fresh subprocess.
 6. raw ``world.step`` kernel: agent-substeps/s at batch 1 and 10,000; beside it the
    target's float64 peak (a loop of independent packed FMAs on every thread), and
    the kernel's cost per agent-substep in units of that peak.
 7. cold start: the first ParallelEnv step on ``paper`` (reset and step) in a fresh
    process with an empty numba cache, seconds: the fastest of three such processes,
    each with the time of a fixed pure-Python loop beside it (the machine's speed).

``--target avx2`` (or ``QF_BENCH_TARGET=avx2``) measures an AVX2 machine on any
x86-64 host: the script runs itself again with numba compiling for Haswell (AVX2 +
FMA, ``quadformation._compile.AVX2_TARGET``) and torch's kernels, VMAS's, limited to
AVX2 (``ATEN_CPU_CAPABILITY=avx2``; numpy's AVX-512 loops off too), so both
contenders are built for the same CPU.
``host`` (default) compiles for the machine's own CPU. The JSON records the target.
"""

from __future__ import annotations

import argparse
import copy
import datetime as dt
import importlib
import json
import os
import platform
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import gymnasium
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
try:
    import quadformation as qf
except ImportError:  # a source checkout without `pip install -e .`
    sys.path.insert(0, str(ROOT / "src"))
    import quadformation as qf

from numba import njit, prange  # noqa: E402

from quadformation import formation_v0  # noqa: E402
from quadformation._compile import prefer_wide_vectors  # noqa: E402
from quadformation.sim import world  # noqa: E402


# --------------------------------------------------------------------------- timing
def _window(fn: Callable[[], object], calls: int) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls


def calls_for(fn: Callable[[], object], window: float) -> int:
    """Calls per timing window so that one window lasts about ``window`` seconds."""
    t = _window(fn, 1)
    if t < window / 50:
        t = _window(fn, max(1, int(window / 50 / max(t, 1e-9))))
    return max(1, int(window / max(t, 1e-9)))


def compare(
    fns: dict[str, Callable[[], object]],
    repeats: int,
    window: float,
    windows: dict[str, list[float]] | None = None,
) -> dict[str, float]:
    """Best seconds per call of each function, windows interleaved A, B, A, B, …;
    ``windows``, if given, gets every window's seconds per call, in order."""
    calls = {k: calls_for(f, window) for k, f in fns.items()}
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for k, f in fns.items():
            t = _window(f, calls[k])
            best[k] = min(best[k], t)
            if windows is not None:
                windows.setdefault(k, []).append(t)
    return best


# --------------------------------------------------------------------------- machine
def machine() -> dict[str, object]:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for mod in (
        "numpy",
        "numba",
        "pettingzoo",
        "gymnasium",
        "mpe2",
        "vmas",
        "torch",
        "stable_baselines3",
        "quadformation",
    ):
        try:
            m = __import__(mod)
            versions[mod] = getattr(m, "__version__", "?")
        except ImportError:
            versions[mod] = None
    import numba

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "numba_threads": numba.get_num_threads(),
        "platform": platform.platform(),
        "versions": versions,
        "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "load_average_at_start": os.getloadavg() if hasattr(os, "getloadavg") else None,
        "target": target_info(),
    }


def target_info() -> dict[str, object]:
    """What the kernels are compiled for (numba) and what torch's kernels use."""
    from quadformation import _compile

    cpu, _ = _compile.target_cpu()
    info: dict[str, object] = {
        "numba_cpu": cpu,
        "vector_bits": _compile.TARGET_VECTOR_BITS,
        "name": os.environ.get("QF_BENCH_TARGET", "host"),
    }
    try:
        import torch

        info["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
    except (ImportError, AttributeError):
        info["torch_cpu_capability"] = None
    return info


# The environment of an AVX2 run (--target avx2): numba's, torch's and, on an AVX-512
# host, numpy's (its own loops dispatch on the CPU at run time too).
AVX2_ENV = {"ATEN_CPU_CAPABILITY": "avx2", "QF_BENCH_TARGET": "avx2"}
NUMPY_AVX512 = "X86_V4 AVX512_ICL AVX512_SPR"  # numpy 2: its AVX-512 dispatch targets


def _numpy_has_avx512() -> bool:
    from numpy._core._multiarray_umath import __cpu_features__

    return bool(__cpu_features__.get("AVX512F"))


def _as_target(target: str, argv: list[str]) -> None:
    """Run this script again under ``target``'s environment, unless it already is."""
    from quadformation._compile import AVX2_TARGET

    if target == "host":
        return
    wanted = {**AVX2_TARGET, **AVX2_ENV}
    if _numpy_has_avx512():
        wanted["NPY_DISABLE_CPU_FEATURES"] = NUMPY_AVX512
    if all(os.environ.get(k) == v for k, v in wanted.items()):
        return
    env = {**os.environ, **wanted}
    os.execve(sys.executable, [sys.executable, str(Path(__file__).resolve()), *argv], env)


# --------------------------------------------------------------------------- peers
# The module each peer needs: mpe2 1.2 dropped simple_spread_v3, so the check
# imports that module, not just the package.
PEERS = {
    "mpe": ("mpe2.simple_spread_v3", "MPE2 simple_spread_v3"),
    "vmas": ("vmas", "VMAS drone"),
}


def select_peers(spec: str) -> dict[str, str | None]:
    """Peer key -> None if it will be measured, else the reason it is skipped.

    ``spec``: ``all``, ``none`` or a comma list of ``mpe``, ``vmas``."""
    spec = spec.strip().lower()
    wanted = (
        set(PEERS)
        if spec == "all"
        else set()
        if spec == "none"
        else {p.strip() for p in spec.split(",") if p.strip()}
    )
    unknown = wanted - set(PEERS)
    if unknown:
        raise SystemExit(f"--peers: unknown peer(s) {sorted(unknown)}; choose from {sorted(PEERS)}")
    out: dict[str, str | None] = {}
    for key, (module, _) in PEERS.items():
        if key not in wanted:
            out[key] = "left out (--peers)"
            continue
        try:
            importlib.import_module(module)
        except ImportError as exc:
            out[key] = f"not installed ({type(exc).__name__}: {exc}); pip install -e '.[bench]'"
        else:
            out[key] = None
    return out


# --------------------------------------------------------------------------- helpers
def ring_scenario(n: int) -> qf.Scenario:
    """Paper vehicle, disturbances and helix; n agents on a ring, n-gon of radius n/6."""
    spec = copy.deepcopy(dict(qf.load_scenario("paper").spec))
    spec.update(
        name=f"ring_{n}",
        n_agents=n,
        topology={"kind": "ring"},
        formation={"kind": "polygon", "radius": n / 6},
        initial={"region": [[-5.0, -5.0, 0.0], [5.0, 5.0, 0.0]]},  # replaces `positions`
    )
    return qf.Scenario.from_dict(spec)


def pz_stepper(env, actions: dict) -> Callable[[], None]:
    """One env step through the dict API; resets (counted) when the episode ends."""

    def step() -> None:
        env.step(actions)
        if not env.agents:
            env.reset()

    return step


def make_mpe():
    from mpe2 import simple_spread_v3

    # max_cycles raised so MPE's default 25-step episodes do not turn this into a reset benchmark.
    env = simple_spread_v3.parallel_env(N=3, continuous_actions=True, max_cycles=10**6)
    env.reset(seed=0)
    acts = {}
    for k, a in enumerate(env.agents):
        sp = env.action_space(a)
        sp.seed(k)
        acts[a] = sp.sample()
    return env, acts


def make_vmas(num_envs: int, n_agents: int):
    import torch
    import vmas

    torch.set_num_threads(2)
    name = "drone" if "drone" in vmas.debug_scenarios + vmas.scenarios else "navigation"
    env = vmas.make_env(
        name,
        num_envs=num_envs,
        device="cpu",
        continuous_actions=True,
        seed=0,
        n_agents=n_agents,
    )
    env.reset()
    gen = torch.Generator().manual_seed(0)
    acts = []
    for agent in env.agents:
        size = env.get_agent_action_size(agent)
        hi = torch.as_tensor(agent.u_range, dtype=torch.float32).expand(size)
        acts.append((torch.rand(num_envs, size, generator=gen) * 2 - 1) * hi)
    return name, env, acts


def statm_rss() -> int:
    """Resident set size of this process, bytes (/proc/self/statm)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE")


# --------------------------------------------------------------------------- sections
def bench_pz(cfg: dict, with_mpe: bool) -> dict:
    env = formation_v0.parallel_env(scenario="paper")
    env.reset(seed=0)
    zeros = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}
    fns = {"qf": pz_stepper(env, zeros)}
    if with_mpe:
        mpe, mpe_acts = make_mpe()
        fns["mpe"] = pz_stepper(mpe, mpe_acts)
    for _ in range(20):
        for f in fns.values():
            f()
    t = compare(fns, cfg["repeats"], cfg["window"])
    out = {"qf_env_steps_per_s": 1 / t["qf"], "qf_step_us": t["qf"] * 1e6}
    if with_mpe:
        out.update(
            mpe_env_steps_per_s=1 / t["mpe"],
            mpe_step_us=t["mpe"] * 1e6,
            ratio=t["mpe"] / t["qf"],
        )
    return out


def bench_batched(cfg: dict, with_vmas: bool) -> dict:
    B, n = cfg["batch"], 3
    core = qf.make_vec_core("paper", num_envs=B)
    core.reset(seed=0)
    a = np.zeros((B, n, 3), np.float32)
    vec = qf.make_sb3_vec_env("paper", num_envs=B)
    vec.seed(0)
    vec.reset()
    va = np.zeros((B * n, 3), np.float32)
    gym_vec = gymnasium.make_vec(qf.FORMATION_V0, num_envs=B, scenario="paper")
    gym_vec.reset(seed=0)
    ga = np.zeros((B, n * 3), np.float32)

    def sb3_step() -> None:
        vec.step_async(va)
        vec.step_wait()

    fns: dict[str, Callable[[], object]] = {
        "core": lambda: core.step(a),
        "gym": lambda: gym_vec.step(ga),
        "sb3": sb3_step,
    }
    torchrl_env = make_torchrl(B, n)
    if torchrl_env is not None:
        tenv, td = torchrl_env
        fns["torchrl"] = lambda: tenv.step(td)
    if with_vmas:
        import torch

        name, venv, vacts = make_vmas(B, n)

        def vmas_step(threads: int) -> Callable[[], None]:
            def step() -> None:
                torch.set_num_threads(threads)
                venv.step(vacts)

            return step

        # VMAS is timed with 2 torch threads (the brief) and with 1; on a loaded 2-core
        # machine torch's thread barriers can cost it far more than the second core
        # gives, so the peer is credited with its faster setting.
        fns["vmas_2threads"] = vmas_step(2)
        fns["vmas_1thread"] = vmas_step(1)
    for f in fns.values():
        f()
        f()
    windows: dict[str, list[float]] = {}
    t = compare(fns, cfg["repeats"], cfg["window_big"], windows)
    rows = B * n
    out = {
        "batch": B,
        "n_agents": n,
        "parallel_kernel_threaded": _threaded(),
        # every window's ms per step, in the order they ran (the rows take the best)
        "windows_ms": {k: [round(v * 1e3, 4) for v in ts] for k, ts in windows.items()},
        "core_agent_steps_per_s": rows / t["core"],
        "gym_agent_steps_per_s": rows / t["gym"],
        "sb3_agent_steps_per_s": rows / t["sb3"],
        "core_step_ms": t["core"] * 1e3,
        "gym_step_ms": t["gym"] * 1e3,
        "sb3_step_ms": t["sb3"] * 1e3,
    }
    if "torchrl" in t:
        out["torchrl_agent_steps_per_s"] = rows / t["torchrl"]
        out["torchrl_step_ms"] = t["torchrl"] * 1e3
    if with_vmas:
        torch.set_num_threads(2)
        t["vmas"] = min(t["vmas_2threads"], t["vmas_1thread"])
        out.update(
            vmas_scenario=name,
            vmas_substeps=int(venv.world._substeps),
            vmas_agent_steps_per_s=rows / t["vmas"],
            vmas_2threads_agent_steps_per_s=rows / t["vmas_2threads"],
            vmas_1thread_agent_steps_per_s=rows / t["vmas_1thread"],
            vmas_step_ms=t["vmas"] * 1e3,
            ratio_core=t["vmas"] / t["core"],
            ratio_gym=t["vmas"] / t["gym"],
            ratio_sb3=t["vmas"] / t["sb3"],
        )
        if "torchrl" in t:
            out["ratio_torchrl"] = t["vmas"] / t["torchrl"]
    return out


def make_torchrl(num_envs: int, n_agents: int):
    """``quadformation.make_torchrl_env`` on paper and a zero-action tensordict, or None
    where torchrl is not installed (its row then says so)."""
    try:
        import torch
        import torchrl  # noqa: F401
    except ImportError:
        return None
    env = qf.make_torchrl_env("paper", num_envs=num_envs)
    env.set_seed(0)
    td = env.reset()
    td["agents", "action"] = torch.zeros(num_envs, n_agents, 3)
    return env, td


def _threaded() -> bool:
    """Whether numba has started its thread pool, i.e. the loaded parallel build is threaded."""
    import numba

    try:
        numba.threading_layer()
    except ValueError:
        return False
    return True


def bench_scaling(cfg: dict) -> dict:
    from quadformation.envs.core import FormationCore

    out: dict[str, dict] = {"n": {}, "batch": {}}
    for n in cfg["ns"]:
        sc = ring_scenario(n)
        core = FormationCore(sc, 1)
        core.reset(seed=0)
        a = np.zeros((1, n, 3), np.float32)
        env = formation_v0.parallel_env(scenario=sc)
        env.reset(seed=0)
        acts = {ag: np.zeros(3, np.float32) for ag in env.agents}
        step = pz_stepper(env, acts)
        core.step(a)
        step()
        fns = {"core": lambda core=core, a=a: core.step(a), "pz": step}
        t = compare(fns, cfg["repeats"], cfg["window"])
        out["n"][str(n)] = {
            "core_us_per_agent_step": t["core"] * 1e6 / n,
            "pz_us_per_agent_step": t["pz"] * 1e6 / n,
            "max_in_degree": sc.topology.max_in_degree,
        }
    for B in cfg["batches"]:
        core = qf.make_vec_core("paper", num_envs=B)
        core.reset(seed=0)
        a = np.zeros((B, 3, 3), np.float32)
        core.step(a)
        t = compare({"core": lambda core=core, a=a: core.step(a)}, cfg["repeats"], cfg["window"])
        out["batch"][str(B)] = {"core_us_per_agent_step": t["core"] * 1e6 / (3 * B)}
    lo, hi = str(min(cfg["ns"])), str(max(cfg["ns"]))
    out["ratio_core"] = (
        out["n"][hi]["core_us_per_agent_step"] / out["n"][lo]["core_us_per_agent_step"]
    )
    out["ratio_pz"] = out["n"][hi]["pz_us_per_agent_step"] / out["n"][lo]["pz_us_per_agent_step"]
    return out


def bench_expert(cfg: dict) -> dict:
    B = cfg["expert_rows"] // 3
    vec = qf.make_sb3_vec_env("paper", num_envs=B)
    vec.seed(0)
    rows = vec.reset()
    pol = qf.ExpertPolicy(vec)
    pol.act(rows)
    env = formation_v0.parallel_env(scenario="paper")
    obs, _ = env.reset(seed=0)
    single = qf.ExpertPolicy(env)
    small = np.stack([obs[a] for a in env.possible_agents])
    single.act(small)
    single_d = qf.ExpertPolicy(env)
    single_d(obs)
    t = compare(
        {
            "rows": lambda: pol.act(rows),
            "one_rows": lambda: single.act(small),
            "one_dict": lambda: single_d(obs),
        },
        cfg["repeats"],
        cfg["window"],
    )
    return {
        "rows": rows.shape[0],
        "agent_actions_per_s": rows.shape[0] / t["rows"],
        "batch_call_ms": t["rows"] * 1e3,
        "n3_rows_call_us": t["one_rows"] * 1e6,
        "n3_dict_call_us": t["one_dict"] * 1e6,
    }


def memory_probe(batch: int) -> dict:
    """Run in a fresh subprocess: RSS added by a B × 3 core and SB3 VecEnv after a few steps."""
    import stable_baselines3  # noqa: F401  (import cost is not the batch's memory)

    warm = qf.make_sb3_vec_env("paper", num_envs=1)  # compile / load every kernel first
    warm.seed(0)
    warm.reset()
    for _ in range(3):
        warm.step(np.zeros((3, 3), np.float32))
    world_warm = qf.make_vec_core("paper", num_envs=world.PARALLEL_BATCH)
    world_warm.reset(seed=0)
    world_warm.step(np.zeros((world.PARALLEL_BATCH, 3, 3), np.float32))
    base = statm_rss()
    core = qf.make_vec_core("paper", num_envs=batch)
    core.reset(seed=0)
    a = np.zeros((batch, 3, 3), np.float32)
    for _ in range(5):
        core.step(a)
    after_core = statm_rss()
    vec = qf.make_sb3_vec_env("paper", num_envs=batch)
    vec.seed(0)
    vec.reset()
    va = np.zeros((batch * 3, 3), np.float32)
    for _ in range(5):
        vec.step(va)
    after_vec = statm_rss()
    return {
        "batch": batch,
        "baseline_mb": base / 2**20,
        "core_mb": (after_core - base) / 2**20,
        "core_and_sb3_mb": (after_vec - base) / 2**20,
    }


def bench_memory(cfg: dict) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    res = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--memory-probe", str(cfg["batch"])],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    return json.loads(res.stdout.strip().splitlines()[-1])


def bench_physics(cfg: dict) -> dict:
    out = {}
    for B in cfg["physics_batches"]:
        core = qf.make_vec_core("paper", num_envs=B)
        core.reset(seed=0)
        s, sc = core.state, core.scenario
        cmd = core.actions.to_physical(np.zeros((B, 3, 3), np.float32))

        def f(s=s, sc=sc, cmd=cmd, core=core) -> None:
            world.step(s, sc, cmd, mode=core.mode, gains=core._gains, limits=core._limits)

        f()
        t = compare({"w": f}, cfg["repeats"], cfg["window"])["w"]
        out[str(B)] = {"agent_substeps_per_s": B * 3 * sc.time.substeps / t, "step_us": t * 1e6}
    return out


# FMAs per element of the peak loop: a dependent chain, fully unrolled; independent
# elements (the vectorised loop's iterations) keep the FMA units busy. Of 4, 8 and
# 16, 8 read highest on this project's machine, for both targets.
CHAIN = 8


def _fma_chains(x, y, a, b, rounds):  # pragma: no cover - compiled
    """``rounds`` passes of CHAIN dependent FMAs (v = v·a + b) over every element of
    each thread's row of ``x``, into ``y``: 2·CHAIN·rounds·x.size flops."""
    prefer_wide_vectors()
    for c in prange(x.shape[0]):
        for _ in range(rounds):
            for i in range(x.shape[1]):
                v = x[c, i]
                for _k in range(CHAIN):
                    v = v * a + b
                y[c, i] = v


def bench_peak(cfg: dict) -> dict:
    """The target's float64 peak: packed FMAs on every numba thread, flop/s."""
    import numba

    kernel = njit(parallel=True, fastmath={"contract"})(_fma_chains)
    threads = numba.get_num_threads()
    x = np.random.default_rng(0).uniform(0.5, 1.0, (threads, 1024))
    y = np.empty_like(x)
    rounds = cfg["peak_rounds"]
    kernel(x, y, 0.999, 1e-3, 1)  # compile
    t = compare({"p": lambda: kernel(x, y, 0.999, 1e-3, rounds)}, cfg["repeats"], 0.2)["p"]
    return {"threads": threads, "flops_per_s": 2 * CHAIN * rounds * x.size / t}


_COLD_START = """
import time, numpy as np
t = time.perf_counter()
s = 0
for i in range(2_000_000):  # the speed probe: a fixed pure-Python loop
    s += i
probe = time.perf_counter() - t
t0 = time.perf_counter()
from quadformation import formation_v0
t1 = time.perf_counter()
env = formation_v0.parallel_env(scenario="paper")
env.reset(seed=0)
env.step({a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents})
t2 = time.perf_counter()
print(probe, t1 - t0, t2 - t1)
"""


def bench_cold_start(cfg: dict) -> dict:
    """Import, then reset and first step of a ParallelEnv on paper, in a fresh process
    with an empty numba cache (every kernel it needs compiles); ``cold_starts`` such
    processes one after another, the fastest reported as the other rows report their
    fastest window.

    Compiling is single-threaded Python, and a shared VM's speed can move by a
    factor of two from one minute to the next: each run also times a fixed
    pure-Python loop before its import (``probe_s``), a hint of the minute's speed."""
    import tempfile

    runs = []
    for _ in range(cfg.get("cold_starts", 1)):
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "NUMBA_CACHE_DIR": cache}
            env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
            res = subprocess.run(
                [sys.executable, "-c", _COLD_START],
                capture_output=True,
                text=True,
                check=True,
                env=env,
            )
        probe_s, import_s, first_step_s = (float(v) for v in res.stdout.split()[-3:])
        notice = [line for line in res.stderr.splitlines() if line.startswith("quadformation:")]
        runs.append(
            {
                "probe_s": probe_s,
                "import_s": import_s,
                "first_step_s": first_step_s,
                "notice": notice,
            }
        )
    best = min(runs, key=lambda run: run["first_step_s"])
    return {**best, "runs": runs}


# --------------------------------------------------------------------------- report
def _f(x: float) -> str:
    if x >= 1e5:
        return f"{x:,.0f}"
    if x >= 100:
        return f"{x:.0f}"
    if x >= 10:
        return f"{x:.1f}"
    return f"{x:.2f}"


def table(r: dict) -> str:
    p, b, s, e, m, ph = (r[k] for k in ("pz", "batched", "scaling", "expert", "memory", "physics"))
    skipped = r.get("peers_skipped", {})
    ns = sorted(int(k) for k in s["n"])
    bs = sorted(int(k) for k in ph)

    def ok(c: bool) -> str:
        return "yes" if c else "**no**"

    def skip_cells(key: str) -> str:
        return f"{PEERS[key][1]}: skipped, {skipped[key]} | — | "

    rows = [
        "| # | measurement | quadformation | peer (same run) | ratio to peer | goal | met |",
        "|---|---|---|---|---|---|---|",
    ]
    if "ratio" in p:
        rows.append(
            f"| 1 | ParallelEnv n=3, env-steps/s (dict API) | {_f(p['qf_env_steps_per_s'])} "
            f"| MPE2 simple_spread_v3: {_f(p['mpe_env_steps_per_s'])} | {p['ratio']:.2f}× "
            f"| ≥ 3× | {ok(p['ratio'] >= 3)} |"
        )
    else:
        rows.append(
            f"| 1 | ParallelEnv n=3, env-steps/s (dict API) | {_f(p['qf_env_steps_per_s'])} "
            f"| {skip_cells('mpe')}≥ 3× | n/a |"
        )
    for tag, what, key in (
        ("2a", "FormationCore.step", "core"),
        ("2b", "SB3 VecEnv step", "sb3"),
        ("2c", "Gymnasium VectorEnv step", "gym"),
    ):
        ours = _f(b[key + "_agent_steps_per_s"])
        lead = f"| {tag} | B={b['batch']}×3, agent-steps/s, {what} | {ours} "
        if "ratio_core" in b:
            ratio = b["ratio_" + key]
            rows.append(
                lead + f"| VMAS {b['vmas_scenario']}: {_f(b['vmas_agent_steps_per_s'])} "
                f"| {ratio:.2f}× | ≥ 2× | {ok(ratio >= 2)} |"
            )
        else:
            rows.append(lead + f"| {skip_cells('vmas')}≥ 2× | n/a |")
    if "ratio_core" in b:
        rows.append(
            f"| 2d | VMAS {b['vmas_scenario']} agent-steps/s with 2 / 1 torch threads | | "
            f"{_f(b['vmas_2threads_agent_steps_per_s'])} / "
            f"{_f(b['vmas_1thread_agent_steps_per_s'])} | | | |"
        )
    lead = f"| 2e | B={b['batch']}×3, agent-steps/s, TorchRL env step (make_torchrl_env) "
    if "torchrl_agent_steps_per_s" not in b:
        rows.append(lead + "| skipped, torchrl not installed | | | ≥ 2× | n/a |")
    elif "ratio_torchrl" in b:
        ratio = b["ratio_torchrl"]
        rows.append(
            lead + f"| {_f(b['torchrl_agent_steps_per_s'])} | VMAS {b['vmas_scenario']}: "
            f"{_f(b['vmas_agent_steps_per_s'])} | {ratio:.2f}× | ≥ 2× | {ok(ratio >= 2)} |"
        )
    else:
        rows.append(
            lead + f"| {_f(b['torchrl_agent_steps_per_s'])} | {skip_cells('vmas')}≥ 2× | n/a |"
        )
    for n in ns:
        d = s["n"][str(n)]
        rows.append(
            f"| 3 | ring n={n}, µs per agent-step (core / ParallelEnv) "
            f"| {_f(d['core_us_per_agent_step'])} / {_f(d['pz_us_per_agent_step'])} "
            f"| | | | |"
        )
    rows.append(
        f"| 3 | cost per agent-step n={ns[-1]} / n={ns[0]} (core / ParallelEnv) | "
        f"{s['ratio_core']:.2f} / {s['ratio_pz']:.2f} | | | ≤ 2 | {ok(s['ratio_core'] <= 2)} |"
    )
    rows += [
        f"| 4a | expert, agent-actions/s at {e['rows']:,} rows (act) "
        f"| {_f(e['agent_actions_per_s'])} | | | ≥ 1,000,000 "
        f"| {ok(e['agent_actions_per_s'] >= 1e6)} |",
        f"| 4b | expert, one call n=3 (act on rows / dict API), µs "
        f"| {_f(e['n3_rows_call_us'])} / {_f(e['n3_dict_call_us'])} | | | < 50 "
        f"| {ok(e['n3_rows_call_us'] < 50 and e['n3_dict_call_us'] < 50)} |",
        f"| 5 | RSS added by B={m['batch']}×3, MB (core / core + SB3 VecEnv) "
        f"| {_f(m['core_mb'])} / {_f(m['core_and_sb3_mb'])} | | | < 300 "
        f"| {ok(m['core_and_sb3_mb'] < 300)} |",
    ]
    peak, cold = r["peak"], r["cold_start"]
    for B in bs:
        rate = ph[str(B)]["agent_substeps_per_s"]
        rows.append(
            f"| 6 | world.step kernel, batch {B:,}×3, agent-substeps/s | {_f(rate)} | | | | |"
        )
    rows.append(
        f"| 6 | float64 peak of the target ({r['machine']['target']['vector_bits']}-bit "
        f"FMAs, {peak['threads']} threads), Gflop/s; kernel at batch {bs[-1]:,} in flops "
        f"of that peak per agent-substep | {peak['flops_per_s'] / 1e9:.1f}; "
        f"{_f(peak['flops_per_s'] / ph[str(bs[-1])]['agent_substeps_per_s'])} | | | | |"
    )
    if cold is None:
        rows.append("| 7 | cold start: skipped (--quick) | | | | ≤ 15 s | n/a |")
    else:
        runs = cold.get("runs", [cold])
        each = ", ".join(
            f"{run['first_step_s']:.1f}"
            + (f" (probe {run['probe_s']:.2f} s)" if "probe_s" in run else "")
            for run in runs
        )
        rows.append(
            f"| 7 | cold start: first ParallelEnv step on paper, empty numba cache, s, fastest "
            f"of {len(runs)} fresh processes: {each} (import {cold['import_s']:.1f} s before "
            f"it) | {cold['first_step_s']:.1f} | | | ≤ 15 | {ok(cold['first_step_s'] <= 15)} |"
        )
    rows += [
        "",
        "Ratio to peer = quadformation throughput ÷ the peer's throughput, both measured "
        "in this run, in this process, their timing windows interleaved (best of "
        f"{r['config']['repeats']} windows each)."
        + (" `--quick` run: small batches, not the goals' sizes." if r.get("quick") else ""),
    ]
    return "\n".join(rows)


def plot(r: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = r["scaling"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    ns = sorted(int(k) for k in s["n"])
    ax1.loglog(
        ns, [s["n"][str(n)]["core_us_per_agent_step"] for n in ns], "o-", label="FormationCore.step"
    )
    ax1.loglog(
        ns,
        [s["n"][str(n)]["pz_us_per_agent_step"] for n in ns],
        "s--",
        label="ParallelEnv.step (dicts)",
    )
    ax1.set_xlabel("agents n (one env, ring graph)")
    ax1.set_ylabel("µs per agent-step")
    ax1.set_title("cost vs n (B = 1)")
    ax1.legend()
    bs = sorted(int(k) for k in s["batch"])
    ax2.loglog(
        bs,
        [s["batch"][str(B)]["core_us_per_agent_step"] for B in bs],
        "o-",
        label="FormationCore.step",
    )
    v = r["batched"]
    if "vmas_agent_steps_per_s" in v:  # VMAS measured in this run
        ax2.loglog(
            [v["batch"]],
            [1e6 / v["vmas_agent_steps_per_s"]],
            "x",
            ms=9,
            label=f"VMAS {v['vmas_scenario']} (same run)",
        )
    ax2.set_xlabel("envs B (n = 3, paper)")
    ax2.set_title("cost vs B")
    ax2.legend()
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(
        "quadformation: 10 substeps (1 ms RK4) per 10 ms step, finite-time inner loop", fontsize=9
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


CONFIGS = {
    "full": {
        "repeats": 5,
        "window": 0.3,
        "window_big": 0.6,
        "batch": 4096,
        "ns": (10, 100, 1000),
        "batches": (1, 4, 16, 64, 256, 1024, 4096),
        "expert_rows": 12288,
        "physics_batches": (1, 10000),
        "peak_rounds": 2_000,
        "cold_starts": 3,
    },
    "quick": {
        "repeats": 2,
        "window": 0.03,
        "window_big": 0.05,
        "batch": 128,
        "ns": (10, 100),
        "batches": (1, 16, 128),
        "expert_rows": 384,
        "physics_batches": (1, 256),
        "peak_rounds": 20,
    },
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="smoke run (~10 s, ~35 s with a cold numba cache); not the goals",
    )
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "bench.json")
    ap.add_argument(
        "--plot",
        type=Path,
        default=None,
        help="scaling plot (default: beside --out, with .png for .json; quick: none)",
    )
    ap.add_argument(
        "--peers",
        default=os.environ.get("QF_BENCH_PEERS", "all"),
        help="peers to measure: all (default; env QF_BENCH_PEERS), none, or a comma list of "
        "mpe,vmas. A peer that is not installed is skipped with a note in the table.",
    )
    ap.add_argument(
        "--target",
        choices=("host", "avx2"),
        default=os.environ.get("QF_BENCH_TARGET", "host"),
        help="CPU the kernels (and VMAS's torch) are built for: host (default; env "
        "QF_BENCH_TARGET) or avx2 (Haswell: AVX2 + FMA, on any x86-64 host)",
    )
    ap.add_argument("--memory-probe", type=int, default=None, help=argparse.SUPPRESS)
    raw = list(sys.argv[1:] if argv is None else argv)
    args = ap.parse_args(raw)
    _as_target(args.target, raw)
    if args.memory_probe is not None:
        print(json.dumps(memory_probe(args.memory_probe)))
        return 0
    warnings.filterwarnings("ignore")
    cfg = CONFIGS["quick" if args.quick else "full"]
    peers = select_peers(args.peers)
    t0 = time.perf_counter()
    res: dict[str, object] = {"machine": machine(), "config": cfg, "quick": args.quick}
    res["peers_skipped"] = {k: why for k, why in peers.items() if why is not None}
    res["pz"] = bench_pz(cfg, with_mpe=peers["mpe"] is None)
    res["batched"] = bench_batched(cfg, with_vmas=peers["vmas"] is None)
    res["scaling"] = bench_scaling(cfg)
    res["expert"] = bench_expert(cfg)
    res["memory"] = bench_memory(cfg)
    res["physics"] = bench_physics(cfg)
    res["peak"] = bench_peak(cfg)
    res["cold_start"] = None if args.quick else bench_cold_start(cfg)
    res["machine"]["load_average_at_end"] = (  # type: ignore[index]
        os.getloadavg() if hasattr(os, "getloadavg") else None
    )
    res["seconds"] = time.perf_counter() - t0
    md = table(res)
    res["table"] = md
    m = res["machine"]
    print(md)
    print(
        f"\n{m['cpu']}, {m['cores']} cores; target {m['target']}; "  # type: ignore[index]
        f"{m['versions']}; {m['date']}; "  # type: ignore[index]
        f"load average {m['load_average_at_start']} at start, "  # type: ignore[index]
        f"{m['load_average_at_end']} at end; "  # type: ignore[index]
        f"{res['seconds']:.0f} s{' (--quick)' if args.quick else ''}"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1, default=float))
    # Beside the run's JSON by default: a run never overwrites a committed figure
    # unless asked to (docs/performance.md's is the 0.1.0 run's).
    plot_path = args.plot or (None if args.quick else args.out.with_suffix(".png"))
    if plot_path is not None:
        plot(res, plot_path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
