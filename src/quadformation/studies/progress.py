"""Progress bars of the long commands (``reproduce``, ``benchmark``) that say when they
wait on the compiler: a kernel's first compile on a machine holds a bar still for
10-30 s, which without a word reads as a hang. tqdm is optional: without it (or with
``enabled=False``) there is no bar.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterable, Iterator
from typing import Any

from .._compile import while_compiling

COMPILING = "compiling kernels (once per machine)"


def bar(total: int, desc: str, unit: str, enabled: bool = True) -> Any:
    """A tqdm bar, or None without tqdm or when not ``enabled``; use it inside
    :func:`showing_compiles`."""
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc=desc, unit=unit)


@contextlib.contextmanager
def showing_compiles(progress: Any) -> Iterator[None]:
    """While inside, ``progress`` (a tqdm bar or None) shows :data:`COMPILING` as its
    postfix whenever a project kernel compiles, and its own postfix again after."""
    if progress is None:
        yield
        return
    kept: list[str] = []

    def hook(started: bool) -> None:
        if started:
            kept.append(progress.postfix or "")
            progress.set_postfix_str(COMPILING, refresh=True)
        elif kept:
            progress.set_postfix_str(kept.pop(), refresh=True)

    def write(line: str) -> None:  # above the bar, on stderr as without one
        progress.write(line, file=sys.stderr)

    with while_compiling(hook, write):
        yield


def iterate(items: Iterable[Any], desc: str, unit: str, enabled: bool = True) -> Iterator[Any]:
    """``items``, with a bar over them (see :func:`bar`) that shows compiles."""
    items = list(items)
    progress = bar(len(items), desc, unit, enabled)
    if progress is None:
        yield from items
        return
    try:
        with showing_compiles(progress):
            for item in items:
                yield item
                progress.update(1)
    finally:
        progress.close()
