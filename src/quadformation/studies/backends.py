"""Where a study's independent jobs run: in this process, or as Ray tasks.

A job is a picklable value and ``fn(job)`` a pure function of it (every random
draw seeded from the job), so a backend changes only where and in which order
the jobs run, never their results: ``run`` returns them in the order of
``jobs`` on every backend.

``"ray"`` runs each job as one Ray task (``num_cpus=1``) on a running cluster
(``address``) or on a local Ray it starts. Ray is imported only there
(``pip install "quadformation[ray]"``); every node needs the same
quadformation installed, and the files the jobs name (a scenario ``.toml``, an
SB3 ``.zip``) readable at the same path.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

J = TypeVar("J")
R = TypeVar("R")

#: The backends ``run`` accepts.
BACKENDS = ("local", "ray")


def check(backend: Any, address: Any) -> None:
    """Raise ValueError unless ``backend`` is one of BACKENDS and ``address`` fits it."""
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise ValueError(f"backend={backend!r}: expected one of {list(BACKENDS)}")
    if address is not None:
        if backend != "ray":
            raise ValueError(f"address={address!r} is for backend='ray' only (backend={backend!r})")
        if not isinstance(address, str) or not address:
            raise ValueError(
                f"address={address!r}: expected a Ray address such as 'auto' or "
                "'ray://host:10001' or 'host:6379'"
            )


def run(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    *,
    backend: str = "local",
    address: str | None = None,
    done: Callable[[J], None] | None = None,
) -> list[R]:
    """``[fn(job) for job in jobs]``, run on ``backend``; ``done(job)`` as each finishes."""
    check(backend, address)
    if backend == "local":
        out = []
        for job in jobs:
            out.append(fn(job))
            if done is not None:
                done(job)
        return out
    return _run_ray(fn, jobs, address, done)


def _call(fn: Callable[[J], R], job: J) -> R:
    """A Ray task's body: ``fn`` may be any picklable callable, not only a function."""
    return fn(job)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            "backend='ray' needs Ray: pip install 'quadformation[ray]' (Ray pins its own "
            "gymnasium; see docs/ray.md)"
        ) from exc
    return ray


def _run_ray(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    address: str | None,
    done: Callable[[J], None] | None,
) -> list[R]:
    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        # A job's result holds arrays and floats only; the driver's log lines are
        # enough, Ray's dashboard is not needed for a batch of tasks.
        ray.init(address=address, include_dashboard=False, log_to_driver=True)
    try:
        task = ray.remote(num_cpus=1)(_call)
        fn_ref = ray.put(fn)  # shipped once, not once per job
        refs = [task.remote(fn_ref, job) for job in jobs]
        index = {ref: k for k, ref in enumerate(refs)}
        results: list[Any] = [None] * len(refs)
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                k = index[ref]
                results[k] = ray.get(ref)
                if done is not None:
                    done(jobs[k])
        return results
    finally:
        if started:
            ray.shutdown()
