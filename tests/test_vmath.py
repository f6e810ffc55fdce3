"""The _vmath functions against numpy: accuracy, constants, special values, SIMD."""

from __future__ import annotations

import math
import re
from decimal import Decimal, getcontext

import numpy as np
import pytest
from numba import njit

from quadformation import _vmath as vm
from quadformation._compile import TARGET_VECTOR_BITS


# Not cached: numba cannot show the IR of a function loaded from its cache.
@njit(error_model="numpy")
def _eval(x, out):  # pragma: no cover - compiled
    for i in range(x.shape[0]):
        out[0, i], out[1, i] = vm.sincos(x[i])
        out[2, i] = vm.sin(x[i])


def _run(x: np.ndarray) -> np.ndarray:
    out = np.empty((3, x.size))
    _eval(np.ascontiguousarray(x, dtype=np.float64), out)
    return out


def _pi() -> Decimal:
    """π to 60 digits by Machin's formula (no constant taken from elsewhere)."""
    getcontext().prec = 70

    def arctan_inv(n: int) -> Decimal:
        x, total, k, sign = Decimal(1) / n, Decimal(0), 1, 1
        term = x
        while term > Decimal(10) ** -68:
            total += sign * term / k
            term *= x * x
            k += 2
            sign = -sign
        return total

    return 4 * (4 * arctan_inv(5) - arctan_inv(239))


def _trailing_zero_bits(x: float) -> int:
    m = int(math.frexp(x)[0] * 2**53)
    return (m & -m).bit_length() - 1


def test_reduction_constants_sum_to_pi_over_2_and_multiply_exactly() -> None:
    half_pi = _pi() / 2  # sets the context to 70 digits
    total = sum(Decimal(p) for p in (vm.PIO2_HI, vm.PIO2_MID, vm.PIO2_LO))
    assert abs(total - half_pi) < Decimal(10) ** -36
    assert abs(Decimal(vm.PIO2_HI) + Decimal(vm.PIO2_MID) - half_pi) > Decimal(10) ** -22
    # k·part exact for |k| < 2^20: at most 33 significant bits in each.
    assert _trailing_zero_bits(vm.PIO2_HI) >= 20
    assert _trailing_zero_bits(vm.PIO2_MID) >= 20


@pytest.mark.parametrize("span", [1.0, 10.0, 1e5])
def test_sincos_matches_numpy(span: float) -> None:
    x = np.random.default_rng(0).uniform(-span, span, 100_000)
    out = _run(x)
    np.testing.assert_allclose(out[0], np.sin(x), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(out[1], np.cos(x), rtol=0, atol=2.3e-16)


def test_special_values_are_numpys() -> None:
    x = np.array([0.0, np.inf, -np.inf, np.nan, -1.0, 1e-310, 5e-324, 1.0, 800.0, -800.0])
    out = _run(x)
    with np.errstate(all="ignore"):
        np.testing.assert_allclose(out[0], np.sin(x), rtol=4.5e-16, atol=0)
        np.testing.assert_allclose(out[1], np.cos(x), rtol=4.5e-16, atol=0)
    np.testing.assert_array_equal(out[2], out[0])


def test_a_loop_over_them_compiles_to_simd() -> None:
    """The reason the module exists: numba's LLVM vectorises the loop (packed doubles)."""
    _run(np.ones(8))  # a loop of sincos alone
    ir = _eval.inspect_llvm(_eval.signatures[0])
    assert f"<{LANES} x double>" in ir  # packed at the target's (default) width


# float64 lanes of the vectors LLVM prefers on the target (256 bits at most unless a
# function asks for more, as the step kernel's block code does)
LANES = min(TARGET_VECTOR_BITS, 256) // 64


@njit(error_model="numpy")
def _pow(x, a, out):  # pragma: no cover - compiled
    for i in range(x.shape[0]):
        out[i] = vm.pow(x[i], a[i])


def _run_pow(x: np.ndarray, a: np.ndarray) -> np.ndarray:
    out = np.empty(x.size)
    _pow(np.ascontiguousarray(x, np.float64), np.ascontiguousarray(a, np.float64), out)
    return out


def _ulps(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    return np.abs(got - want) / np.spacing(np.abs(want))


def test_ln2_parts_sum_to_ln2_and_multiply_exactly() -> None:
    getcontext().prec = 70
    ln2 = Decimal(2).ln()
    assert abs(Decimal(vm.LN2_HI) + Decimal(vm.LN2_LO) - ln2) < Decimal(10) ** -25
    # e·LN2_HI is exact for every binary exponent a double can have (and 2^54 more).
    for e in range(-1200, 1201):
        assert Decimal(e) * Decimal(vm.LN2_HI) == Decimal(e * vm.LN2_HI)


def test_pow_matches_numpy_over_the_whole_range() -> None:
    rng = np.random.default_rng(0)
    x = 10.0 ** rng.uniform(-310, 300, 200_000)
    a = rng.uniform(0.05, 3.0, x.size)
    with np.errstate(over="ignore", under="ignore"):
        want = x**a
    ok = np.isfinite(want) & (want > np.finfo(float).tiny)  # normal results
    assert ok.sum() > 100_000
    assert _ulps(_run_pow(x, a)[ok], want[ok]).max() <= 3.0


def test_pow_is_within_2_ulps_where_the_controllers_use_it() -> None:
    """Errors and rates from 1e-8 to 100 raised to the gains' exponents (0.3 .. 1)."""
    rng = np.random.default_rng(1)
    x = 10.0 ** rng.uniform(-8, 2, 200_000)
    a = rng.uniform(0.3, 1.0, x.size)
    ulps = _ulps(_run_pow(x, a), x**a)
    assert ulps.max() <= 2.0
    assert ulps.mean() < 0.6


def test_pow_special_values_are_numpys() -> None:
    x = np.array([0.0, np.inf, np.nan, 1.0, 5e-324, 1e-310, 4.0, 1e308, 2.0, 0.5])
    a = np.array([0.75, 0.75, 0.75, 0.3, 0.5, 0.5, 0.5, 2.0, 1200.0, 1200.0])
    with np.errstate(over="ignore", under="ignore"):
        want = x**a
    got = _run_pow(x, a)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    finite = np.isfinite(want) & (want != 0)
    assert _ulps(got[finite], want[finite]).max() <= 3.0
    assert np.array_equal(got[~finite & ~np.isnan(want)], want[~finite & ~np.isnan(want)])


def test_a_loop_over_pow_compiles_to_simd_without_library_calls() -> None:
    _run_pow(np.ones(8), np.ones(8))
    ir = _pow.inspect_llvm(_pow.signatures[0])
    assert f"<{LANES} x double>" in ir  # packed at the target's (default) width
    assert "@llvm.pow" not in ir and "@pow" not in ir


@njit(error_model="numpy")
def _pow34(x, out):  # pragma: no cover - compiled
    for i in range(x.shape[0]):
        out[i] = vm.pow_three_quarters(x[i])


def _run_pow34(x: np.ndarray) -> np.ndarray:
    out = np.empty(x.size)
    _pow34(np.ascontiguousarray(x, np.float64), out)
    return out


def test_three_quarters_power_is_within_2_ulps_over_the_whole_range() -> None:
    rng = np.random.default_rng(2)
    x = 10.0 ** rng.uniform(-323, 308, 200_000)
    got, want = _run_pow34(x), x**0.75
    assert np.all(want > np.finfo(float).tiny)  # every result is normal
    ulps = _ulps(got, want)
    assert ulps.max() <= 2.0
    assert ulps.mean() < 0.6
    # and it agrees with the general power to within their two error bounds
    assert _ulps(got, _run_pow(x, np.full(x.size, 0.75))).max() <= 4.0


def test_three_quarters_power_special_values_are_numpys() -> None:
    x = np.array([0.0, np.inf, np.nan, 1.0, 16.0, 5e-324, 1e-310, 1.7e308])
    with np.errstate(over="ignore", under="ignore"):
        want = x**0.75
    got = _run_pow34(x)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    exact = ~np.isnan(want) & ((want == 0) | np.isinf(want) | (x == 1.0) | (x == 16.0))
    assert np.array_equal(got[exact], want[exact])  # 0, inf, 1 and 16^(3/4) = 8 exactly
    rest = ~np.isnan(want) & ~exact
    assert _ulps(got[rest], want[rest]).max() <= 2.0


def test_a_loop_over_the_three_quarters_power_compiles_to_packed_square_roots() -> None:
    _run_pow34(np.ones(8))
    ir = _pow34.inspect_llvm(_pow34.signatures[0])
    assert f"<{LANES} x double>" in ir
    # the square-root instruction, packed (the scalar remainder loop may call libm's)
    assert f"@llvm.sqrt.v{LANES}f64" in ir
    assert "@pow" not in ir and "@llvm.pow" not in ir


@njit(error_model="numpy")
def _turn(x, d, out):  # pragma: no cover - compiled
    for i in range(x.shape[0]):
        out[0, i], out[1, i] = vm.turned(vm.sincos(x[i]), d[i])


def test_turned_is_the_sincos_of_the_turned_angle() -> None:
    """The RK4 stages' trigonometry: from (sin x, cos x) and a turn |d| <= SMALL_TURN
    that is exact (y − x for two floats, as the kernel's stage angles give it)."""
    rng = np.random.default_rng(4)
    for span in (0.1, 4.0, 100.0):
        x = rng.uniform(-span, span, 100_000)
        y = x + rng.uniform(-vm.SMALL_TURN, vm.SMALL_TURN, x.size)
        d = y - x
        assert np.array_equal(x + d, y)
        out = np.empty((2, x.size))
        _turn(x, d, out)
        np.testing.assert_allclose(out[0], np.sin(y), rtol=0, atol=2.3e-16)
        np.testing.assert_allclose(out[1], np.cos(y), rtol=0, atol=2.3e-16)


def test_the_small_turn_series_stop_where_their_terms_are_negligible() -> None:
    d = vm.SMALL_TURN
    assert d**11 / math.factorial(11) < 2.6e-19 and d**10 / math.factorial(10) < 2.6e-19
    assert vm._SIN_SMALL[-1] == -1 / 6 and vm._COSM1_SMALL[-1] == -1 / 2
    assert len(vm._SIN_SMALL) == 4 and len(vm._COSM1_SMALL) == 4  # to d^9 and d^8


@njit(error_model="numpy")
def _scale(p, k, out):  # pragma: no cover - compiled
    for i in range(p.shape[0]):
        out[0, i] = vm._times_pow2_bits(p[i], k[i])
        out[1, i] = vm._times_pow2_scalef(p[i], k[i])


def test_both_ways_of_scaling_by_a_power_of_two_round_once_and_agree() -> None:
    """exp's last step, p·2^k: the two-factor product and llvm.ldexp (VSCALEFPD where
    the CPU has AVX-512, a C library call elsewhere) are both numpy's ldexp, denormal
    results, overflow and underflow included, so the choice moves no result."""
    rng = np.random.default_rng(3)
    p = rng.uniform(0.7, 1.42, 40_000)
    k = np.concatenate([rng.integers(-2040, 2041, 20_000), rng.integers(-1080, -1018, 20_000)])
    out = np.empty((2, p.size))
    _scale(p, k.astype(np.float64), out)
    with np.errstate(over="ignore", under="ignore"):
        want = np.ldexp(p, k)
    assert np.array_equal(out[0], want) and np.array_equal(out[1], want)
    assert np.count_nonzero((want > 0) & (want < np.finfo(float).tiny)) > 1000  # denormals
    assert np.isinf(want).any() and (want == 0).any()


def test_the_kernel_uses_ldexp_only_where_it_is_one_instruction() -> None:
    assert vm._times_pow2 is (vm._times_pow2_scalef if vm.TARGET_AVX512 else vm._times_pow2_bits)
    _run_pow(np.ones(8), np.ones(8))
    asm = _pow.inspect_asm(_pow.signatures[0])
    assert ("vscalefpd" in asm) == vm.TARGET_AVX512
    assert "ldexp" not in asm  # no library call either way


@njit
def _fma_error(a, b):  # pragma: no cover - compiled
    p = a * b
    return p, vm.fma(a, b, -p)


def test_fma_rounds_once() -> None:
    """fma(a, b, −a·b) is the exact rounding error of the product (two roundings would give 0)."""
    rng = np.random.default_rng(2)
    getcontext().prec = 70
    nonzero = 0
    for a, b in rng.uniform(-10, 10, (200, 2)):
        p, err = _fma_error(a, b)
        assert Decimal(p) + Decimal(err) == Decimal(a) * Decimal(b)
        nonzero += err != 0.0
    assert nonzero > 150


@njit(error_model="numpy")
def _running_max(peaks, xs, out):  # pragma: no cover - compiled
    for i in range(peaks.shape[0]):
        for j in range(xs.shape[0]):
            out[0, i, j] = vm.running_max(peaks[i], xs[j])
            out[1, i, j] = max(peaks[i], xs[j])


@njit(error_model="numpy")
def _update_peaks(peaks, xs):  # pragma: no cover - compiled
    for i in range(peaks.shape[0]):
        peaks[i] = vm.running_max(peaks[i], xs[i])


def test_running_max_is_numbas_max_for_a_peak_that_starts_at_zero() -> None:
    """Bit for bit, for every peak a running maximum from +0 can hold (not NaN, not
    −0) against any x: NaN, ±0, ±inf, negatives, denormals."""
    special = [math.nan, -math.nan, 0.0, -0.0, math.inf, -math.inf, 5e-324, -5e-324, 1.0, -1.0]
    xs = np.array(special + list(np.random.default_rng(3).normal(0, 10, 40)))
    peaks = np.array([0.0, 5e-324, 0.5, 1.0, 3.0, 1e300, math.inf])
    out = np.empty((2, peaks.size, xs.size))
    _running_max(peaks, xs, out)
    assert np.array_equal(out[0].view(np.uint64), out[1].view(np.uint64))


def test_a_loop_updating_peaks_stores_without_masks() -> None:
    """``w[i] = running_max(w[i], x)`` compiles to plain stores: with ``max`` LLVM
    stores only where x is larger, a masked store (VMASKMOVPD) on AVX and AVX2."""
    peaks, xs = np.zeros(64), np.linspace(-1.0, 1.0, 64)
    _update_peaks(peaks, xs)
    assert np.array_equal(peaks, np.maximum(xs, 0.0))
    asm = _update_peaks.inspect_asm(_update_peaks.signatures[0])
    assert "maxpd" in asm  # vectorised, both with AVX2 and AVX-512
    assert not re.search(r"vmaskmovpd\s+%ymm\d+, %ymm\d+, ", asm)
    assert not re.search(r"vmovupd\s+%zmm\d+, [^\n]*\{%k\d\}", asm)


@njit(error_model="numpy")
def _arc(y, x, out):  # pragma: no cover - compiled
    for i in range(x.shape[0]):
        out[0, i] = vm.atan2(y[i], x[i])
        out[1, i] = vm.asin(y[i])


def _run_arc(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    out = np.empty((2, y.size))
    _arc(np.ascontiguousarray(y, np.float64), np.ascontiguousarray(x, np.float64), out)
    return out


def test_pi_over_4_parts_sum_to_pi_over_4() -> None:
    quarter_pi = _pi() / 4
    assert vm.PIO4 == float(quarter_pi)  # the nearest double
    assert abs(Decimal(vm.PIO4) + Decimal(vm.PIO4_LO) - quarter_pi) < Decimal(10) ** -32


def test_atan2_is_within_3_ulps_of_numpy() -> None:
    rng = np.random.default_rng(3)
    n = 200_000
    sign = rng.choice([-1.0, 1.0], (2, n))
    y = rng.uniform(-1.0, 1.0, n)
    cases = [
        rng.uniform(-1.0, 1.0, (2, n)),  # every octant and the reductions' seams
        sign * 10.0 ** rng.uniform(-300, 300, (2, n)),  # ratios from 1e-600 to 1e600
        np.stack([y, y * (1.0 + rng.uniform(-1e-3, 1e-3, n)) * sign[0]]),  # |y| ≈ |x|
    ]
    for y, x in cases:
        want = np.arctan2(y, x)
        got = _run_arc(y, x)[0]
        ok = want != 0.0
        assert _ulps(got[ok], want[ok]).max() <= 3.0
        np.testing.assert_array_equal(got[~ok], want[~ok])


def test_asin_is_within_4_ulps_of_numpy() -> None:
    rng = np.random.default_rng(4)
    x = np.concatenate(
        [
            rng.uniform(-1.0, 1.0, 200_000),
            rng.choice([-1.0, 1.0], 50_000) * (1.0 - 10.0 ** rng.uniform(-16, -1, 50_000)),
            rng.choice([-1.0, 1.0], 50_000) * 10.0 ** rng.uniform(-300, -1, 50_000),
        ]
    )
    assert _ulps(_run_arc(x, np.ones_like(x))[1], np.arcsin(x)).max() <= 4.0


def test_atan2_and_asin_special_values_are_numpys() -> None:
    v = [0.0, -0.0, 1.0, -1.0, np.inf, -np.inf, np.nan, 5e-324, -5e-324, 1e308, -1e-310]
    y, x = (a.ravel() for a in np.meshgrid(v, v))
    got, want = _run_arc(y, x)[0], np.arctan2(y, x)
    np.testing.assert_array_equal(got, want)  # NaN where numpy has NaN
    real = ~np.isnan(want)
    np.testing.assert_array_equal(np.signbit(got[real]), np.signbit(want[real]))  # -0 too
    s = np.array([0.0, -0.0, 1.0, -1.0, 0.5, 1e-310, -5e-324, 1.0 + 2**-52, -2.0, np.nan])
    with np.errstate(invalid="ignore"):
        want = np.arcsin(s)
    got = _run_arc(s, np.ones_like(s))[1]
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.signbit(got[:2]), [False, True])


def test_a_loop_over_atan2_and_asin_compiles_to_simd_without_library_calls() -> None:
    _run_arc(np.ones(8), np.ones(8))
    ir = _arc.inspect_llvm(_arc.signatures[0])
    assert f"<{LANES} x double>" in ir  # packed at the target's (default) width
    assert "@atan2" not in ir and "@asin" not in ir
