"""Meta-tests: public API documented, no mutable defaults, env arguments on the env card."""

from __future__ import annotations

import inspect

import pytest

import quadformation as qf
from quadformation.envs.core import build_core
from quadformation.envs.formation import FormationEnv

PUBLIC = [getattr(qf, name) for name in qf.__all__ if callable(getattr(qf, name))]


@pytest.mark.parametrize("obj", PUBLIC, ids=lambda o: getattr(o, "__name__", str(o)))
def test_public_objects_have_docstrings(obj: object) -> None:
    assert inspect.getdoc(obj), f"{obj} has no docstring"


@pytest.mark.parametrize("fn", [*PUBLIC, build_core, FormationEnv.__init__])
def test_no_mutable_defaults(fn: object) -> None:
    target = fn.__init__ if inspect.isclass(fn) else fn
    for p in inspect.signature(target).parameters.values():
        assert not isinstance(p.default, list | dict | set), f"{fn}: {p.name} default is mutable"


def test_every_env_argument_is_on_the_env_card() -> None:
    card = inspect.getdoc(FormationEnv) or ""
    for name in inspect.signature(FormationEnv.__init__).parameters:
        if name in ("self", "scenario_overrides"):
            continue
        assert name in card, f"argument {name!r} is missing from the env card"


def test_env_and_core_take_the_same_arguments() -> None:
    env_args = set(inspect.signature(FormationEnv.__init__).parameters) - {"self", "render_mode"}
    core_args = set(inspect.signature(build_core).parameters) - {"num_envs"}
    assert env_args == core_args
