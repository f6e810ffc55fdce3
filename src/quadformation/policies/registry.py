"""The one registry of policies: every name the benchmark, the CLI and the docs take.

A name is an analytic policy (:data:`~quadformation.policies.analytic.POLICIES`,
built by :func:`~quadformation.policies.analytic.make_analytic`) or a shipped
learned one (:data:`~quadformation.policies.sb3.LEARNED_POLICIES`, weights plus
a JSON). :func:`resolve_policy` also takes a path to an SB3 model, an object
with ``act``/``reset``, or a callable. A new policy is one module plus one entry
in one of those two tables.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..task.core import FormationCore
from .analytic import POLICIES, make_analytic
from .base import AgentDictPolicy, BatchPolicy, CallablePolicy
from .sb3 import LEARNED_POLICIES, load_sb3, weights_path


def policy_names() -> list[str]:
    """Every registered name: the analytic policies, then the shipped learned ones."""
    return [*POLICIES, *LEARNED_POLICIES]


def make_policy(name: str, env: Any) -> Any:
    """A registered policy by name for ``env`` (a quadformation env, vector env or core).

    Every policy has ``reset(rows=None)`` and ``act(obs_rows)`` over rows, and on a
    ParallelEnv is also a PettingZoo-style callable, ``env.step(policy(obs))``
    (learned ones as an :class:`~.base.AgentDictPolicy`). Call ``reset()`` at the
    start of every episode: observers, memory features and held actions are the
    policy's own state.
    """
    if isinstance(name, str) and name in POLICIES:
        return make_analytic(name, env)
    if isinstance(name, str) and name in LEARNED_POLICIES:
        from .analytic import _core

        return AgentDictPolicy(load_sb3(weights_path(name), _core(env), None), env)
    raise ValueError(f"policy={name!r} is not one of {policy_names()}")


def _allowed_policies() -> str:
    return (
        f"one of {[*POLICIES, *LEARNED_POLICIES]}, a path to an SB3 model (.zip), "
        "or a callable obs_rows -> action_rows"
    )


def _model_file(spec: str | Path) -> Path | None:
    """The model path a string spec names, None if it names no model."""
    if isinstance(spec, str) and spec in LEARNED_POLICIES:
        return weights_path(spec)
    p = Path(spec)
    if p.suffix == ".zip":
        if not p.is_file():
            raise FileNotFoundError(f"policy model file {str(p)!r} does not exist")
        return p
    return None


def _check_policy_spec(spec: Any) -> None:
    """Fail fast on a bad policy before any episode runs."""
    if isinstance(spec, str | Path):
        if isinstance(spec, str) and spec in POLICIES:
            return
        if _model_file(spec) is None:
            raise ValueError(f"policy={str(spec)!r} is not {_allowed_policies()}")
    elif not callable(spec) and not (hasattr(spec, "act") and hasattr(spec, "reset")):
        raise TypeError(f"policy={spec!r} is not {_allowed_policies()}")


def resolve_policy(
    spec: Any, core: FormationCore, *, _cache: dict[Path, Any] | None = None
) -> BatchPolicy:
    """A policy for ``core`` with ``.reset(rows=None)`` and ``.act(obs_rows)``.

    ``spec``: a name of ``POLICIES``, ``"residual-ppo"``, ``"ppo"``, a path to
    an SB3 model file, an object with ``act``/``reset``, or a callable (see the
    module docstring).
    """
    _check_policy_spec(spec)
    if isinstance(spec, str) and spec in POLICIES:
        return make_analytic(spec, core)
    if isinstance(spec, str | Path):
        path = _model_file(spec)
        assert path is not None  # _check_policy_spec
        return load_sb3(path, core, _cache)
    if hasattr(spec, "act") and hasattr(spec, "reset"):
        return spec
    return CallablePolicy(spec)


def _policy_label(spec: Any) -> str:
    if isinstance(spec, str | Path):
        return str(spec)
    return str(getattr(spec, "__name__", type(spec).__name__))
