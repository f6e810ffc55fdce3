"""The project's scripts (``baselines/``, ``benchmarks/``, ``docs/hooks.py``: no packages)
imported as modules by the tests that call their functions."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def load_script(path: Path, name: str) -> ModuleType:
    """The script at ``path`` as module ``name`` (registered in ``sys.modules``, so that
    what it defines pickles and its dataclasses resolve), without running its main."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
