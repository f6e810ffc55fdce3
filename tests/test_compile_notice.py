"""The first compile of a large kernel says so on stderr, once; progress bars hear of
every compile; `quadformation compile` reaches every copy of the step kernel."""

from __future__ import annotations

import os
import subprocess
import sys
import types

from numba import njit

from quadformation import _compile
from quadformation.envs.core import world_mode
from quadformation.scenario import load_scenario
from quadformation.sim import world
from quadformation.studies import warmup


def _project_function(name: str) -> types.FunctionType:
    """A function that numba sees as the package's own (its module is quadformation's)."""

    def body(x):  # pragma: no cover - compiled
        return x + 1.0

    fn = types.FunctionType(body.__code__, {"__name__": "quadformation._test_probe"}, name)
    fn.__qualname__ = name
    return fn


def test_hooks_hear_each_compile_and_the_notice_comes_once(monkeypatch, capsys) -> None:
    monkeypatch.setattr(_compile._WATCH, "noticed", False)
    heard: list[bool] = []
    with _compile.while_compiling(heard.append):
        njit(_project_function("_step_blocks_acceleration"))(1.0)  # uncached: compiles
        njit(_project_function("_kernel_thrust_torque_parallel"))(1.0)
        njit(lambda x: x)(1.0)  # not the package's: no hook, no notice
    njit(_project_function("_kernel_probe_after"))(1.0)  # outside the block: no hook
    assert heard == [True, False, True, False]
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1
    assert "compiling the physics step kernel (acceleration mode, one env)" in lines[0]
    assert "once per machine" in lines[0] and "quadformation compile" in lines[0]
    assert f"{_compile.TARGET_VECTOR_BITS}-bit vectors" in lines[0]


_FIRST_STEP = """
import numpy as np
from quadformation import formation_v0
env = formation_v0.parallel_env(scenario="paper")
env.reset(seed=0)
env.step({a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents})
"""


def test_a_cold_first_step_prints_one_notice_and_a_warm_one_none(tmp_path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}

    def stderr() -> list[str]:
        r = subprocess.run(
            [sys.executable, "-c", _FIRST_STEP], env=env, capture_output=True, text=True
        )
        assert r.returncode == 0, r.stderr[-2000:]
        return r.stderr.splitlines()

    cold = stderr()
    assert len(cold) == 1 and cold[0].startswith("quadformation: compiling"), cold
    assert str(tmp_path) in cold[0]  # where the cache is
    assert stderr() == []  # loaded from the cache: nothing to say


def test_quadformation_compile_reaches_every_copy_of_the_step_kernel() -> None:
    reached = set()
    for _, kwargs in warmup.workloads():
        sc = load_scenario("paper", controller=kwargs["controller"])
        mode = world_mode(kwargs["action_mode"], kwargs["inner_loop"])
        reached.add(world._variant(mode, sc.gains.attitude_array()))
    assert reached == set(world._VARIANTS)


def test_under_a_progress_bar_the_notice_goes_through_its_writer(monkeypatch, capsys) -> None:
    monkeypatch.setattr(_compile._WATCH, "noticed", False)
    written: list[str] = []
    with _compile.while_compiling(lambda started: None, written.append):
        njit(_project_function("_kernel_acceleration_parallel"))(1.0)
    assert len(written) == 1 and "threaded, for 64 envs or more" in written[0]
    assert capsys.readouterr().err == ""  # not drawn over the bar
