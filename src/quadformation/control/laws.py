"""Scalar control laws, observers and differentiators of the paper, compiled.

Every function here is a pure map over scalars (one axis of one agent) so the
same line of math serves the world kernel (inner attitude loop at the physics
rate) and the expert policy (position loop at the control period). Each is
discretised by one explicit Euler step of length ``h`` where it has state.

Equation numbers are the paper's.
"""

from __future__ import annotations

import math

from .. import _vmath as vm
from .._compile import inlined

# Derivative sources for the desired attitude's feed-forward in (32).
DERIV_NONE = 0
DERIV_LEVANT = 1
DERIV_LINEAR = 2
DERIVATIVE_SOURCES = {"none": DERIV_NONE, "levant": DERIV_LEVANT, "linear": DERIV_LINEAR}

# The pitch formula of (26): the quadrant-keeping atan2 (the default), or the
# paper's printed arctan(·/(u_r + g)) (see :func:`thrust_and_attitude`).
PITCH_ATAN2 = 0
PITCH_ARCTAN = 1
PITCH_FORMULAS = {"atan2": PITCH_ATAN2, "arctan": PITCH_ARCTAN}


@inlined
def _with_sign_of(x: float, magnitude: float) -> float:
    """``sign(x)·magnitude`` (0 at x = 0)."""
    if x > 0.0:
        return magnitude
    if x < 0.0:
        return -magnitude
    return 0.0


@inlined
def sig(x: float, alpha: float) -> float:
    """(8): sig^α(x) = sign(x)·|x|^α (0 at x = 0), for α > 0 (the power is ``_vmath.pow``)."""
    return _with_sign_of(x, vm.pow(abs(x), alpha))


@inlined
def sig_half(x: float) -> float:
    """sig^{1/2}(x) through the square root (exact rounding, and cheaper than a power)."""
    return _with_sign_of(x, math.sqrt(abs(x)))


@inlined
def sig_three_quarters(x: float) -> float:
    """sig^{3/4}(x) through square roots (``_vmath.pow_three_quarters``): the
    paper's β1 of (32), at about half the cost of :func:`sig`."""
    return _with_sign_of(x, vm.pow_three_quarters(abs(x)))


@inlined
def sign(x: float) -> float:
    """sign(x) with sign(0) = 0."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@inlined
def layered_sign(x: float, layer: float) -> float:
    """sign(x) for ``layer`` <= 0; for ``layer`` > 0 the boundary layer
    sat(x/layer) = min(1, max(−1, x/layer)), linear inside |x| < layer."""
    if layer <= 0.0 or x >= layer or x <= -layer:
        return sign(x)
    return x / layer


@inlined
def observer_step_layered(
    xhat: float, dhat: float, x: float, bu: float, k1: float, k2: float, h: float, layer: float
) -> tuple[float, float]:
    """One Euler step of the finite-time disturbance observer (20) / (30).

    For a channel ``ẋ = b·u + d`` with measured ``x`` (a velocity or an Euler rate)::

        x̂' = b·u + d̂ + k1·sig^{1/2}(x − x̂)
        d̂' = k2·sign(x − x̂)        (``layer`` = 0: as printed)

    ``(k1, k2)`` are ``(λ1, λ2)`` in (20) and ``(ρ1, ρ2)`` in (30).
    Returns the updated ``(x̂, d̂)``.

    Euler-discretised, the printed d̂' moves d̂ by exactly ±k2·h a step: d̂ stays on
    a lattice of that spacing and settles into a chatter between two of its
    points, whose mean is frozen wherever the arrival left it. With ``layer`` > 0
    the sign is ``layered_sign``: inside the boundary layer |x − x̂| < ``layer``
    the step is proportional to x − x̂, so d̂ can settle anywhere.
    """
    e = x - xhat
    return xhat + h * (bu + dhat + k1 * sig_half(e)), dhat + h * k2 * layered_sign(e, layer)


@inlined
def observer_step(
    xhat: float, dhat: float, x: float, bu: float, k1: float, k2: float, h: float
) -> tuple[float, float]:
    """The printed observer step: :func:`observer_step_layered` without a layer."""
    return observer_step_layered(xhat, dhat, x, bu, k1, k2, h, 0.0)


# With a tilt limit, the vertical part u_r + g of the thrust vector is kept at
# least this fraction of g, so the thrust never points sideways or down.
MIN_VERTICAL_FRACTION = 0.25


@inlined
def heading(psi_d: float, tilt_max: float, pitch: float) -> tuple[float, float, float, float]:
    """``(sin ψ_d, cos ψ_d, tan(tilt_max), arctan)`` for :func:`thrust_and_attitude`: the
    tangent 0 when ``tilt_max <= 0`` (no cone), ``arctan`` 1.0 when ``pitch`` is
    ``PITCH_ARCTAN`` (the printed formula), else 0.0. Constants of a control period:
    callers that loop over agents compute them once, not per agent (three C library
    calls)."""
    tan = math.tan(tilt_max) if tilt_max > 0.0 else 0.0
    return math.sin(psi_d), math.cos(psi_d), tan, 1.0 if pitch == PITCH_ARCTAN else 0.0


@inlined
def thrust_and_attitude(
    u_p: float,
    u_q: float,
    u_r: float,
    mass_nom: float,
    g: float,
    head: tuple[float, float, float, float],
) -> tuple[float, float, float]:
    """(26): thrust and desired roll/pitch that realise the virtual control ``u``.

    ``T_d = m°·‖(u_p, u_q, u_r + g)‖``, ``φ_d = asin(m°/T_d·(u_p sψ_d − u_q cψ_d))``,
    ``θ_d = atan2(u_p cψ_d + u_q sψ_d, u_r + g)``. The paper prints arctan(·/(u_r+g));
    atan2 is the same wherever that is valid (u_r + g > 0). For u_r + g < 0 the
    arctan would tilt the thrust back upward, and at u_r + g = 0 it is undefined;
    atan2 keeps the quadrant, so ``T_d·n̂(φ_d, θ_d, ψ_d) = m°·(u_p, u_q, u_r + g)``
    holds for every u. ``head`` is :func:`heading` of ψ_d, the tilt limit and the
    pitch formula: with ``PITCH_ARCTAN`` the printed ``θ_d = arctan((u_p cψ_d +
    u_q sψ_d)/(u_r + g))`` is used instead, to show what it does (it equals atan2
    wherever u_r + g > 0, so it differs only without a cone). Returns
    ``(T_d [N], φ_d [rad], θ_d [rad])``; a zero command gives zero thrust and level
    attitude.

    A tilt limit ``tilt_max > 0`` (rad) limits the thrust vector to a cone (not in
    the paper): ``u_r + g`` is raised to at least ``MIN_VERTICAL_FRACTION·g`` and
    the horizontal part is scaled down to ``(u_r + g)·tan(tilt_max)``. Without one,
    (26) applies as printed.
    """
    # Branch-free but for the cone's on/off (the same in every row of a call): LLVM's
    # cost model counts code under a per-row branch at half its cost in the scalar
    # loop, so with the zero command's early return the world kernel's loop over
    # (26) stayed scalar where vectors are 4 lanes wide (AVX2). Computing both
    # sides and selecting gives the same results bit for bit.
    s, c, cone, arctan = head
    w = u_r + g
    if cone > 0.0:
        w = max(w, MIN_VERTICAL_FRACTION * g)
        horiz = math.sqrt(u_p * u_p + u_q * u_q)
        cap = w * cone
        shrink = cap / horiz if horiz > cap else 1.0
        u_p *= shrink
        u_q *= shrink
    norm = math.sqrt(u_p * u_p + u_q * u_q + w * w)
    zero = norm == 0.0
    ratio = (u_p * s - u_q * c) / (1.0 if zero else norm)
    ratio = min(1.0, max(-1.0, ratio))  # rounding only: |ratio| <= 1 by construction
    phi = vm.asin(ratio)
    along = u_p * c + u_q * s
    printed = arctan > 0.0
    # arctan(y) = atan2(y, 1); y = ±inf at u_r + g = 0 gives ±π/2, 0/0 a NaN.
    theta = vm.atan2(along / w if printed else along, 1.0 if printed else w)
    if zero:
        return 0.0, 0.0, 0.0
    return mass_nom * norm, phi, theta


@inlined
def attitude_law(
    ang_d: float,
    rate_d: float,
    acc_d: float,
    ang: float,
    rate: float,
    dhat: float,
    a_p: float,
    a_d: float,
    beta1: float,
    beta2: float,
) -> float:
    """(32) for one axis, as the commanded angular acceleration ``l°/J°·τ``.

    ``α = ang_d'' + a_p·sig^{β1}(ang_d − ang) + a_d·sig^{β2}(ang_d' − ang') − d̂'``;
    the torque is ``τ = J°/l°·α`` (``J°/c°·α`` for yaw), applied by the caller.
    """
    return attitude_law_of_powers(
        acc_d, sig(ang_d - ang, beta1), sig(rate_d - rate, beta2), dhat, a_p, a_d
    )


@inlined
def attitude_law_of_powers(
    acc_d: float, sig_ang: float, sig_rate: float, dhat: float, a_p: float, a_d: float
) -> float:
    """:func:`attitude_law` from its two powers ``sig^{β1}(ang_d − ang)`` and
    ``sig^{β2}(ang_d' − ang')``, for a caller that evaluates them apart (the world
    kernel, in a loop of their own)."""
    return acc_d + a_p * sig_ang + a_d * sig_rate - dhat


@inlined
def levant_step(
    z0: float, z1: float, z2: float, f: float, lipschitz: float, h: float
) -> tuple[float, float, float]:
    """One Euler step of Levant's second-order robust exact differentiator.

    With ``L`` a bound on |f'''|::

        v0 = −3·L^{1/3}·|z0 − f|^{2/3}·sign(z0 − f) + z1,   z0' = v0
        v1 = −1.5·L^{1/2}·|z1 − v0|^{1/2}·sign(z1 − v0) + z2, z1' = v1
        z2' = −1.1·L·sign(z2 − v1)

    so that ``(z0, z1, z2) → (f, f', f'')`` in finite time (exactly, without noise,
    in continuous time). Returns the new ``(z0, z1, z2)``.
    """
    v0 = -3.0 * lipschitz ** (1.0 / 3.0) * sig(z0 - f, 2.0 / 3.0) + z1
    v1 = -1.5 * math.sqrt(lipschitz) * sig_half(z1 - v0) + z2
    v2 = -1.1 * lipschitz * sign(z2 - v1)
    return z0 + h * v0, z1 + h * v1, z2 + h * v2


@inlined
def linear_step(
    z0: float, z1: float, z2: float, f: float, omega: float, h: float
) -> tuple[float, float, float]:
    """One Euler step of a linear third-order tracking differentiator.

    ``z0' = z1 + 3ω(f − z0)``, ``z1' = z2 + 3ω²(f − z0)``, ``z2' = ω³(f − z0)``:
    error poles at ``s = −ω`` (triple), so ``(z1, z2)`` track ``(f', f'')`` with
    a lag of about ``3/ω`` seconds. Returns the new ``(z0, z1, z2)``.
    """
    e = f - z0
    return (
        z0 + h * (z1 + 3.0 * omega * e),
        z1 + h * (z2 + 3.0 * omega * omega * e),
        z2 + h * (omega * omega * omega * e),
    )


@inlined
def differentiate(
    z0: float, z1: float, z2: float, f: float, source: int, lipschitz: float, omega: float, h: float
) -> tuple[float, float, float]:
    """Advance the selected derivative source of a desired angle by one step.

    Returns the new state ``(z0, z1, z2)``; ``z1``, ``z2`` are the estimates of
    f' and f'' used as the feed-forward of (32) (both 0 for ``DERIV_NONE``).
    """
    if source == DERIV_LEVANT:
        return levant_step(z0, z1, z2, f, lipschitz, h)
    return differentiate_without_levant(z0, z1, z2, f, source, lipschitz, omega, h)


@inlined
def differentiate_without_levant(
    z0: float, z1: float, z2: float, f: float, source: int, lipschitz: float, omega: float, h: float
) -> tuple[float, float, float]:
    """:func:`differentiate` for a source other than Levant's (``lipschitz`` unused),
    for the world kernel's copies that never run it: they then do not compile
    Levant's differentiator and its power (about 0.7 s of a first compile)."""
    if source == DERIV_LINEAR:
        return linear_step(z0, z1, z2, f, omega, h)
    return z0, 0.0, 0.0
