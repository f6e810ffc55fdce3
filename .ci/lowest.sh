#!/usr/bin/env bash
# Lower bounds, tested: a fresh venv gets the oldest release of every core
# dependency that pyproject.toml allows (each ">=" bound, read from the file, so
# the bounds tested are the bounds declared), then the package from this
# checkout and pytest, and runs a fast subset of the tests that need only the
# core dependencies. Binary wheels only: nothing is compiled from source.
#
#   bash .ci/lowest.sh                   # with python3
#   PYTHON=python3.10 bash .ci/lowest.sh # with another interpreter
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PYTHON="${PYTHON:-python3}"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/quadformation-lowest.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
step() { printf '\n== lowest: %s\n' "$*"; }

step "fresh venv in $WORK with $("$PYTHON" --version 2>&1)"
"$PYTHON" -m venv "$WORK/venv"
PY="$WORK/venv/bin/python"
PIP=("$PY" -m pip --disable-pip-version-check --no-input)
"$PY" -c "import tomllib" 2>/dev/null || "${PIP[@]}" install -q --only-binary :all: tomli

step "the lower bound of every core dependency in pyproject.toml, as a pin"
"$PY" - "$ROOT/pyproject.toml" > "$WORK/pins.txt" <<'EOF'
import re
import sys

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

with open(sys.argv[1], "rb") as f:
    deps = tomllib.load(f)["project"]["dependencies"]
for dep in deps:
    spec, _, marker = dep.partition(";")
    name = re.match(r"\s*([A-Za-z0-9_.\-]+)", spec).group(1)
    low = re.search(r">=\s*([^,\s]+)", spec)
    if low is None:
        sys.exit(f"pyproject.toml: dependency {dep!r} has no lower bound (>=); add the tested one")
    print(f"{name}=={low.group(1)}" + (f"; {marker.strip()}" if marker else ""))
EOF
cat "$WORK/pins.txt"

step "install the pins (binary wheels only) and pytest"
"${PIP[@]}" install -q --only-binary :all: -r "$WORK/pins.txt" pytest

step "llvmlite: the oldest release the pinned numba accepts"
LLVMLITE="$("$PY" - <<'EOF'
import re
from importlib.metadata import requires

(req,) = [r for r in requires("numba") if r.startswith("llvmlite")]
print(re.search(r">=\s*([0-9.]+?)(?:\.?dev\d+)?(?:,|$)", req).group(1))
EOF
)"
echo "llvmlite==$LLVMLITE"
"${PIP[@]}" install -q --only-binary :all: "llvmlite==$LLVMLITE"

step "install quadformation from $ROOT without its dependencies (they are the pins)"
"${PIP[@]}" install -q --no-deps "$ROOT"

step "pip check: the installed pins satisfy the package's declared requirements"
"${PIP[@]}" check

step "installed versions"
"$PY" - "$WORK/pins.txt" <<'EOF'
import re
import sys
from importlib.metadata import PackageNotFoundError, version

for line in open(sys.argv[1]):
    name, pin = re.match(r"([^=]+)==([^;\s]+)", line).groups()
    try:
        print(f"  {name} {version(name)} (lower bound {pin})")
    except PackageNotFoundError:  # a marker left it out on this Python (tomli on 3.11+)
        print(f"  {name} not needed on this Python")
for name in ("llvmlite", "pytest", "quadformation"):
    print(f"  {name} {version(name)}")
EOF

step "fast tests against the lowest versions (cold numba cache: the kernels compile here)"
cd "$ROOT"
export NUMBA_CACHE_DIR="$WORK/numba_cache"
"$PY" -c "import quadformation, sys; sys.exit(0 if quadformation.__file__.startswith('$WORK') else 'tests would import ' + quadformation.__file__)"
"$PY" -m pytest -q -p no:cacheprovider \
    tests/test_release.py tests/test_scenario.py tests/test_topology.py \
    tests/test_formations.py tests/test_references.py tests/test_actions.py \
    tests/test_env.py tests/test_vector.py::test_gymnasium_vector_same_step_autoreset \
    -k "not sb3 and not render and not diverged"
