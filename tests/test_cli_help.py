"""Every --help of the command line is plain text: no reST backticks or roles."""

from __future__ import annotations

import argparse
import re

import pytest

from quadformation.cli import build_parser, main, plain_text

ROLE = re.compile(r":(?:py:)?[a-z]+:")  # :func:, :class:, :meth:, ...


def _subcommands() -> list[str]:
    parser = build_parser()
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert len(subs) == 1
    return sorted(subs[0].choices)


def _help(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as done:
        main([*argv, "--help"])
    assert done.value.code == 0
    return capsys.readouterr().out


def test_there_are_subcommands() -> None:
    assert {"reproduce", "benchmark", "render", "scenarios", "simulate"} <= set(_subcommands())


@pytest.mark.parametrize("argv", [[], *([c] for c in _subcommands())], ids=lambda a: " ".join(a))
def test_help_has_no_rest_markup(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    out = _help(argv, capsys)
    assert out.startswith("usage: quadformation")
    assert "`" not in out
    assert not ROLE.search(out), ROLE.search(out)


def test_render_help_documents_every_option_and_policy(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from quadformation.policies import POLICIES
    from quadformation.studies.benchmark import LEARNED_POLICIES

    out = " ".join(_help(["render"], capsys).split())
    for name in (*POLICIES, *LEARNED_POLICIES):
        assert name in out, name
    parser = build_parser()
    render = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[
        "render"
    ]
    for action in render._actions:
        assert action.help, f"render {action.option_strings} has no help"


def test_plain_text_strips_rest() -> None:
    assert plain_text("The ``quadformation`` CLI, see :func:`~a.b.load` and `x`") == (
        "The quadformation CLI, see load and x"
    )


def test_benchmark_help_names_every_suite(capsys: pytest.CaptureFixture[str]) -> None:
    from quadformation.studies.benchmark import SUITES

    out = " ".join(_help(["benchmark"], capsys).split())
    for name in SUITES:
        assert name in out, name
