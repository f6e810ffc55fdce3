"""The module paths of 0.1, as aliases of where the modules live now.

0.2 grouped the modules in folders by layer (``sim``, ``scenario``, ``task``,
``policies``, ``studies``). ``import quadformation.world`` and the like keep
working: a finder on ``sys.meta_path`` answers an old name with the module at its
new path (the same module object, so ``quadformation.world is
quadformation.sim.world``), on first use only, so that the old path of a module
that imports torch (``learn``) costs nothing until it is used. Pickles that name
an old path (the shipped residual weights name ``quadformation.learn``) load
through it too.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
from types import ModuleType

#: Old name (below ``quadformation.``) -> its module's path now.
MOVED = {
    "actions": "task.actions",
    "backends": "studies.backends",
    "benchmark": "studies.benchmark",
    "comms": "sim.comms",
    "disturbances": "sim.disturbances",
    "dynamics": "sim.dynamics",
    "family": "studies.family",
    "fault_study": "studies.fault_study",
    "formations": "scenario.formations",
    "learn": "policies.learn",
    "metrics": "task.metrics",
    "observation": "task.observation",
    "progress": "studies.progress",
    "references": "scenario.references",
    "render": "studies.render",
    "reproduce": "studies.reproduce",
    "rollout": "studies.rollout",
    "topology": "scenario.topology",
    "warmup": "studies.warmup",
    "world": "sim.world",
}
_PREFIX = "quadformation."


class _Alias(importlib.abc.Loader):
    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        self.module = importlib.import_module(self.target)
        self.spec = self.module.__spec__
        return self.module

    def exec_module(self, module: ModuleType) -> None:
        module.__spec__ = self.spec  # the import system set the alias's; keep the real one


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname: str, path: object = None, target: object = None) -> object:
        if not fullname.startswith(_PREFIX) or fullname[len(_PREFIX) :] not in MOVED:
            return None
        return importlib.machinery.ModuleSpec(
            fullname, _Alias(_PREFIX + MOVED[fullname[len(_PREFIX) :]])
        )


def install() -> None:
    """Put the finder on ``sys.meta_path`` (once)."""
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.insert(0, _Finder())


def attribute(name: str) -> ModuleType:
    """``quadformation.<name>`` for an old module name (the package's ``__getattr__``)."""
    return importlib.import_module(_PREFIX + name)
