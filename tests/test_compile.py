"""How compiled code is built: the wide-vector attribute of the step kernel's block code,
and row loops that vectorise at the target's full width, whatever the target (AVX2 or
AVX-512: `.ci/run` runs this file for both) and whichever caller compiles the shared
helpers first."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import numpy as np
import pytest
from numba import njit

from quadformation._compile import TARGET_VECTOR_BITS, prefer_wide_vectors
from quadformation.sim import world

ATTRIBUTE = '"prefer-vector-width"="512"'
# float64 lanes of the target's widest vectors, and of LLVM's default preference
# (256 bits where the target has more)
WIDEST = TARGET_VECTOR_BITS // 64
DEFAULT = min(TARGET_VECTOR_BITS, 256) // 64


def _axpy(a: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    for i in range(y.shape[0]):
        y[i] += a[i] * x[i]


def _axpy_wide(a: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    prefer_wide_vectors()
    for i in range(y.shape[0]):
        y[i] += a[i] * x[i]


def _lanes(ir: str) -> set[int]:
    return {int(n) for n in re.findall(r"<(\d+) x double>", ir)}


def test_a_helper_has_no_python_entry_point_and_says_how_to_call_it() -> None:
    from quadformation.control import laws

    with pytest.raises(TypeError, match=r"quadformation\.control\.laws\.sig is a compiled helper"):
        laws.sig(4.0, 0.5)  # numba would jump into code built without a wrapper
    assert njit(lambda x: laws.sig(x, 0.5))(4.0) == 2.0  # from compiled code: as always
    assert laws.sig.targetoptions["no_cpython_wrapper"]  # the wrapper is really not built


def test_prefer_wide_vectors_marks_only_its_caller_and_keeps_results() -> None:
    plain, wide = njit(_axpy), njit(_axpy_wide)  # uncached: their IR can be inspected
    a, x = np.linspace(0.0, 1.0, 100), np.linspace(-1.0, 2.0, 100)
    y_plain, y_wide = np.ones(100), np.ones(100)
    plain(a, x, y_plain)
    wide(a, x, y_wide)
    np.testing.assert_array_equal(y_wide, y_plain)
    ir_plain = plain.inspect_llvm(plain.signatures[0])
    ir_wide = wide.inspect_llvm(wide.signatures[0])
    assert ATTRIBUTE in ir_wide
    assert ATTRIBUTE not in ir_plain
    assert max(_lanes(ir_wide)) == WIDEST  # 512-bit vectors where the target has them
    assert max(_lanes(ir_plain)) == DEFAULT  # numba's default: 256 bits at most


def test_the_step_kernels_block_code_asks_for_wide_vectors() -> None:
    # Every copy of the block code (per mode and block size) shares its source.
    source = world._step_blocks.__code__
    assert "prefer_wide_vectors" in source.co_names
    for copy in world._BLOCKS.values():
        assert copy.py_func.__code__ is source


# Run in a fresh process with an empty numba cache: the expert compiles the shared
# helpers first (thrust_torque mode: (26) and its atan2/asin in it), then an
# uncached copy of the threaded block code is compiled, with debug information so
# that LLVM's loop-vectoriser remarks (on stderr) name the lines of world.py, and
# its IR inspected.
_ORDER_PROBE = r"""
import re
import llvmlite.binding as llvm
llvm.set_option("", "-pass-remarks=loop-vectorize|loop-unroll")  # peeling: loop-unroll
llvm.set_option("", "-pass-remarks-analysis=loop-vectorize")
llvm.set_option("", "-pass-remarks-missed=loop-vectorize")
import numpy as np
from numba import njit
import quadformation as qf
from quadformation import formation_v0
from quadformation.sim import world
env = formation_v0.parallel_env(scenario="paper", action_mode="thrust_torque")
obs, _ = env.reset(seed=0)
qf.ExpertPolicy(env)(obs)
core = qf.make_vec_core("paper", num_envs=1)
core.reset(seed=0)
command = core.actions.to_physical(np.zeros((1, 3, 3)))
args = world.kernel_args(core.state, core.scenario, command, core._gains, core._limits)
blocks = world.block_kernel(core.mode, core._gains)
options = {k: v for k, v in blocks.targetoptions.items() if k not in ("cache", "nopython")}
fresh = njit(debug=True, **options)(blocks.py_func)
fresh(0, 1, *args)
ir = fresh.inspect_llvm(fresh.signatures[0])
# The source line (debug information) of each AVX/AVX2 masked store in the machine code.
asm = fresh.inspect_asm(fresh.signatures[0])
files = dict(re.findall(r'\.file\s+(\d+)\s+"(?:[^"]*"\s+")?([^"]+)"', asm))
where = None
for text in asm.splitlines():
    loc = re.match(r"\s*\.loc\s+(\d+)\s+(\d+)", text)
    if loc:
        where = (files.get(loc.group(1), "?"), loc.group(2))
    if re.search(r"vmaskmovp[sd]\s+%ymm\d+, %ymm\d+, ", text):
        print("masked store", *where)
print(ir.count("@llvm.fma.v{WIDEST}f64"), ir.count("@llvm.fma.f64"))
"""
# The block code's loops over a block's rows, by the function of world.py each
# remark's line falls in: (26) in _pack, the differentiators, (32)'s powers, the
# torques and observers (a line of the inlined _axis_torque, or of the loop itself),
# the plant, the thrust axes in _unpack.
_ROW_LOOPS = (
    {"_pack"},
    {"_attitude_errors"},
    {"_powers"},
    {"_axis_torque", "_torques"},
    {"_plant_rows"},
    {"_unpack"},
)


def _enclosing_function(source: list[str], line: int) -> str:
    for text in reversed(source[:line]):
        if text.startswith("def "):
            return text[4:].split("(")[0]
    return "?"


def test_the_row_loops_are_vectorised_whoever_compiles_the_helpers_first(tmp_path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-c", _ORDER_PROBE.replace("{WIDEST}", str(WIDEST))],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    packed, scalar = (int(v) for v in out.stdout.split()[-2:])
    assert packed > scalar  # the FMAs are packed at the target's full width, not scalar
    with open(world.__file__) as f:
        source = f.read().splitlines()
    vectorised, judged_scalar, peeled = set(), set(), set()
    for line, verdict in re.findall(r"world\.py:(\d+):\d+: (.*)", out.stderr):
        where = _enclosing_function(source, int(line))
        if verdict.startswith("vectorized loop"):
            assert f"vectorization width: {WIDEST}," in verdict, (where, verdict)
            vectorised.add(where)
        elif "vectorization is not beneficial" in verdict:
            judged_scalar.add(source[int(line) - 1].strip())
        elif "peeled loop" in verdict:
            peeled.add(where)
    # No loop of the block code left scalar by the cost model but the copy-in of the
    # far rows (_plant_rows), which runs only for a block with a far-turning row.
    assert judged_scalar <= {"if w[_FAR * BLOCK + r] > 0.0:"}, judged_scalar
    for functions in _ROW_LOOPS:
        assert vectorised & functions, functions
    # A row loop peeled by one iteration is left with 15 of BLOCK = 16, below LLVM's
    # tiny trip count: it is vectorised with every load and store masked.
    assert not peeled, peeled
    # No masked store (AVX, AVX2: VMASKMOVPD; several times a plain store on AMD Zen
    # 3): LLVM makes one of a store of "a new value or the field's own".
    masked = {
        (_enclosing_function(source, int(line)) if name == "world.py" else name, line)
        for name, line in re.findall(r"masked store (\S+) (\d+)", out.stdout)
    }
    assert not masked, masked
