"""An edit to a compiled helper reaches every cached kernel that inlines it.

numba marks a cache entry fresh by the file of the cached function alone; the
package keys its entries on a hash of all its compiled sources instead
(`_compile.SOURCES_HASH`), so that editing `_vmath` (say) cannot leave a kernel in
another module running the old helper code from the cache.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import quadformation
from quadformation import _compile

# _channel_batch (disturbances.py, cached) inlines _vmath.sin for Table 1's sinusoids.
_VALUE = """
import numpy as np, quadformation as qf
ch = qf.load_scenario("paper").position_disturbance.compile(3, [np.random.default_rng(0)])
print(repr(float(ch.value(np.array([0.3]))[0, 0, 0])))
"""


def test_editing_an_inlined_helper_recompiles_the_kernel_that_uses_it(tmp_path: Path) -> None:
    package = tmp_path / "src" / "quadformation"
    shutil.copytree(Path(quadformation.__file__).parent, package)
    shutil.copytree(Path(quadformation.__file__).parents[2] / "envs", tmp_path / "envs")
    for stale in package.rglob("*.nb[ic]"):
        stale.unlink()
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "src"), "NUMBA_CACHE_DIR": str(tmp_path)}

    def value() -> float:
        out = subprocess.run(
            [sys.executable, "-c", _VALUE], env=env, capture_output=True, text=True, check=True
        )
        return float(out.stdout.split()[-1])

    before = value()
    assert value() == before  # from the cache
    vmath = package / "_vmath.py"
    text = vmath.read_text(encoding="utf-8")
    assert "    return sincos(x)[0]\n" in text
    vmath.write_text(text.replace("    return sincos(x)[0]\n", "    return 2.0 * sincos(x)[0]\n"))
    after = value()  # disturbances.py is untouched: only the hash can tell its cache is stale
    assert after != before


def test_the_hash_covers_every_module_with_compiled_code() -> None:
    names = {p.name for p in _compile.compiled_sources()}
    assert {"_vmath.py", "dynamics.py", "laws.py", "disturbances.py", "world.py"} <= names
    # No compiled code, but their constants are frozen into the kernels.
    assert {"_types.py", "_obs_layout.py", "_packed.py", "_modes.py"} <= names
    assert "cli.py" not in names  # no compiled code there: its edits recompile nothing
