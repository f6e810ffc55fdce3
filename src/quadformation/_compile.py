"""How the compiled code is built: the kernel's inlined helpers, and copies of a
compiled function with constants of its own, or serial and threaded.

numba freezes a global's value when it compiles, so a copy of a function with
some module globals replaced has them as compile-time constants (the physics
kernel's copies per action mode and block size, ``world._BLOCKS``). A loop
written with ``prange`` runs threaded in a ``parallel=True`` build and as a plain
loop in a serial one: :func:`serial_and_threaded` makes both from one function,
for work that is worth threads only on large batches. :func:`prefer_wide_vectors`
lets LLVM vectorise a function's loops with 512-bit registers where the CPU has them.
"""

from __future__ import annotations

import types
from typing import Any

from numba import njit
from numba import types as nbtypes
from numba.extending import intrinsic


def specialised(fn: types.FunctionType, name: str, **constants: Any) -> types.FunctionType:
    """The same function under another name, with some module globals replaced.

    The name matters too: numba names a cache file after a function's qualified
    name and first line, not its compile flags or globals, so two dispatchers of
    one function would share (and overwrite) one cache entry, and the serial build
    could load as the threaded one.
    """
    scope = {**fn.__globals__, **constants}
    copy = types.FunctionType(fn.__code__, scope, name, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = name
    return copy


def serial_and_threaded(fn: types.FunctionType, **options: Any) -> tuple[Any, Any]:
    """``(serial, threaded)`` cached numba builds of ``fn`` (threaded: ``parallel=True``)."""
    return (
        njit(cache=True, **options)(specialised(fn, f"{fn.__name__}_serial")),
        njit(cache=True, parallel=True, **options)(specialised(fn, f"{fn.__name__}_parallel")),
    )


# How every scalar helper of the physics kernel is compiled (in _vmath, dynamics,
# control.laws, disturbances and world): once per signature, and inlined by LLVM
# (``forceinline``: the "alwaysinline" attribute), so the kernel's row loop is
# still straight-line code that LLVM can vectorise. numba's own inlining
# (``inline="always"``) typed each helper's body again at every call site, and the
# kernel has about a hundred: its first compile took about 100 s, against about
# 10 s this way. ``fastmath={"contract"}`` as in the kernel's block code: LLVM may
# fuse a·b + c into one FMA (one rounding instead of two), which it does for the
# helpers' other callers too (the expert policy, the open-loop integrator).
# error_model="numpy" here and on every function that calls the helpers (the
# kernel's block code, the expert, dynamics' open-loop integrator, the
# disturbance batch): numba compiles a helper once per signature and process,
# and the first caller's error model decides whether its divisions carry
# Python's zero-division checks. When the expert (then "python") compiled the
# helpers first, the step kernel inlined those branches and its row loop stayed
# scalar: 29-40 ms against 7.6-8.8 ms for the threaded copy at B = 4096 x 3.
inlined = njit(cache=True, forceinline=True, fastmath={"contract"}, error_model="numpy")
# The decorator of a plain compiled function that calls the helpers (the block
# code's copies add their own options to the same error model).
calls_helpers = njit(cache=True, error_model="numpy")


def _targets_avx512() -> bool:
    """Whether numba compiles for a CPU with AVX-512F: its target features are the
    host's (``NUMBA_CPU_FEATURES`` overrides them), as numba's JIT codegen takes them."""
    from numba.core import config
    from numba.core.codegen import get_host_cpu_features

    features = config.CPU_FEATURES if config.CPU_FEATURES is not None else get_host_cpu_features()
    return "+avx512f" in features.split(",")


# numba's cache is kept per target CPU and features, so code chosen by this flag at
# import is never loaded for another target.
TARGET_AVX512 = _targets_avx512()


# LLVM's tuning for Intel's AVX-512 cores (this machine's Emerald Rapids among
# them) prefers 256-bit vectors, so numba's loops there use half the register width.
# The function attribute "prefer-vector-width" (clang's -mprefer-vector-width,
# per function) raises that for one function; on a CPU without AVX-512 the widest
# vector is 256 bits anyway and the attribute changes nothing. The process-wide
# switch (NUMBA_CPU_FEATURES with -prefer-256-bit) would reach every numba loop
# in the user's process, not only ours.


@intrinsic
def prefer_wide_vectors(typingctx):  # pragma: no cover - compiled
    """Mark the calling compiled function ``"prefer-vector-width"="512"``: LLVM's
    loop vectoriser may then use 512-bit vectors (8 float64 lanes) in it. Call it
    once, anywhere in the function's body; it emits no instruction."""

    def codegen(context, builder, signature, args):
        # llvmlite checks attribute names against LLVM's keyword attributes; a
        # string attribute is written into the IR as given.
        set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        return context.get_dummy_value()

    return nbtypes.none(), codegen
