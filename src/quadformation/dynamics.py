"""Quadrotor rigid-body dynamics of the paper, (2) and (3), and their integrators.

One implementation of each equation, compiled with numba and batched by the
caller over (batch, agent). The per-agent state is ``[p, v, Φ, Φ̇]`` (see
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

import math

import numpy as np
from numba import njit

from . import disturbances as dist
from ._types import (
    N_PARAMS,
    P_ARM,
    P_J,
    P_MASS,
    P_MOMENT,
    STATE_DIM,
    FloatArray,
)

RK4 = 0
SEMI_IMPLICIT_EULER = 1
INTEGRATORS = {"rk4": RK4, "semi_implicit_euler": SEMI_IMPLICIT_EULER}


@njit(cache=True, inline="always")
def thrust_direction(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """Unit thrust axis in the world frame for Euler angles (φ, θ, ψ), from (2)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct


@njit(cache=True, inline="always")
def derivative(
    y: FloatArray,
    thrust: float,
    tau: FloatArray,
    prm: FloatArray,
    g: float,
    dpos: FloatArray,
    datt: FloatArray,
    out: FloatArray,
) -> None:
    """Write ``ẏ`` of one agent into ``out``: (2) and (3).

    ``y`` (12,) state, ``tau`` (3,), ``prm`` (N_PARAMS,) the true parameters,
    ``dpos`` (3,) δ in m/s², ``datt`` (3,) d in rad/s².
    """
    ex, ey, ez = thrust_direction(y[6], y[7], y[8])
    a = thrust / prm[P_MASS]
    for k in range(3):
        out[k] = y[3 + k]
        out[6 + k] = y[9 + k]
    out[3] = a * ex + dpos[0]
    out[4] = a * ey + dpos[1]
    out[5] = a * ez - g + dpos[2]
    out[9] = prm[P_ARM] * tau[0] / prm[P_J] + datt[0]
    out[10] = prm[P_ARM] * tau[1] / prm[P_J + 1] + datt[1]
    out[11] = prm[P_MOMENT] * tau[2] / prm[P_J + 2] + datt[2]


@njit(cache=True, inline="always")
def _disturbances_at(
    t: float,
    b: int,
    i: int,
    prm: FloatArray,
    att_torque: bool,
    dpos_bias: FloatArray,
    dpos_sin: FloatArray,
    dpos_steps: FloatArray,
    datt_bias: FloatArray,
    datt_sin: FloatArray,
    datt_steps: FloatArray,
    dpos: FloatArray,
    datt: FloatArray,
) -> None:
    for k in range(3):
        dpos[k] = dist.channel_value(dpos_bias, dpos_sin, dpos_steps, b, i, k, t)
        d = dist.channel_value(datt_bias, datt_sin, datt_steps, b, i, k, t)
        datt[k] = d / prm[P_J + k] if att_torque else d


@njit(cache=True)
def substep(
    y: FloatArray,
    thrust: float,
    tau: FloatArray,
    prm: FloatArray,
    g: float,
    t: float,
    h: float,
    integrator: int,
    b: int,
    i: int,
    att_torque: bool,
    dpos_bias: FloatArray,
    dpos_sin: FloatArray,
    dpos_steps: FloatArray,
    datt_bias: FloatArray,
    datt_sin: FloatArray,
    datt_steps: FloatArray,
    scratch: FloatArray,
) -> None:
    """Advance one agent's state ``y`` in place by ``h`` seconds, inputs held.

    ``scratch`` is a (6, 12) work array. Disturbances are evaluated at each
    stage time (RK4: t, t + h/2, t + h).
    """
    k1, k2, k3, k4, tmp = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    dpos = scratch[5, 0:3]
    datt = scratch[5, 3:6]
    _disturbances_at(
        t,
        b,
        i,
        prm,
        att_torque,
        dpos_bias,
        dpos_sin,
        dpos_steps,
        datt_bias,
        datt_sin,
        datt_steps,
        dpos,
        datt,
    )
    derivative(y, thrust, tau, prm, g, dpos, datt, k1)
    if integrator == SEMI_IMPLICIT_EULER:
        # Velocities first, then positions with the new velocities (symplectic Euler).
        for k in range(3):
            y[3 + k] += h * k1[3 + k]
            y[9 + k] += h * k1[9 + k]
            y[k] += h * y[3 + k]
            y[6 + k] += h * y[9 + k]
        return
    for k in range(STATE_DIM):
        tmp[k] = y[k] + 0.5 * h * k1[k]
    _disturbances_at(
        t + 0.5 * h,
        b,
        i,
        prm,
        att_torque,
        dpos_bias,
        dpos_sin,
        dpos_steps,
        datt_bias,
        datt_sin,
        datt_steps,
        dpos,
        datt,
    )
    derivative(tmp, thrust, tau, prm, g, dpos, datt, k2)
    for k in range(STATE_DIM):
        tmp[k] = y[k] + 0.5 * h * k2[k]
    derivative(tmp, thrust, tau, prm, g, dpos, datt, k3)
    for k in range(STATE_DIM):
        tmp[k] = y[k] + h * k3[k]
    _disturbances_at(
        t + h,
        b,
        i,
        prm,
        att_torque,
        dpos_bias,
        dpos_sin,
        dpos_steps,
        datt_bias,
        datt_sin,
        datt_steps,
        dpos,
        datt,
    )
    derivative(tmp, thrust, tau, prm, g, dpos, datt, k4)
    for k in range(STATE_DIM):
        y[k] += h / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])


@njit(cache=True)
def _integrate_open_loop(
    x: FloatArray,
    thrust: FloatArray,
    tau: FloatArray,
    params: FloatArray,
    g: float,
    t0: float,
    h: float,
    n_steps: int,
    integrator: int,
) -> None:
    nb, na = x.shape[0], x.shape[1]
    zb = np.zeros((nb, na, 3))
    zs = np.zeros((nb, na, 0, 3, 3))
    zt = np.zeros((nb, na, 0, 4))
    scratch = np.zeros((6, STATE_DIM))
    for b in range(nb):
        for i in range(na):
            for s in range(n_steps):
                substep(
                    x[b, i],
                    thrust[b, i],
                    tau[b, i],
                    params[b, i],
                    g,
                    t0 + s * h,
                    h,
                    integrator,
                    b,
                    i,
                    False,
                    zb,
                    zs,
                    zt,
                    zb,
                    zs,
                    zt,
                    scratch,
                )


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
        0.0,
        float(step),
        int(n_steps),
        INTEGRATORS[integrator],
    )
    return x
