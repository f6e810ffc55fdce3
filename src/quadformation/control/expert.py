"""The paper's controller as a batched policy over local observations.

Position loop (acceleration and thrust_torque modes), per agent i and axis::

    (23)  u_i = −Σ_j a_ij [k_p sig^{α1}(p_i − p_j − Δ_ij) + k_d sig^{α2}(v_i − v_j)]
                − b_i [k_p sig^{α1}(p_i − χ_d − Δ_i + Δ̄) + k_d sig^{α2}(v_i − χ̇_d)]
                + χ̈_d − δ̂_i
    (20)  finite-time observer of δ_i on v̇_i = ū_i + δ_i, Euler-discretised at
          the control period. It is fed the realised control ū_i of the last
          period (the observation's ``realised_control``, (10) averaged over the
          period), not the command u_i: the attitude loop realises u_i only
          approximately, and with u_i the observer would count that tracking
          error u_i − ū_i as part of δ_i. Its sign has an optional boundary layer
          (``Gains.position_observer_layer``; 0, the printed sign, in every preset).

Attitude loop (thrust_torque mode only; in acceleration mode the world runs it
at the physics rate): (26) → T_d, Φ_d; derivative source; (30) and (32).

Everything is read from the observation vector (``observation.ObsLayout``), so
the policy is distributed by construction: agent i's action depends only on its
own row.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import _obs_layout as L
from .. import _packed as P
from .._compile import calls_helpers
from .._types import Float32Array
from . import laws
from .gains import Gains

# Per-row controller state (slots ``_packed.EX_*``): [v̂ (3), δ̂ (3), v_prev (3),
# ω̂ (3), d̂' (3), ω_prev (3), z (9: differentiator), initialised (1)]
EXPERT_STATE_DIM = P.EXPERT_STATE_DIM


@calls_helpers
def _expert_kernel(
    obs,
    state,
    pos_gains,
    att_gains,
    nominal,
    tc,
    mode_tt,
    K,
    prev_at,
    neigh_at,
    offset,
    scale,
    out,
    clipped,
):
    k_p, k_d = pos_gains[P.PG_K_P], pos_gains[P.PG_K_D]
    a1, a2 = pos_gains[P.PG_ALPHA1], pos_gains[P.PG_ALPHA2]
    lam1, lam2 = pos_gains[P.PG_LAMBDA1], pos_gains[P.PG_LAMBDA2]
    layer = pos_gains[P.PG_LAYER]
    use_pobs = pos_gains[P.PG_OBSERVER] > 0.5
    normalise = pos_gains[P.PG_NORMALISE] > 0.5
    a_p, a_d = att_gains[P.AG_A_P], att_gains[P.AG_A_D]
    b1, b2 = att_gains[P.AG_BETA1], att_gains[P.AG_BETA2]
    rho1, rho2 = att_gains[P.AG_RHO1], att_gains[P.AG_RHO2]
    deriv = int(att_gains[P.AG_DERIVATIVE])
    lip, omega = att_gains[P.AG_LIPSCHITZ], att_gains[P.AG_BANDWIDTH]
    psi_d, use_aobs = att_gains[P.AG_PSI_D], att_gains[P.AG_OBSERVER] > 0.5
    head = laws.heading(psi_d, att_gains[P.AG_TILT], att_gains[P.AG_PITCH])
    m_nom, g = nominal[P.NOM_MASS], nominal[P.NOM_GRAVITY]
    u = np.zeros(3)
    ang_d = np.zeros(3)
    cmd = np.zeros(4)
    for r in range(obs.shape[0]):
        o = obs[r]
        st = state[r]
        first = st[P.EX_READY] == 0.0
        # (20): advance the position observer over the last period.
        for k in range(3):
            v = np.float64(o[L.OWN_VELOCITY + k])
            if first:
                st[P.EX_VEL_HAT + k] = v
                st[P.EX_DELTA_HAT + k] = 0.0
            else:
                st[P.EX_VEL_HAT + k], st[P.EX_DELTA_HAT + k] = laws.observer_step_layered(
                    st[P.EX_VEL_HAT + k],
                    st[P.EX_DELTA_HAT + k],
                    st[P.EX_PREV_VEL + k],
                    np.float64(o[L.REALISED_CONTROL + k]),
                    lam1,
                    lam2,
                    tc,
                    layer,
                )
            st[P.EX_PREV_VEL + k] = v
        # (23): distributed finite-time formation law.
        bi = np.float64(o[L.LEADER_WEIGHT])
        norm = 1.0
        if normalise:
            # Row-stochastic weights: a_ij/(d_i + b_i), b_i/(d_i + b_i).
            total = bi
            for s in range(K):
                base = neigh_at + L.SLOT * s
                if o[base + L.SLOT_MASK] > 0.5:
                    total += np.float64(o[base + L.SLOT_WEIGHT])
            if total > 0.0:
                norm = 1.0 / total
        for k in range(3):
            acc = np.float64(o[L.REFERENCE_ACCEL + k])
            for s in range(K):
                base = neigh_at + L.SLOT * s
                if o[base + L.SLOT_MASK] > 0.5:
                    w = norm * np.float64(o[base + L.SLOT_WEIGHT])
                    acc -= w * (
                        k_p * laws.sig(np.float64(o[base + L.SLOT_POSITION + k]), a1)
                        + k_d * laws.sig(np.float64(o[base + L.SLOT_VELOCITY + k]), a2)
                    )
            if bi > 0.0:
                acc -= (
                    norm
                    * bi
                    * (
                        k_p * laws.sig(np.float64(o[L.LEADER_ERROR + k]), a1)
                        + k_d * laws.sig(np.float64(o[L.LEADER_VELOCITY + k]), a2)
                    )
                )
            if use_pobs:
                acc -= st[P.EX_DELTA_HAT + k]
            u[k] = acc
        if not mode_tt:
            for k in range(3):
                cmd[k] = u[k]
        else:
            thrust, ang_d[0], ang_d[1] = laws.thrust_and_attitude(u[0], u[1], u[2], m_nom, g, head)
            ang_d[2] = psi_d
            cmd[0] = thrust
            for k in range(3):
                ang = np.float64(o[L.OWN_ATTITUDE + k])
                rate = np.float64(o[L.OWN_RATES + k])
                arm = nominal[P.NOM_MOMENT] if k == 2 else nominal[P.NOM_ARM]
                b_in = arm / nominal[P.NOM_J + k]
                # (30): advance the attitude observer over the last period with the
                # torque applied then (the previous action).
                wi, di, zi = P.EX_RATE_HAT + k, P.EX_DHAT + k, P.EX_DIFF + 3 * k
                if first:
                    st[wi] = rate
                    st[di] = 0.0
                    st[zi] = ang_d[k]
                else:
                    tau_prev = offset[1 + k] + scale[1 + k] * np.float64(o[prev_at + 1 + k])
                    st[wi], st[di] = laws.observer_step(
                        st[wi], st[di], st[P.EX_PREV_RATE + k], b_in * tau_prev, rho1, rho2, tc
                    )
                st[P.EX_PREV_RATE + k] = rate
                z0, z1, z2 = laws.differentiate(
                    st[zi], st[zi + 1], st[zi + 2], ang_d[k], deriv, lip, omega, tc
                )
                st[zi], st[zi + 1], st[zi + 2] = z0, z1, z2
                dhat = st[di] if use_aobs else 0.0
                alpha = laws.attitude_law(ang_d[k], z1, z2, ang, rate, dhat, a_p, a_d, b1, b2)
                cmd[1 + k] = nominal[P.NOM_J + k] / arm * alpha  # (32)
        st[P.EX_READY] = 1.0
        n_out = out.shape[1]
        clip = False
        for k in range(n_out):
            a = (cmd[k] - offset[k]) / scale[k]
            if a > 1.0:
                a = 1.0
                clip = True
            elif a < -1.0:
                a = -1.0
                clip = True
            out[r, k] = a
        clipped[r] = clip


class ExpertCore:
    """Array form of the expert: rows of observations in, normalised actions out.

    The policy saturates its own output at the action box (a real controller's
    actuator limit) and reports it in ``clipped`` after each call.
    """

    def __init__(
        self,
        gains: Gains,
        *,
        mode: str,
        layout: object,
        nominal: np.ndarray,  # nominal_parameters(): slots _packed.NOM_*
        control_period: float,
        offset: np.ndarray,
        scale: np.ndarray,
    ) -> None:
        self.gains = gains
        self._tt = mode == "thrust_torque"
        self._layout = layout
        self._pos = gains.position_array()
        self._att = gains.attitude_array()
        self._nominal = np.ascontiguousarray(nominal, dtype=np.float64)
        self._tc = float(control_period)
        self._offset = np.ascontiguousarray(offset, dtype=np.float64)
        self._scale = np.ascontiguousarray(scale, dtype=np.float64)
        self._state = np.zeros((0, EXPERT_STATE_DIM))
        self.clipped = np.zeros(0, dtype=bool)

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Forget observer and differentiator state (all rows, or the given ones)."""
        if rows is None:
            self._state = np.zeros((0, EXPERT_STATE_DIM))
        else:
            self._state[rows] = 0.0

    @property
    def delta_hat(self) -> np.ndarray:
        """Observer (20)'s δ̂ per row, (rows, 3) m/s²: its estimate after the last call."""
        return self._state[:, P.EX_DELTA_HAT : P.EX_DELTA_HAT + 3]

    @property
    def dprime_hat(self) -> np.ndarray:
        """Observer (30)'s d̂' per row, (rows, 3) rad/s² (thrust_torque mode; zeros in
        the acceleration modes, where the world's inner loop holds it)."""
        return self._state[:, P.EX_DHAT : P.EX_DHAT + 3]

    def __call__(self, obs: Float32Array) -> Float32Array:
        """Actions (R, A) float32 for observations (R, size), float32 or float64 (kept
        in float64: the observers then integrate the values the env computed)."""
        dtype = np.float64 if np.asarray(obs).dtype == np.float64 else np.float32
        obs = np.ascontiguousarray(obs, dtype=dtype)
        rows = obs.shape[0]
        if self._state.shape[0] != rows:
            if self._state.shape[0] != 0:
                raise ValueError(
                    f"expert was driven with {self._state.shape[0]} rows and now gets {rows}; "
                    "call reset() between batch shapes"
                )
            self._state = np.zeros((rows, EXPERT_STATE_DIM))
            self.clipped = np.zeros(rows, dtype=bool)
        out = np.empty((rows, len(self._scale)), dtype=np.float32)
        lay = self._layout
        _expert_kernel(
            obs,
            self._state,
            self._pos,
            self._att,
            self._nominal,
            self._tc,
            self._tt,
            lay.max_in_degree,
            lay.prev_action,
            lay.neighbours,  # type: ignore[attr-defined]
            self._offset,
            self._scale,
            out,
            self.clipped,
        )
        return out


def nominal_parameters(scenario: Any) -> np.ndarray:
    """The nominal parameters the expert knows, packed (slots ``_packed.NOM_*``): m°, g,
    J°1..3, l°, c°."""
    v = scenario.vehicle
    out = np.empty(P.N_NOMINAL)
    out[P.NOM_MASS], out[P.NOM_GRAVITY] = v.mass, v.gravity
    out[P.NOM_J : P.NOM_J + 3] = v.inertia
    out[P.NOM_ARM], out[P.NOM_MOMENT] = v.arm_length, v.moment_factor
    return out


def make_expert(core: Any, gains: Gains | None = None) -> ExpertCore:
    """The expert for a core's scenario, action mode, layout and action scaling.

    ``core`` is a ``task.core.FormationCore`` (read for its ``scenario``, ``mode``,
    ``layout`` and ``actions``; control does not import the env layer)."""
    g = gains or core.scenario.gains
    return ExpertCore(
        g,
        mode=core.mode,
        layout=core.layout,
        nominal=nominal_parameters(core.scenario),
        control_period=core.scenario.time.control_period,
        offset=core.actions.offset,
        scale=core.actions.scale,
    )
