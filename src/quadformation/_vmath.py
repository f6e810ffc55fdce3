"""sin and cos in plain arithmetic, for the physics kernel's loops.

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
"""

from __future__ import annotations

import math

from numba import njit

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


@njit(cache=True, inline="always")
def _horner(coeffs: tuple[float, ...], z: float) -> float:
    acc = 0.0
    for c in coeffs:
        acc = acc * z + c
    return acc


@njit(cache=True, inline="always")
def sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)`` with one shared range reduction."""
    k = math.floor(x * TWO_OVER_PI + 0.5)
    r = ((x - k * PIO2_HI) - k * PIO2_MID) - k * PIO2_LO
    z = r * r
    # |r| <= π/4: the series to r^17 (sin) and r^16 (cos) leave < 2e-18.
    s = r + r * z * _horner(_SIN, z)
    c = 1.0 + z * _horner(_COS, z)
    # Quadrant q = k mod 4: sin x is (s, c, −s, −c)[q] and cos x is (c, −s, −c, s)[q].
    q = k - 4.0 * math.floor(k * 0.25)
    odd = q == 1.0 or q == 3.0
    sn = c if odd else s
    cs = s if odd else c
    if q >= 2.0:
        sn = -sn
    if q == 1.0 or q == 2.0:
        cs = -cs
    return sn, cs


@njit(cache=True, inline="always")
def sin(x: float) -> float:
    """sin x (see :func:`sincos`)."""
    return sincos(x)[0]
