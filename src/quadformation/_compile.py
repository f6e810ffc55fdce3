"""How the compiled code is built: the kernel's inlined helpers, and copies of a
compiled function with constants of its own, or serial and threaded.

numba freezes a global's value when it compiles, so a copy of a function with
some module globals replaced has them as compile-time constants (the physics
kernel's copies per action mode, ``world._BLOCKS``). A loop
written with ``prange`` runs threaded in a ``parallel=True`` build and as a plain
loop in a serial one: :func:`serial_and_threaded` makes both from one function,
for work that is worth threads only on large batches. :func:`prefer_wide_vectors`
lets LLVM vectorise a function's loops with 512-bit registers where the CPU has them.
The package's cache entries are keyed on a hash of all its compiled sources
(:data:`SOURCES_HASH`), and the first compile of a large kernel says so on stderr.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import sys
import types
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from numba import njit
from numba import types as nbtypes
from numba.core import caching as numba_caching
from numba.core import event as numba_event
from numba.core.registry import CPUDispatcher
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


# -- the numba cache, keyed on every compiled source file ----------------------------------
# numba's cache marks an entry fresh by the stamp (mtime and size) of the file that
# defines the cached function, not of the files of the helpers inlined into it: after
# an edit to _vmath, dynamics, control.laws or disturbances, the step kernel (in
# world.py) and the expert kept loading their old machine code. The package's own
# functions therefore get numba's usual locator (NUMBA_CACHE_DIR, __pycache__ beside
# the module, or the user-wide directory) with one stamp for all of them: a hash of
# every module of the package that defines compiled code. Any edit to any of them
# recompiles every kernel once, so a kernel never runs stale helper code.

_PACKAGE = Path(__file__).resolve().parent
_COMPILED_MARKERS = ("njit", "inlined", "calls_helpers", "serial_and_threaded", "intrinsic")
#: Modules with no compiled code whose constants numba freezes into the kernels
#: (state columns, observation offsets): their edits must recompile too.
FROZEN_CONSTANTS = ("_types.py", "_obs_layout.py", "_packed.py", "_modes.py")


def compiled_sources() -> list[Path]:
    """The package's modules that define numba-compiled code or constants frozen into
    it (sorted)."""
    out = []
    for path in sorted(_PACKAGE.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        if path.name in FROZEN_CONSTANTS or any(m in text for m in _COMPILED_MARKERS):
            out.append(path)
    return out


def _sources_hash() -> str:
    digest = hashlib.sha256()
    for path in compiled_sources():
        digest.update(path.relative_to(_PACKAGE).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


SOURCES_HASH = _sources_hash()


class _PackageSourcesLocator(numba_caching._CacheLocator):
    """numba's own cache locator for a function of this package, with
    :data:`SOURCES_HASH` as the freshness stamp of its cache entries."""

    def __init__(self, inner: numba_caching._CacheLocator) -> None:
        self._inner = inner

    def ensure_cache_path(self) -> None:
        self._inner.ensure_cache_path()

    def get_cache_path(self) -> str:
        return self._inner.get_cache_path()

    def get_source_stamp(self) -> tuple[str, str]:
        return ("quadformation compiled sources", SOURCES_HASH)

    def get_disambiguator(self) -> str:
        return self._inner.get_disambiguator()

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> _PackageSourcesLocator | None:
        if not (getattr(py_func, "__module__", "") or "").startswith("quadformation"):
            return None
        for other in numba_caching.CacheImpl._locator_classes:
            if other is not cls:
                inner = other.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner)
        return None


if _PackageSourcesLocator not in numba_caching.CacheImpl._locator_classes:
    numba_caching.CacheImpl._locator_classes.insert(0, _PackageSourcesLocator)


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
# Batches of at least this many envs use the multi-threaded builds of the kernels
# (the step, the observation writer, the error pass).
PARALLEL_BATCH = 64


class CompiledOnly(CPUDispatcher):
    """A numba dispatcher with no Python entry point: a helper that is only ever
    called from compiled code, built without numba's CPython and C wrappers.

    The wrappers (boxing the arguments and the tuple results) cost about 1.5 s of
    the step kernel's first compile over its helpers
    (docs/performance.md). Without a wrapper, numba would jump into the machine
    code from Python and crash the process; a call from Python raises instead."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        raise TypeError(
            f"{self.py_func.__module__}.{self.py_func.__qualname__} is a compiled helper "
            "with no Python entry point: call it from a numba-compiled function "
            "(e.g. njit(lambda *a: helper(*a))), or read its Python source as .py_func"
        )


def inlined(fn: Callable[..., Any]) -> CompiledOnly:
    """How every scalar helper of the kernels is compiled (see above): cached, inlined
    by LLVM, FMA contraction, numpy's error model, no Python entry point."""
    helper = CompiledOnly(
        fn,
        targetoptions={
            "nopython": True,
            "forceinline": True,
            "fastmath": {"contract"},
            "error_model": "numpy",
            "no_cpython_wrapper": True,
            "no_cfunc_wrapper": True,
        },
    )
    helper.enable_caching()
    return helper


# The decorator of a plain compiled function that calls the helpers (the block
# code's copies add their own options to the same error model).
calls_helpers = njit(cache=True, error_model="numpy")


def target_cpu() -> tuple[str, str]:
    """The CPU name and feature string numba's JIT compiles for: the host's, or
    ``NUMBA_CPU_NAME`` and ``NUMBA_CPU_FEATURES`` where set ("" means the named
    CPU's own features).

    ``NUMBA_CPU_NAME`` alone keeps the host's features, so on an AVX-512 machine
    ``NUMBA_CPU_NAME=haswell`` still compiles AVX-512 code; the AVX2 target there is
    ``AVX2_TARGET``."""
    import llvmlite.binding as llvm
    from numba.core import config
    from numba.core.codegen import get_host_cpu_features

    name = config.CPU_NAME or llvm.get_host_cpu_name()
    features = config.CPU_FEATURES if config.CPU_FEATURES is not None else get_host_cpu_features()
    return name, features


# The environment that makes numba compile for an AVX2 CPU (Haswell: AVX2 and FMA,
# the baseline of the x86-64 machines this project meets) on any x86-64 host,
# AVX-512 ones included. Set it before numba is imported (numba reads it then);
# the cache keeps each target's code apart.
AVX2_TARGET = {"NUMBA_CPU_NAME": "haswell", "NUMBA_CPU_FEATURES": ""}

_WIDE_ADD = """
define <8 x double> @wide_add(<8 x double> %a, <8 x double> %b) #0 {
  %c = fadd <8 x double> %a, %b
  ret <8 x double> %c
}
attributes #0 = { "prefer-vector-width"="512" "min-legal-vector-width"="512" }
"""


def _widest_vector_bits() -> int:
    """The widest vector register of the target (512, 256 or 128 bits), as LLVM
    sees it: the registers it gives a 512-bit add of a function that asks for them."""
    import llvmlite.binding as llvm

    llvm.initialize_native_target()  # as numba does; a no-op once done
    llvm.initialize_native_asmprinter()
    name, features = target_cpu()
    machine = llvm.Target.from_default_triple().create_target_machine(cpu=name, features=features)
    asm = machine.emit_assembly(llvm.parse_assembly(_WIDE_ADD))
    return 512 if "zmm" in asm else 256 if "ymm" in asm else 128


# Read once at import; numba's cache is kept per target CPU and features, so code
# chosen by these at import is never loaded for another target.
TARGET_VECTOR_BITS = _widest_vector_bits()
TARGET_AVX512 = TARGET_VECTOR_BITS == 512  # 512-bit registers come with AVX-512F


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


# -- telling the user that kernels compile ----------------------------------------------
# numba compiles a kernel on its first call in a process whose cache has none for this
# CPU (a cache hit fires no "numba:compile" event). The large ones take seconds to a
# minute, silently: the step kernel's copies (``world._KERNELS``) and the expert's.
# The first such compile in a process writes one line to stderr (the logger
# "quadformation.compile", which users may silence or redirect); every compile of a
# project kernel, large or small, calls the hooks of :func:`while_compiling`, which
# progress bars use to say that they wait on the compiler.


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to whatever ``sys.stderr`` is when a record comes (a redirection made
    after import is followed)."""

    @property  # type: ignore[override]
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, value: Any) -> None:
        pass

    def emit(self, record: logging.LogRecord) -> None:
        if _WRITERS:  # a progress bar is on the terminal: let it print the line
            _WRITERS[-1](self.format(record))
        else:
            super().emit(record)


# Writers that print a notice above a progress bar (tqdm.write), innermost last.
_WRITERS: list[Callable[[str], None]] = []


COMPILE_LOG = logging.getLogger("quadformation.compile")
if not COMPILE_LOG.handlers:
    _handler = _StderrHandler()
    _handler.setFormatter(logging.Formatter("%(message)s"))
    COMPILE_LOG.addHandler(_handler)
    COMPILE_LOG.setLevel(logging.INFO)
    COMPILE_LOG.propagate = False

# About how long a large kernel's first compile takes on two quiet cores, for the notice
# (docs/performance.md has the measurements).
_LARGE_KERNELS = ("_kernel_", "_step_blocks_", "_expert_kernel")
_NOTICE = (
    "quadformation: compiling {what} for this CPU ({cpu}, {bits}-bit vectors), about "
    "10-30 s; once per machine, then cached ({cache}). Other kernels compile on their "
    "first use; `quadformation compile` compiles them all ahead of time."
)


def _describe(name: str) -> str:
    """A kernel's name for the notice: ``_kernel_acceleration_levant_parallel`` is the
    threaded step kernel of acceleration mode with Levant's differentiator."""
    # The threaded kernel is _kernel_<variant>_parallel, around the block code
    # _step_blocks_<variant>, which the serial kernel runs itself (world._SerialKernel):
    # compiled on its own, it is the serial kernel's first use.
    if name.startswith(("_kernel_", "_step_blocks_")):
        threaded = name.startswith("_kernel_")
        variant = name.removeprefix("_kernel_").removeprefix("_step_blocks_")
        variant = variant.removesuffix("_parallel")
        size = "threaded, for 64 envs or more" if threaded else "one env"
        variant, other_beta = variant.removesuffix("_any_beta1"), variant.endswith("_any_beta1")
        beta = ", a β1 other than 3/4" if other_beta else ""
        return f"the physics step kernel ({variant.replace('_', ' ')} mode{beta}, {size})"
    return "the expert policy's kernel"


class _CompileWatch(numba_event.Listener):
    """Notices the start and end of every numba compile of a project function."""

    def __init__(self) -> None:
        self.depth = 0  # nested compiles of project functions (helpers inside a kernel)
        self.noticed = False
        self.hooks: list[Callable[[bool], None]] = []

    @staticmethod
    def _ours(event: numba_event.Event) -> str | None:
        fn = getattr(event.data.get("dispatcher"), "py_func", None)
        module = getattr(fn, "__module__", "") or ""
        return fn.__qualname__ if module.startswith("quadformation") else None

    def on_start(self, event: numba_event.Event) -> None:
        name = self._ours(event)
        if name is None:
            return
        self.depth += 1
        if self.depth > 1:
            return
        if not self.noticed and name.startswith(_LARGE_KERNELS):
            self.noticed = True
            from numba.core import config

            cpu, _ = target_cpu()
            cache = config.CACHE_DIR or "in __pycache__ beside the package's modules"
            what = _describe(name)
            COMPILE_LOG.info(
                _NOTICE.format(what=what, cpu=cpu, bits=TARGET_VECTOR_BITS, cache=cache)
            )
        for hook in list(self.hooks):
            hook(True)

    def on_end(self, event: numba_event.Event) -> None:
        if self._ours(event) is None:
            return
        self.depth -= 1
        if self.depth == 0:
            for hook in list(self.hooks):
                hook(False)


_WATCH = _CompileWatch()
numba_event.register("numba:compile", _WATCH)


@contextlib.contextmanager
def while_compiling(
    hook: Callable[[bool], None], write: Callable[[str], None] | None = None
) -> Iterator[None]:
    """Call ``hook(True)`` when a compile of a project kernel starts and ``hook(False)``
    when it ends, inside the block (for progress bars: "compiling"); the compile
    notice goes through ``write`` there, if given (a bar's ``write``, so that the
    line is not drawn over the bar)."""
    _WATCH.hooks.append(hook)
    if write is not None:
        _WRITERS.append(write)
    try:
        yield
    finally:
        _WATCH.hooks.remove(hook)
        if write is not None:
            _WRITERS.remove(write)
