#!/usr/bin/env bash
# Packaging, tested: build the sdist and the wheel of this checkout, check their
# metadata and contents, install the wheel (core dependencies only) into a fresh
# venv and use it from a directory outside the checkout.
#
#   bash .ci/packaging.sh                 # with python3
#   PYTHON=python3.10 bash .ci/packaging.sh
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PYTHON="${PYTHON:-python3}"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/quadformation-packaging.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
step() { printf '\n== packaging: %s\n' "$*"; }

step "build tools (build, twine) in a venv of their own, $WORK/tools"
"$PYTHON" -m venv "$WORK/tools"
TOOLS="$WORK/tools/bin/python"
"$TOOLS" -m pip install -q --disable-pip-version-check --only-binary :all: build twine

step "python -m build: the sdist, then the wheel built from the sdist"
"$TOOLS" -m build --outdir "$WORK/dist" "$ROOT"
SDIST="$(ls "$WORK"/dist/*.tar.gz)"
WHEEL="$(ls "$WORK"/dist/*.whl)"
echo "sdist: $(basename "$SDIST")"
echo "wheel: $(basename "$WHEEL")"

step "twine check --strict: the metadata and the README render for an index"
"$TOOLS" -m twine check --strict "$SDIST" "$WHEEL"

step "contents: the wheel holds every force-included file, the sdist the tests and docs"
"$TOOLS" - "$ROOT" "$SDIST" "$WHEEL" <<'EOF'
import sys
import tarfile
import zipfile
from email.parser import Parser
from pathlib import Path

try:
    import tomllib
except ImportError:  # Python 3.10 (tomli comes with build)
    import tomli as tomllib

root, sdist, wheel = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
pyproject = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))
version = pyproject["project"]["version"]
missing = []

with zipfile.ZipFile(wheel) as zf:
    in_wheel = set(zf.namelist())
    (meta_name,) = [n for n in in_wheel if n.endswith(".dist-info/METADATA")]
    meta = Parser().parsestr(zf.read(meta_name).decode("utf-8"))
force = pyproject["tool"]["hatch"]["build"]["targets"]["wheel"]["force-include"]
for src, dest in force.items():
    src_path = root / src
    files = sorted(src_path.rglob("*")) if src_path.is_dir() else [src_path]
    files = [f for f in files if f.is_file()]
    if not files:
        missing.append(f"force-include source {src!r} holds no file in the checkout")
    for f in files:
        target = dest if not src_path.is_dir() else f"{dest}/{f.relative_to(src_path).as_posix()}"
        if target not in in_wheel:
            missing.append(f"wheel: {target} (from {f.relative_to(root)})")
    print(f"  wheel: {len(files)} file(s) of {src} under {dest}")
# Independently of the table above: every scenario file and every shipped model.
shipped = [(f"quadformation/scenarios/{p.name}", p) for p in (root / "envs").glob("*.toml")]
shipped += [
    (f"quadformation/weights/{p.name}", p)
    for pattern in ("*.zip", "*.json")
    for p in (root / "baselines" / "weights").glob(pattern)
]
for target, f in sorted(shipped):
    if target not in in_wheel:
        missing.append(f"wheel: {target} (from {f.relative_to(root)})")
print(f"  wheel: {', '.join(sorted(Path(t).name for t, _ in shipped))}")
if not any(n.endswith(".dist-info/licenses/LICENSE") for n in in_wheel):
    missing.append("wheel: the LICENSE file under .dist-info/licenses/")
if meta["Version"] != version:
    missing.append(f"wheel METADATA Version {meta['Version']}, pyproject.toml says {version}")
if meta.get("License-Expression") != pyproject["project"]["license"]:
    missing.append(f"wheel METADATA License-Expression is {meta.get('License-Expression')!r}")
print(
    f"  wheel: METADATA Version {meta['Version']}, License-Expression "
    f"{meta.get('License-Expression')}, Requires-Dist {meta.get_all('Requires-Dist')}"
)

with tarfile.open(sdist) as tf:
    names = tf.getnames()
prefix = names[0].split("/")[0]
in_sdist = {n.split("/", 1)[1] for n in names if "/" in n}
docs = [p for p in (root / "docs").rglob("*") if p.is_file() and "__pycache__" not in p.parts]
wanted = [
    *sorted(p.relative_to(root).as_posix() for p in (root / "tests").glob("*.py")),
    *sorted(p.relative_to(root).as_posix() for p in docs),
    "LICENSE",
    "CITATION.cff",
    "CHANGELOG.md",
    "CONTRIBUTING.md",
    "pyproject.toml",
    "README.md",
]
for rel in wanted:
    if rel not in in_sdist:
        missing.append(f"sdist: {rel}")
print(
    f"  sdist {prefix}: {len(in_sdist)} files; checked {len(wanted)} "
    "(every tests/*.py, every file under docs/, the release files)"
)

if missing:
    print("MISSING:\n  " + "\n  ".join(missing))
    sys.exit(1)
print("  contents ok")
EOF

step "install the wheel with its core dependencies only (no extras) into a fresh venv"
"$PYTHON" -m venv "$WORK/venv"
PY="$WORK/venv/bin/python"
"$PY" -m pip install -q --disable-pip-version-check --only-binary :all: "$WHEEL"
"$PY" -m pip --disable-pip-version-check list 2>/dev/null | sed 's/^/  /'

step "use it from $WORK/outside, away from the checkout (a cold numba cache of its own)"
mkdir "$WORK/outside"
cd "$WORK/outside"
export NUMBA_CACHE_DIR="$WORK/numba_cache"
echo "\$ quadformation scenarios"
"$WORK/venv/bin/quadformation" scenarios | tee "$WORK/scenarios.txt"
for f in "$ROOT"/envs/*.toml; do
    name="$(basename "$f" .toml)"
    grep -q "^$name " "$WORK/scenarios.txt" || { echo "scenario $name is not listed"; exit 1; }
done
echo "every scenario of envs/ is listed"
echo "\$ python -c 'quadformation.simulate(\"paper\", duration=0.2).metrics()'"
"$PY" - "$WORK" "$ROOT/pyproject.toml" <<'EOF'
import math
import re
import sys

import quadformation as qf
from quadformation.benchmark import weights_path

work, pyproject = sys.argv[1], sys.argv[2]
assert qf.__file__.startswith(work), f"imported from {qf.__file__}, not the installed wheel"
declared = re.search(r'^version = "([^"]+)"', open(pyproject).read(), re.M).group(1)
assert qf.__version__ == declared, f"__version__ {qf.__version__}, pyproject.toml {declared}"
print(f"  quadformation {qf.__version__} from {qf.__file__}")
for name in ("residual-ppo", "ppo"):
    path = weights_path(name)
    assert str(path).startswith(work) and path.is_file(), f"{name}: {path}"
    print(f"  shipped weights {name}: {path.name} in the installed package")
m = qf.simulate("paper", duration=0.2).metrics()
print(f"  {m}")
assert math.isclose(m["duration"], 0.2) and math.isfinite(m["formation_error_rms_final"]), m
EOF
step "ok"
