"""The layers of docs/architecture.md hold: no module imports from a layer below its own.

The table on that page is the one statement of the layers; this test reads it,
maps every module of the package to its layer, and checks every relative import.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "quadformation"
PAGE = ROOT / "docs" / "architecture.md"


def _layers() -> dict[str, int]:
    out: dict[str, int] = {}
    for line in PAGE.read_text(encoding="utf-8").splitlines():
        m = re.match(r"\| (\d) \| (.+?) \| .+ \|$", line)
        if m:
            for name in re.findall(r"`([\w.]+)`", m.group(2)):
                out[name] = int(m.group(1))
    assert out, "no layer table found in docs/architecture.md"
    return out


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts) or "quadformation"


def _imports(path: Path) -> set[str]:
    """The package modules ``path`` imports (relative imports, resolved)."""
    name = _module_name(path).split(".") if _module_name(path) != "quadformation" else []
    package = name if path.name == "__init__.py" else name[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[: len(package) - (node.level - 1)]
            if node.module:
                found.add(".".join([*base, *node.module.split(".")]))
            else:
                found.update(".".join([*base, a.name]) for a in node.names)
    return found


def _layer_of(module: str, layers: dict[str, int]) -> int | None:
    """A module's layer; a name of the package that is not a module (``__version__``
    from ``quadformation``, a subpackage's ``__init__``) takes its package's."""
    while module:
        if module in layers:
            return layers[module]
        if "." not in module:
            break
        module = module.rsplit(".", 1)[0]
    return layers["quadformation"] if module in ("", "quadformation") else None


def test_every_module_has_a_layer() -> None:
    layers = _layers()
    modules = {_module_name(p) for p in PACKAGE.rglob("*.py")}
    packages_only = {"control", "envs"}  # __init__ files with no code of their own
    missing = sorted(m for m in modules - packages_only if m not in layers)
    assert not missing, f"docs/architecture.md names no layer for {missing}"
    stale = sorted(m for m in layers if m not in modules)
    assert not stale, f"docs/architecture.md names modules that do not exist: {stale}"


def test_no_module_imports_from_a_lower_layer() -> None:
    layers = _layers()
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        me = _layer_of(_module_name(path), layers)
        if me is None:
            continue
        for dep in _imports(path):
            theirs = _layer_of(dep.removeprefix("quadformation."), layers)
            if theirs is None:
                theirs = _layer_of(dep.split(".")[0], layers)
            if theirs is not None and theirs > me:
                upward.append(f"{_module_name(path)} (layer {me}) imports {dep} (layer {theirs})")
    assert not upward, "\n".join(upward)
