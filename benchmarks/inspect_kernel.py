"""Show what LLVM made of the step kernel's row loop on this machine.

    python benchmarks/inspect_kernel.py [--scenario paper]

numba cannot show the code of a function it loaded from its cache, so this
compiles a fresh, uncached copy of ``world._step_blocks`` (its build for the
scenario's action mode and derivative source, which the serial and the threaded
kernel share) with the shipped options (about 10 s) and counts,
in each one's LLVM IR, the packed-double operations (``<N x double>``: the row
loop was vectorised to N lanes) and the calls to math functions, packed and
scalar. A scalar ``llvm.pow.f64`` call site inside a vectorised loop is the C
library's pow run lane by lane. Prints the counts and writes nothing;
docs/performance.md quotes them.
"""

from __future__ import annotations

import argparse
import collections
import re
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

ROOT = Path(__file__).resolve().parents[1]
try:
    import quadformation as qf
except ImportError:  # a source checkout without `pip install -e .`
    sys.path.insert(0, str(ROOT / "src"))
    import quadformation as qf

from quadformation.sim import world  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    args = ap.parse_args(argv)
    core = qf.make_vec_core(args.scenario, num_envs=1)
    core.reset(seed=0)
    state = core.state
    command = core.actions.to_physical(np.zeros((1, core.n_agents, core.actions.dim)))
    kargs = world.kernel_args(state, core.scenario, command, core._gains, core._limits)
    skip = ("cache", "nopython")  # njit implies nopython and would warn
    blocks = world.block_kernel(core.mode, core._gains)  # the scenario's copy, both kernels'
    options = {k: v for k, v in blocks.targetoptions.items() if k not in skip}
    fresh = njit(**options)(blocks.py_func)
    t0 = time.perf_counter()
    fresh(0, 1, *kargs)
    compile_s = time.perf_counter() - t0
    ir = fresh.inspect_llvm(fresh.signatures[0])
    widths = collections.Counter(int(w) for w in re.findall(r"<(\d+) x double>", ir))
    calls = collections.Counter(
        # llvm.ldexp's name ends in its exponent's type too (.i32 or .v8i32)
        m
        for m in re.findall(r"call [^@\n]*@(llvm\.[a-z]+\.(?:v\d+)?f64)(?:\.v?\d*i32)?\(", ir)
    )
    size = blocks.py_func.__globals__["BLOCK"]
    print(f"the block code of both kernels (BLOCK = {size}): compile {compile_s:.0f} s")
    print(f"  numba options: {options}")
    print("  packed-double types in the IR (lanes: mentions):", dict(sorted(widths.items())))
    print("  math call sites (packed vNf64 and scalar f64):")
    for name, count in sorted(calls.items()):
        print(f"    {name}: {count}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
