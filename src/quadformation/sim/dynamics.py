"""Quadrotor rigid-body dynamics of the paper, (2) and (3), and their integrators.

One implementation of each equation, compiled with numba, on scalars (tuples
of floats) so that the caller's loop over agents can be vectorised; the
trigonometry is ``_vmath``'s. The per-agent state is ``[p, v, Φ, Φ̇]`` (see
``_types``). Inputs are the total thrust ``T`` (N) and the three rotational
inputs ``τ`` (N, N, N·m/m: the paper's "rotational forces", multiplied by the
arm length ``l`` for roll/pitch and by the force-to-moment factor ``c`` for yaw).

(2)  p̈ = T/m·(cφ sθ cψ + sφ sψ) + δ_p
     q̈ = T/m·(cφ sθ sψ − sφ cψ) + δ_q
     r̈ = T/m·cφ cθ − g + δ_r
(3)  φ̈ = l·τ1/J1 + d_φ,  θ̈ = l·τ2/J2 + d_θ,  ψ̈ = c·τ3/J3 + d_ψ

Here the attitude disturbance ``d`` enters as an angular acceleration (rad/s²);
a disturbance given as a torque (N·m) is divided by ``J`` before it reaches
these functions (``disturbances.ATTITUDE_UNITS``).
"""

from __future__ import annotations

import numpy as np

from .. import _vmath as vm
from .._compile import calls_helpers, inlined
from .._types import (
    N_PARAMS,
    P_ARM,
    P_J,
    P_MASS,
    P_MOMENT,
    STATE_DIM,
    FloatArray,
)

# Scalar tuples the compiled functions pass around (numba keeps them in registers).
State = tuple[float, ...]  # the 12 state scalars [p, v, Φ, Φ̇]
Vec3 = tuple[float, float, float]
Dist = tuple[float, float, float, float, float, float]  # (δ_p, δ_q, δ_r, d_φ, d_θ, d_ψ)
Trig3 = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]  # (sin, cos) × 3

RK4 = 0
SEMI_IMPLICIT_EULER = 1
INTEGRATORS = {"rk4": RK4, "semi_implicit_euler": SEMI_IMPLICIT_EULER}


@inlined
def _axis(
    sc_phi: tuple[float, float], sc_theta: tuple[float, float], sc_psi: tuple[float, float]
) -> Vec3:
    """The thrust axis of (2) from the (sin, cos) pairs of φ, θ, ψ."""
    sf, cf = sc_phi
    st, ct = sc_theta
    sp, cp = sc_psi
    return cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct


@inlined
def thrust_direction(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """Unit thrust axis in the world frame for Euler angles (φ, θ, ψ), from (2)."""
    return _axis(vm.sincos(phi), vm.sincos(theta), vm.sincos(psi))


@inlined
def stage_turns(y: State, wu: Vec3, d0: Dist, d_mid: Dist, h: float) -> Vec3:
    """A bound on how far RK4's later stages of :func:`substep` turn each Euler angle
    from ``y``'s; where all three are at most ``_vmath.SMALL_TURN``,
    ``substep(..., near=True)`` applies.

    The stage angles are Φ + (h/2)·Φ̇, Φ + (h/2)·(Φ̇ + (h/2)·α₁) and
    Φ + h·(Φ̇ + (h/2)·α₂), with α = wu + d the angular acceleration at t and
    t + h/2 (wu is held), so each turn is at most h·|Φ̇| + (h²/2)·(|wu| + max|d|).
    NaN or inf in gives NaN or inf out."""
    return (
        h * abs(y[9]) + 0.5 * h * h * (abs(wu[0]) + max(abs(d0[3]), abs(d_mid[3]))),
        h * abs(y[10]) + 0.5 * h * h * (abs(wu[1]) + max(abs(d0[4]), abs(d_mid[4]))),
        h * abs(y[11]) + 0.5 * h * h * (abs(wu[2]) + max(abs(d0[5]), abs(d_mid[5]))),
    )


@inlined
def derivative(y: State, axis: Vec3, a: float, wu: Vec3, d: Dist, g: float) -> State:
    """``ẏ`` of one agent: (2) and (3).

    ``y`` the 12 state scalars, ``axis`` the thrust direction of ``y``'s attitude
    (:func:`thrust_direction`), ``a = T/m`` with the true mass, ``wu`` the
    commanded angular accelerations ``(l·τ1/J1, l·τ2/J2, c·τ3/J3)`` with the true
    parameters, ``d = (δ_p, δ_q, δ_r, d_φ, d_θ, d_ψ)`` in m/s² and rad/s².
    """
    return (
        y[3],
        y[4],
        y[5],
        a * axis[0] + d[0],
        a * axis[1] + d[1],
        a * axis[2] - g + d[2],
        y[9],
        y[10],
        y[11],
        wu[0] + d[3],
        wu[1] + d[4],
        wu[2] + d[5],
    )


@inlined
def _axpy(y: State, c: float, k: State) -> State:
    """``y + c·k``, elementwise over the 12 state scalars."""
    return (
        y[0] + c * k[0],
        y[1] + c * k[1],
        y[2] + c * k[2],
        y[3] + c * k[3],
        y[4] + c * k[4],
        y[5] + c * k[5],
        y[6] + c * k[6],
        y[7] + c * k[7],
        y[8] + c * k[8],
        y[9] + c * k[9],
        y[10] + c * k[10],
        y[11] + c * k[11],
    )


@inlined
def _derivative_at(
    y: State, a: float, wu: Vec3, d: Dist, g: float, y0: State, sc0: Trig3, near: bool
) -> State:
    """:func:`derivative` at an RK4 stage ``y`` of the substep from ``y0``, whose angles'
    (sin, cos) pairs are ``sc0``. ``near``: the stage's trigonometry by
    ``_vmath.turned`` from ``sc0``, else by ``sincos`` of the stage's own. The
    turn ``y − y0`` is exact where the two angles are within a factor 2 of each
    other (Sterbenz), as near as always, and otherwise off by at most half an
    ulp of itself."""
    if near:
        axis = _axis(
            vm.turned(sc0[0], y[6] - y0[6]),
            vm.turned(sc0[1], y[7] - y0[7]),
            vm.turned(sc0[2], y[8] - y0[8]),
        )
    else:
        axis = thrust_direction(y[6], y[7], y[8])
    return derivative(y, axis, a, wu, d, g)


@inlined
def substep(
    y: State,
    axis: Vec3,
    a: float,
    wu: Vec3,
    d0: Dist,
    d_mid: Dist,
    d_end: Dist,
    g: float,
    h: float,
    integrator: int,
    near: bool,
) -> State:
    """One agent's state after ``h`` seconds with the inputs held; returns the new 12 scalars.

    ``axis`` is the thrust direction of ``y`` (the caller has it already); ``a``
    and ``wu`` as in :func:`derivative`. ``d0``, ``d_mid``, ``d_end`` are the
    disturbances at t, t + h/2 and t + h, the RK4 stage times (semi-implicit
    Euler uses ``d0`` only). ``near``: the caller has checked :func:`stage_turns`,
    and RK4's later stages take their sines and cosines by ``_vmath.turned`` from
    ``y``'s (the same to 2.3e-16, nine full ``sincos`` fewer). Pure arithmetic on
    scalars, so a loop over agents calling it can be vectorised.
    """
    k1 = derivative(y, axis, a, wu, d0, g)
    if integrator == SEMI_IMPLICIT_EULER:
        # Velocities first, then positions with the new velocities (symplectic Euler).
        v0, v1, v2 = y[3] + h * k1[3], y[4] + h * k1[4], y[5] + h * k1[5]
        w0, w1, w2 = y[9] + h * k1[9], y[10] + h * k1[10], y[11] + h * k1[11]
        return (
            y[0] + h * v0,
            y[1] + h * v1,
            y[2] + h * v2,
            v0,
            v1,
            v2,
            y[6] + h * w0,
            y[7] + h * w1,
            y[8] + h * w2,
            w0,
            w1,
            w2,
        )
    # The start's sines and cosines, once for the three stages (unused, and dropped
    # by LLVM, where near is False; shared with the caller's ``axis`` where True).
    sc0 = (vm.sincos(y[6]), vm.sincos(y[7]), vm.sincos(y[8]))
    k2 = _derivative_at(_axpy(y, 0.5 * h, k1), a, wu, d_mid, g, y, sc0, near)
    k3 = _derivative_at(_axpy(y, 0.5 * h, k2), a, wu, d_mid, g, y, sc0, near)
    k4 = _derivative_at(_axpy(y, h, k3), a, wu, d_end, g, y, sc0, near)
    y = _axpy(y, h / 6.0, k1)
    y = _axpy(y, h / 3.0, k2)
    y = _axpy(y, h / 3.0, k3)
    return _axpy(y, h / 6.0, k4)


_NO_DIST = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@calls_helpers
def _integrate_open_loop(
    x: FloatArray,
    thrust: FloatArray,
    tau: FloatArray,
    params: FloatArray,
    g: float,
    h: float,
    n_steps: int,
    integrator: int,
) -> None:
    for b in range(x.shape[0]):
        for i in range(x.shape[1]):
            prm = params[b, i]
            a = thrust[b, i] / prm[P_MASS]
            wu = (
                prm[P_ARM] * tau[b, i, 0] / prm[P_J],
                prm[P_ARM] * tau[b, i, 1] / prm[P_J + 1],
                prm[P_MOMENT] * tau[b, i, 2] / prm[P_J + 2],
            )
            r = x[b, i]
            y = (r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9], r[10], r[11])
            for _ in range(n_steps):
                axis = thrust_direction(y[6], y[7], y[8])
                y = substep(y, axis, a, wu, _NO_DIST, _NO_DIST, _NO_DIST, g, h, integrator, False)
            for k in range(STATE_DIM):
                r[k] = y[k]


def integrate_open_loop(
    state: FloatArray,
    thrust: FloatArray,
    torque: FloatArray,
    params: FloatArray,
    *,
    gravity: float,
    step: float,
    n_steps: int,
    integrator: str = "rk4",
) -> FloatArray:
    """Integrate (2)-(3) with constant inputs and no disturbance; returns a new state.

    Args:
        state: (B, n, 12) initial state.
        thrust: (B, n) total thrust, N.
        torque: (B, n, 3) rotational inputs τ.
        params: (B, n, N_PARAMS) parameter table (``_types.P_*`` columns).
        gravity: g, m/s².
        step: integration step h, s.
        n_steps: number of steps.
        integrator: ``"rk4"`` or ``"semi_implicit_euler"``.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator={integrator!r} is not one of {sorted(INTEGRATORS)}")
    x = np.array(state, dtype=np.float64, copy=True)
    if x.ndim != 3 or x.shape[-1] != STATE_DIM:
        raise ValueError(f"state has shape {x.shape}; expected (B, n, {STATE_DIM})")
    prm = np.ascontiguousarray(params, dtype=np.float64)
    if prm.shape != (*x.shape[:2], N_PARAMS):
        raise ValueError(f"params has shape {prm.shape}; expected {(*x.shape[:2], N_PARAMS)}")
    _integrate_open_loop(
        x,
        np.ascontiguousarray(thrust, dtype=np.float64),
        np.ascontiguousarray(torque, dtype=np.float64),
        prm,
        float(gravity),
        float(step),
        int(n_steps),
        INTEGRATORS[integrator],
    )
    return x
