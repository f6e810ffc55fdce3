"""_vmath.sincos against numpy: accuracy, its constants, special values, SIMD."""

from __future__ import annotations

import math
from decimal import Decimal, getcontext

import numpy as np
import pytest
from numba import njit

from quadformation import _vmath as vm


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
    assert "x double>" in ir
