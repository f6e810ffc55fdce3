"""Backends of the benchmark: the same rows wherever the pairs run (issue 19, goal 5).

The Ray test needs Ray, which pins its own gymnasium: CI runs this file again in
the venv of the ``rllib`` extra, where it does not skip.
"""

from __future__ import annotations

import importlib.util
import json

import pytest

from quadformation.studies import backends
from quadformation.studies.benchmark import run_benchmark

HAS_RAY = importlib.util.find_spec("ray") is not None
SHORT = {"time": {"duration": 2.0}}


def _square(x: int) -> int:
    return x * x


def test_unknown_backend_and_misplaced_address_name_the_value() -> None:
    with pytest.raises(ValueError, match=r"backend='dask': expected one of \['local', 'ray'\]"):
        backends.check("dask", None)
    with pytest.raises(ValueError, match="address='auto' is for backend='ray' only"):
        backends.check("local", "auto")
    with pytest.raises(ValueError, match="address=5: expected a Ray address"):
        backends.check("ray", 5)
    with pytest.raises(ValueError, match="backend='dask'"):
        run_benchmark(["hover"], "paper", episodes=1, progress=False, backend="dask")


def test_local_backend_keeps_the_order_and_reports_each_job() -> None:
    seen: list[int] = []
    assert backends.run(_square, [3, 1, 2], done=seen.append) == [9, 1, 4]
    assert seen == [3, 1, 2]


@pytest.mark.skipif(HAS_RAY, reason="Ray is installed: the missing-Ray message cannot show")
def test_ray_backend_without_ray_says_what_to_install() -> None:
    with pytest.raises(ImportError, match=r"quadformation\[ray\]"):
        backends.run(_square, [1], backend="ray")


@pytest.mark.skipif(not HAS_RAY, reason="needs Ray (the ray or rllib extra)")
def test_ray_backend_gives_the_local_results(tmp_path) -> None:
    import ray

    args = dict(
        policies=["expert", "linear-consensus", "hover"],
        scenarios="paper,sensor_noise",
        episodes=2,
        seed=3,
        progress=False,
        overrides=SHORT,
        plots=False,
    )
    local = run_benchmark(**args, out=tmp_path / "local")
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        remote = run_benchmark(**args, out=tmp_path / "ray", backend="ray")
        # A job's order of completion does not change the rows' order.
        assert [(r["scenario"], r["policy"]) for r in remote] == [
            (r["scenario"], r["policy"]) for r in local
        ]
        assert ray.is_initialized()  # a Ray it did not start is left running
    finally:
        ray.shutdown()
    assert json.dumps(remote) == json.dumps(local)
    got = (tmp_path / "ray" / "results.json").read_bytes()
    assert got == (tmp_path / "local" / "results.json").read_bytes()


@pytest.mark.skipif(not HAS_RAY, reason="needs Ray (the ray or rllib extra)")
def test_ray_backend_starts_and_stops_a_local_ray_when_none_runs() -> None:
    import math

    import ray

    assert not ray.is_initialized()
    seen: list[int] = []
    assert backends.run(math.factorial, [5, 0, 3], backend="ray", done=seen.append) == [120, 1, 6]
    assert sorted(seen) == [0, 3, 5]
    assert not ray.is_initialized()
