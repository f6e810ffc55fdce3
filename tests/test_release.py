"""Release metadata: one version number, declared bounds, and the release files."""

from __future__ import annotations

import ast
import re
import sys
from importlib import metadata
from pathlib import Path

import pytest

import quadformation

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = ROOT / "pyproject.toml"


def _project() -> dict:
    return tomllib.loads(PYPROJECT.read_text(encoding="utf-8"))["project"]


def test_version_is_the_installed_metadata() -> None:
    assert quadformation.__version__ == metadata.version("quadformation")


def test_installed_metadata_is_pyproject_version() -> None:
    declared = _project()["version"]
    installed = metadata.version("quadformation")
    assert installed == declared, (
        f"installed quadformation is {installed}, pyproject.toml says {declared}: "
        "reinstall (pip install -e .)"
    )


def test_package_source_holds_no_release_number() -> None:
    source = (ROOT / "src" / "quadformation" / "__init__.py").read_text(encoding="utf-8")
    assert _project()["version"] not in source
    assert not re.search(r"""__version__\s*=\s*["']\d+\.\d""", source)


@pytest.mark.parametrize("requirement", _project()["dependencies"])
def test_every_dependency_has_a_lower_bound(requirement: str) -> None:
    spec = requirement.split(";")[0]
    assert ">=" in spec, f"dependency {requirement!r} has no lower bound (>=); add the tested one"


def test_changelog_has_a_section_for_the_version() -> None:
    changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    version = _project()["version"]
    assert re.search(rf"^## \[{re.escape(version)}\]", changelog, re.M), (
        f"CHANGELOG.md has no '## [{version}]' section for pyproject.toml's version"
    )


def test_license_is_the_declared_one() -> None:
    assert _project()["license"] == "MIT"
    assert (ROOT / "LICENSE").read_text(encoding="utf-8").startswith("MIT License")


def test_citation_file_describes_this_software() -> None:
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert cff["cff-version"] == "1.2.0"
    assert cff["type"] == "software"
    assert cff["title"] == _project()["name"]
    assert cff["license"] == _project()["license"]
    assert "version" not in cff, "the release number lives in pyproject.toml only"
    readme = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    titles = [ref["title"] for ref in cff["references"]]
    assert titles and all(title in readme for title in titles)


def _defines_things(init: Path) -> bool:
    """Whether a package's ``__init__.py`` holds code of its own (a class or a function
    other than a lazy ``__getattr__``), not only a docstring and re-exports."""
    tree = ast.parse(init.read_text(encoding="utf-8"))
    return any(
        isinstance(node, ast.ClassDef)
        or (isinstance(node, ast.FunctionDef) and node.name != "__getattr__")
        for node in tree.body
    )


def test_contributing_names_every_module_and_only_real_ones() -> None:
    package = ROOT / "src" / "quadformation"
    modules = {
        p.relative_to(package).as_posix()
        for p in package.rglob("*.py")
        if p.name != "__init__.py" or _defines_things(p)
    }
    guide = (ROOT / "CONTRIBUTING.md").read_text(encoding="utf-8")
    section = guide.split("## Where each kind of change goes")[1].split("\n## ")[0]
    rows = [line.split("|")[1] for line in section.splitlines() if line.startswith("| `")]
    named = {name for row in rows for name in re.findall(r"`([\w/]+\.py)`", row)}
    assert modules - named == set(), f"CONTRIBUTING.md's module map misses {modules - named}"
    assert named - modules == set(), f"CONTRIBUTING.md names missing modules {named - modules}"
