"""The module paths of 0.1 still import, as the same modules at their new paths."""

from __future__ import annotations

import importlib
import pickle
import subprocess
import sys

import pytest

import quadformation
from quadformation import _moved


@pytest.mark.parametrize("old", sorted(_moved.MOVED))
def test_an_old_path_is_the_module_at_its_new_path(old: str) -> None:
    if old == "learn":
        pytest.importorskip("torch")
    module = importlib.import_module(f"quadformation.{old}")
    assert module is importlib.import_module(f"quadformation.{_moved.MOVED[old]}")
    assert module.__spec__.name == f"quadformation.{_moved.MOVED[old]}"  # not the alias's
    assert getattr(quadformation, old) is module


def test_old_from_imports_and_pickles_resolve() -> None:
    from quadformation.rollout import simulate  # the 0.1 path
    from quadformation.world import WorldState

    assert simulate is quadformation.simulate
    # A pickle that names the old path (as the shipped residual weights name
    # quadformation.learn) loads: the class is found through the alias.
    blob = pickle.dumps(WorldState, protocol=0)  # the text protocol: names as lines
    blob = blob.replace(b"quadformation.sim.world", b"quadformation.world")
    assert b"quadformation.world" in blob
    assert pickle.loads(blob) is WorldState


def test_old_paths_work_in_a_fresh_process_without_importing_torch() -> None:
    code = (
        "import sys, quadformation.world, quadformation.topology, quadformation.benchmark;"
        "assert 'torch' not in sys.modules; print('ok')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "ok"


def test_an_unknown_name_is_still_an_error() -> None:
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("quadformation.no_such_module")
    with pytest.raises(AttributeError, match="no attribute 'no_such_thing'"):
        _ = quadformation.no_such_thing
