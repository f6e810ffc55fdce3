"""Compile every numba kernel of the package ahead of time: ``quadformation compile``.

numba compiles a kernel on its first call and caches it on disk for this CPU, so the
first use of each (an env's first step, the first batch of 64 envs or more, the
first expert call, each action mode) waits on the compiler. :func:`compile_all` runs
one tiny workload per kernel variant, so that a docker image, a cluster node or a CI
job pays once, up front, and later processes load every kernel from the cache.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from .._compile import PARALLEL_BATCH
from ..control.laws import DERIVATIVE_SOURCES
from ..envs.core import ACTION_MODES, INNER_LOOPS, build_core


def workloads() -> list[tuple[str, dict[str, Any]]]:
    """``(label, build_core keyword arguments)`` of one env per kernel variant: every
    action mode, inner loop and derivative source (each a copy of the step kernel)."""
    out: list[tuple[str, dict[str, Any]]] = []
    for mode in ACTION_MODES:
        loops = INNER_LOOPS if mode == "acceleration" else (INNER_LOOPS[0],)
        for loop in loops:
            sources = DERIVATIVE_SOURCES if (mode, loop) == ("acceleration", "finite_time") else ()
            for source in sources or ("none",):
                label = mode if mode != "acceleration" else f"{mode}/{loop}"
                if sources:
                    label += f"/derivative={source}"
                kwargs = {
                    "action_mode": mode,
                    "inner_loop": loop,
                    "controller": {"derivative": source},
                }
                out.append((label, kwargs))
                if sources and source != "linear":  # linear shares none's copies
                    # (32)'s β1 other than the presets' 3/4: a copy of its own
                    other = {**kwargs, "controller": {"derivative": source, "beta1": 0.6}}
                    out.append((label + "/beta1=0.6", other))
    return out


def _exercise(num_envs: int, kwargs: dict[str, Any]) -> None:
    """Reset, step and observe a batch, read its global state, and run the expert on
    it: every kernel that an env of these settings and this batch size calls."""
    from ..policies import ExpertPolicy

    core = build_core("paper", num_envs, **kwargs)
    obs = core.reset(seed=0)
    expert = ExpertPolicy(core)
    rows = obs.reshape(num_envs * core.n_agents, -1)
    actions = expert.act(rows).reshape(num_envs, core.n_agents, -1)
    core.step(actions)
    core.global_state()


def compile_all(report: Callable[[str], None] | None = None) -> float:
    """Compile (or load from the cache) every kernel variant, serial and threaded.

    ``report`` gets one line per variant, with the seconds it took; returns the total
    seconds. Once the cache holds them, this takes a few seconds."""
    t_all = time.perf_counter()
    for label, kwargs in workloads():
        for num_envs in (1, PARALLEL_BATCH):
            t0 = time.perf_counter()
            _exercise(num_envs, kwargs)
            if report is not None:
                size = "threaded" if num_envs >= PARALLEL_BATCH else "serial"
                report(f"{label} ({size}): {time.perf_counter() - t0:.1f} s")
    return time.perf_counter() - t_all


__all__ = ["compile_all", "workloads"]
