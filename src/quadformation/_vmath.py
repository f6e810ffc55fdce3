"""sin, cos and powers in plain arithmetic, for the physics kernel's loops.

numba lowers ``math.sin`` to a call into the C math library. The step kernel
evaluates the thrust axis at every RK4 stage (12 sin/cos pairs per agent and
physics substep) and the disturbance sinusoids' phases, and as library calls
they dominated its cost. :func:`sincos` shares one Cody-Waite range reduction between
sin and cos and evaluates both by Taylor polynomials: cheaper than the two
library calls, and a loop calling it can be vectorised by LLVM (whether it is,
for a given loop, is LLVM's choice; see ``world.BLOCK``).

Accuracy (``tests/test_vmath.py``, against numpy): within 2.3e-16 absolute for
|x| <= 1e5, the range the simulator meets (angles, and ω·t over an episode);
past that the error grows slowly with |x|, it does not break. inf and NaN give
NaN. The series stop where their truncation is below 2e-18 on the reduced
interval |r| <= π/4, so the coefficients are plain 1/n!, nothing fitted.

:func:`pow` is ``x**a`` for x >= 0 (the paper's sig^a): exp(a·ln x) from the
float's exponent bits and two series with plain coefficients (2/(2k+3) for the
logarithm, 1/n! for the exponential), evaluated by Estrin's scheme with FMAs
(:func:`fma`, the FMA instruction whatever the caller's fastmath flags). The
attitude law calls it twice per axis and substep; the C library's pow is a
call LLVM cannot vectorise, so it ran lane by lane inside the vectorised row
loop. Accuracy (``tests/test_vmath.py``, against numpy): within 3 ulps over
10^-310 .. 10^300, within 2 ulps for the arguments the controllers meet; glibc's
is within 1. Its last step, the product by 2^k, is one VSCALEFPD where numba
compiles for AVX-512 (``_compile.TARGET_AVX512``) and two products of factors
built from bits elsewhere: the same result bit for bit. :func:`pow_three_quarters`
is the exponent 3/4 (the paper's β1) by two square roots, at about half the cost.

:func:`atan2` and :func:`asin` are for the per-period conversion of the
virtual control into a desired attitude, (26), which runs once per agent and
control period: as C library calls they kept that loop scalar. atan2 reduces
its argument twice (to |t| <= 1/2, then by the half-angle formula to
|v| <= 0.2361) and sums the Taylor series of atan (plain coefficients
(-1)^k/(2k+1)); asin(x) is atan2(x, sqrt((1 - x)(1 + x))). Accuracy
(``tests/test_vmath.py``, against numpy): atan2 within 3 ulps, asin within 4
(glibc's are within 1); zeros, infinities and NaN give numpy's results.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from ._compile import TARGET_AVX512, inlined

# π/2 in three parts for Cody-Waite reduction: HI and MID hold 31 and 32
# significant bits, so k·HI and k·MID are exact for |k| < 2^20, and the three sum
# to π/2 within 1e-37 (tests/test_vmath.py checks both against a 70-digit π).
PIO2_HI = 1.57079632673412561417e00
PIO2_MID = 6.07710050630396597660e-11
PIO2_LO = 2.02226624879595063154e-21
TWO_OVER_PI = 0.63661977236758134308


# Taylor coefficients, highest power first, for Horner's rule in z = r².
_SIN = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(8, 0, -1))  # r^17 … r^3
_COS = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(8, 0, -1))  # r^16 … r^2


@inlined
def _horner(coeffs: tuple[float, ...], z: float) -> float:
    acc = 0.0
    for c in coeffs:
        acc = acc * z + c
    return acc


@inlined
def sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)`` with one shared range reduction."""
    # np.floor, not math.floor: numba's math.floor returns an int, and the round
    # trip through int64 cost two conversions per call (and broke past 2^63).
    k = np.floor(x * TWO_OVER_PI + 0.5)
    r = ((x - k * PIO2_HI) - k * PIO2_MID) - k * PIO2_LO
    z = r * r
    # |r| <= π/4: the series to r^17 (sin) and r^16 (cos) leave < 2e-18.
    s = r + r * z * _horner(_SIN, z)
    c = 1.0 + z * _horner(_COS, z)
    # Quadrant q = k mod 4: sin x is (s, c, −s, −c)[q] and cos x is (c, −s, −c, s)[q].
    q = k - 4.0 * np.floor(k * 0.25)
    odd = q == 1.0 or q == 3.0
    sn = c if odd else s
    cs = s if odd else c
    if q >= 2.0:
        sn = -sn
    if q == 1.0 or q == 2.0:
        cs = -cs
    return sn, cs


# sin d and cos d − 1 for |d| <= SMALL_TURN by their Taylor series, plain 1/n!
# coefficients: the terms past d^9 and d^8 are below 2.6e-19 there.
SMALL_TURN = 0.0625
_SIN_SMALL = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(4, 0, -1))  # d^9 … d^3
_COSM1_SMALL = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(4, 0, -1))  # d^8 … d^2


@inlined
def turned(sc: tuple[float, float], d: float) -> tuple[float, float]:
    """``(sin(x + d), cos(x + d))`` from ``sc = (sin x, cos x)`` and a small turn
    ``|d| <= SMALL_TURN`` (not checked; the caller bounds d): the angle-sum
    formulas with sin d and cos d − 1 by short series, no range reduction.
    With sc from :func:`sincos`, within 2.3e-16 of numpy's sine and cosine of
    x + d, as :func:`sincos` is (``tests/test_vmath.py``), at about a third of
    its cost."""
    z = d * d
    sd = d + d * z * _horner(_SIN_SMALL, z)
    cm1 = z * _horner(_COSM1_SMALL, z)  # cos d − 1, kept apart: no rounding of 1 + ·
    s, c = sc
    return s + (s * cm1 + c * sd), c + (c * cm1 - s * sd)


@inlined
def sin(x: float) -> float:
    """sin x (see :func:`sincos`)."""
    return sincos(x)[0]


@intrinsic
def _bits(typingctx, x):  # pragma: no cover - compiled
    """The IEEE-754 bits of a float64, as an int64 (a bitcast, no instruction)."""
    if x != types.float64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


@intrinsic
def _from_bits(typingctx, n):  # pragma: no cover - compiled
    """The float64 whose IEEE-754 bits are the int64 ``n``."""
    if n != types.int64:
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@intrinsic
def _ldexp(typingctx, x, n):  # pragma: no cover - compiled
    """``x·2^n`` rounded once (LLVM's ``llvm.ldexp``, for an int32 ``n``). With AVX-512
    one instruction, VSCALEFPD, in a vectorised loop too; without, a C library call."""
    if x != types.float64 or n != types.int32:
        return None

    def codegen(context, builder, signature, args):
        d, i = ir.DoubleType(), ir.IntType(32)
        fn = builder.module.declare_intrinsic("llvm.ldexp", [d, i], ir.FunctionType(d, [d, i]))
        return builder.call(fn, args)

    return types.float64(types.float64, types.int32), codegen


@intrinsic
def fma(typingctx, a, b, c):  # pragma: no cover - compiled
    """``a·b + c`` with one rounding (LLVM's ``llvm.fma``: the FMA instruction where
    the CPU has one), whatever the caller's fastmath flags."""
    if not all(t == types.float64 for t in (a, b, c)):
        return None

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return types.float64(types.float64, types.float64, types.float64), codegen


@intrinsic
def _maxnum(typingctx, a, b):  # pragma: no cover - compiled
    """LLVM's ``llvm.maxnum``: the larger of a and b, the other where one is NaN."""
    if not (a == types.float64 and b == types.float64):
        return None

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.maxnum", [d], ir.FunctionType(d, [d, d]))
        return builder.call(fn, args)

    return types.float64(types.float64, types.float64), codegen


@inlined
def running_max(peak: float, x: float) -> float:
    """``max(peak, x)`` as numba's ``max`` gives it (x where x > peak, else peak), for
    a running maximum ``peak`` that is never NaN or −0 (it starts at +0).

    For a loop that updates a stored peak: ``w[i] = max(w[i], x)`` stores w[i]'s own
    value back where x is not larger, and LLVM makes that a masked store
    (VMASKMOVPD), which costs several times a plain one on AMD Zen 3. ``llvm.maxnum``
    is a plain value, so the store stays plain. It agrees with ``max`` where peak is
    not NaN, but for the order of ±0, which ``x + 0.0`` (−0 becomes +0, every other
    x itself) removes."""
    return _maxnum(peak, x + 0.0)


# Conversions between float64 and int64 in integer arithmetic: AVX2 has no packed
# instruction for either (AVX-512DQ has), so LLVM's cost model counts them lane by
# lane, and with them the loop over (32)'s powers stayed scalar on AVX2 targets.
_SHIFT_INT = 6755399441055744.0  # 1.5·2^52: k + it holds the integer k in its low bits
_SHIFT_INT_BITS = 0x4338000000000000  # its bits
_TWO_52 = 4503599627370496.0  # 2^52
_TWO_52_BITS = 0x4330000000000000


@inlined
def _float_to_int(k: float) -> int:
    """``int(k)`` for an integral float ``|k| < 2^51`` (exact), without a conversion
    instruction: k + 1.5·2^52 lies in [2^52, 2^53), where the float's bits count
    in units of 1."""
    return _bits(k + _SHIFT_INT) - _SHIFT_INT_BITS


@inlined
def _small_int_to_float(n: int) -> float:
    """``float(n)`` for ``0 <= n < 2^52`` (exact), without a conversion instruction:
    the float with n in its mantissa bits and 2^52's exponent is 2^52 + n."""
    return _from_bits(n | _TWO_52_BITS) - _TWO_52


# ln 2 in two parts: LN2_HI holds 32 significant bits, so e·LN2_HI is exact for
# every binary exponent e, and the two sum to ln 2 within 2e-26
# (tests/test_vmath.py checks both).
LN2_HI = 6.93147180369123816490e-01
LN2_LO = 1.90821492927058770002e-10
INV_LN2 = 1.44269504088896338700e00
SQRT2 = 1.41421356237309514547e00
_MANTISSA = (1 << 52) - 1
_ONE_BITS = 1023 << 52
_SMALLEST_NORMAL = 2.2250738585072014e-308
# ln m = 2·atanh(s) = 2s + s·z·Σ_k 2/(2k+3)·z^k, s = (m − 1)/(m + 1), z = s²; for
# m in [√2/2, √2], z <= (3 − 2√2)² < 0.0295 and the terms past z^11 are below 2^-60.
_LOG = tuple(2.0 / (2 * k + 3) for k in range(12))  # z^0 … z^11
# e^r for |r| <= ln2/2: Taylor to r^14, the rest below 2e-19.
_EXP = tuple(1.0 / math.factorial(n) for n in range(15))  # r^0 … r^14


@inlined
def _estrin12(c: tuple[float, ...], z: float, top: float) -> float:
    """``Σ_{k<12} c[k]·z^k + top·z^12`` by Estrin's scheme: four levels of FMAs
    instead of twelve (``top`` 0 for a series of 12 terms; 0·z^4 + q is q exactly)."""
    z2 = z * z
    z4 = z2 * z2
    z8 = z4 * z4
    q0 = fma(fma(c[3], z, c[2]), z2, fma(c[1], z, c[0]))
    q1 = fma(fma(c[7], z, c[6]), z2, fma(c[5], z, c[4]))
    q2 = fma(fma(c[11], z, c[10]), z2, fma(c[9], z, c[8]))
    return fma(fma(top, z4, q2), z8, fma(q1, z4, q0))


@inlined
def _log_positive(x: float) -> tuple[float, float]:
    """ln x = e·LN2_HI + rest for finite x > 0 (denormals included); returns ``(e, rest)``.

    The first term is kept apart so that the caller can multiply it exactly."""
    tiny = x < _SMALLEST_NORMAL
    if tiny:
        x = x * 18014398509481984.0  # 2^54: into the normal range
    bits = _bits(x)
    e = _small_int_to_float((bits >> 52) & 2047) - (1023.0 + (54.0 if tiny else 0.0))
    m = _from_bits((bits & _MANTISSA) | _ONE_BITS)  # x = m·2^e, m in [1, 2)
    if m > SQRT2:
        m = 0.5 * m
        e = e + 1.0
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    tail = _estrin12(_LOG, z, 0.0)
    return e, fma(e, LN2_LO, fma(s * z, tail, 2.0 * s))


@inlined
def _times_pow2_bits(p: float, k: float) -> float:
    """``p·2^k`` for p in [0.5, 2] and an integral |k| <= 2040 (_exp's is <= 2020),
    rounded once: 2^k as two normal factors built from their bits, so that a result in
    the denormal range rounds only at the second product."""
    k1 = np.floor(0.5 * k)
    k2 = k - k1
    f1 = _from_bits((_float_to_int(k1) + 1023) << 52)
    f2 = _from_bits((_float_to_int(k2) + 1023) << 52)
    return p * f1 * f2


@inlined
def _times_pow2_scalef(p: float, k: float) -> float:
    """:func:`_times_pow2_bits` in one instruction where the CPU has AVX-512 (VSCALEFPD
    rounds once too, so the two agree bit for bit), in place of about six."""
    return _ldexp(p, np.int32(k))


# Without AVX-512, llvm.ldexp would be a library call and keep the loop scalar.
_times_pow2 = _times_pow2_scalef if TARGET_AVX512 else _times_pow2_bits


@inlined
def _exp(y: float, y_lo: float) -> float:
    """e^(y + y_lo) for finite y, |y_lo| <= 1e-15·|y| (0 below about −745, inf above 709.8)."""
    y = min(1400.0, max(-1400.0, y))  # beyond both the result is 0 or inf anyway
    k = np.floor(y * INV_LN2 + 0.5)
    r = fma(-k, LN2_LO, fma(-k, LN2_HI, y) + y_lo)  # |r| <= ln2/2 + tiny
    c = _EXP
    q3 = fma(c[14], r * r, fma(c[13], r, c[12]))  # the terms r^12 … r^14, over r^12
    return _times_pow2(_estrin12(c, r, q3), k)


@inlined
def pow(x: float, a: float) -> float:
    """``x**a`` for x >= 0 and finite a > 0 (0 at x = 0, inf at inf, NaN at NaN).

    ``exp(a·ln x)`` with a·ln x carried in two parts (the exponent's share
    multiplied exactly by an FMA), so the error does not grow with |a·ln x|."""
    if x == 0.0:
        return 0.0
    if x == math.inf or x != x:
        return x
    e, rest = _log_positive(x)
    big = e * LN2_HI  # exact
    p = a * big
    err = fma(a, big, -p)  # a·big = p + err exactly
    q = a * rest
    y = p + q  # Fast2Sum: |p| >= |q| (|rest| <= ln2/2 + tiny, and p = 0 when e = 0)
    return _exp(y, ((p - y) + q) + err)


@inlined
def pow_three_quarters(x: float) -> float:
    """``x**0.75`` for x >= 0 as √x·√√x: two correctly rounded square roots and a
    product, within 2 ulps (``tests/test_vmath.py``), at about half the cost of
    :func:`pow` (the square roots are single instructions, packed in a vectorised
    loop). 3/4 is the paper's β1 of (32). √x·√√x, not √(x·√x): x·√x underflows
    for x below about 1e-205 while x^{3/4} does not. 0 at 0, inf at inf, NaN at NaN."""
    r = math.sqrt(x)
    return r * math.sqrt(r)


# π/4 as a double and the rest (rounded): the result of atan2 is m·π/4 ± atan(·).
PIO4 = 7.85398163397448278999e-01
PIO4_LO = 3.06161699786838301793e-17
# atan v = v + v·z·Σ_k (−1)^(k+1)/(2k+3)·z^k, z = v²; for |v| <= tan(atan(1/2)/2)
# = 0.2361, z < 0.0558 and the terms past z^11 are below 2^-58 of v.
_ATAN = tuple((-1.0) ** (k + 1) / (2 * k + 3) for k in range(12))  # z^0 … z^11


@inlined
def atan2(y: float, x: float) -> float:
    """The angle of the point ``(x, y)``, in [−π, π] (the C library's atan2)."""
    ax, ay = abs(x), abs(y)
    swap = ay > ax
    num = ax if swap else ay
    den = ay if swap else ax
    t = num / den  # in [0, 1]
    if den == 0.0:  # both zero
        t = 0.0
    if num == math.inf:  # both infinite
        t = 1.0
    # The angle is m·π/4 + σ·atan u, |u| <= 1/2: for t >= 1/2,
    # atan t = π/4 + atan((num − den)/(num + den)), whose numerator is exact
    # (Sterbenz); swapping is π/2 − (·), x < 0 is π − (·).
    big = t >= 0.5
    half = 0.5 if den > 1e300 else 1.0  # keeps num + den finite
    u = (half * num - half * den) / (half * num + half * den) if big else t
    if num == math.inf:  # both infinite: atan 1 = π/4 + atan 0
        u = 0.0
    m = 1.0 if big else 0.0
    sigma = 1.0
    if swap:
        m, sigma = 2.0 - m, -sigma
    if _bits(x) < 0:  # x < 0, or x = −0
        m, sigma = 4.0 - m, -sigma
    # atan u = 2·atan(v), v = u/(1 + √(1 + u²)), |v| <= 0.2361. With w = 2v (the
    # doubling before the division, so a tiny u keeps its last bit):
    # atan u = w + w·z·Σ, z = v² = w²/4.
    w = (u + u) / (1.0 + math.sqrt(fma(u, u, 1.0)))
    z = 0.25 * (w * w)
    a = fma(w * z, _estrin12(_ATAN, z, 0.0), w)
    base = m * PIO4  # exact but for m = 3, whose rounding error the FMA recovers
    base_lo = fma(m, PIO4, -base) + m * PIO4_LO
    r = base + fma(sigma, a, base_lo)
    if _bits(y) < 0:
        r = -r
    if x != x or y != y:
        r = x + y
    return r


@inlined
def asin(x: float) -> float:
    """asin x for |x| <= 1 (NaN outside, as the C library's)."""
    return atan2(x, math.sqrt((1.0 - x) * (1.0 + x)))
