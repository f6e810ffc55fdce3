"""The batched world: reset, step, errors. No RL library in here.

A :class:`WorldState` holds every array of a batch of ``B`` teams of ``n``
quadrotors, (B, n, ...). :func:`step` advances it in place by one control
period: the command is held (zero-order hold) while the plant is sub-stepped
at the physics step. Three ways of applying a command (``MODES``):

* ``"acceleration"``: the command is each agent's virtual control ``u`` of (10),
  m/s². The project's attitude loop runs at the physics rate: (26) gives T_d
  and Φ_d, the Φ_d derivatives come from the configured source, (32) gives τ
  with the lumped-disturbance observer (30).
* ``"acceleration_ideal"``: the thrust vector of (26) is realised exactly
  (attitude set to Φ_d, the setting of Theorem 11's proof).
* ``"thrust_torque"``: the command is ``(T, τ1, τ2, τ3)`` applied directly.

The step is one compiled kernel (numba) over (batch, agent, substep) calling
the single implementation of each equation in ``dynamics`` and
``control.laws``; a parallel build of the same kernel serves large batches.
"""

from __future__ import annotations

import math
import types
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from . import dynamics
from ._types import (
    N_PARAMS,
    P_ARM,
    P_ARM_NOM,
    P_J,
    P_J_NOM,
    P_MASS,
    P_MASS_NOM,
    P_MOMENT,
    P_MOMENT_NOM,
    STATE_DIM,
    FloatArray,
)
from .control import laws
from .disturbances import ChannelArrays, channel_value
from .scenario import Scenario

MODE_ACCEL = 0
MODE_ACCEL_IDEAL = 1
MODE_THRUST_TORQUE = 2
MODES = {
    "acceleration": MODE_ACCEL,
    "acceleration_ideal": MODE_ACCEL_IDEAL,
    "thrust_torque": MODE_THRUST_TORQUE,
}
COMMAND_DIM = {MODE_ACCEL: 3, MODE_ACCEL_IDEAL: 3, MODE_THRUST_TORQUE: 4}

# Inner-loop state per agent: [ω̂ (3), d̂' (3), differentiator z (3 axes × 3), initialised].
CTRL_DIM = 16
# Batches at least this large use the multi-threaded build of the step kernel.
PARALLEL_BATCH = 64


@dataclass(eq=False)
class WorldState:
    """All mutable arrays of a batch. Shapes use B envs and n agents.

    Attributes:
        x: (B, n, 12) plant state [p (m), v (m/s), Φ (rad), Φ̇ (rad/s)].
        t: (B,) time since reset, s.
        ctrl: (B, n, CTRL_DIM) inner attitude loop state (observer, differentiator).
        params: (B, n, N_PARAMS) true and nominal parameters (``_types.P_*``).
        pos_dist, att_dist: disturbance channels (δ in m/s²; d in the scenario's unit).
        u_real: (B, n, 3) realised virtual control (10) averaged over the last
            control period, computed with nominal mass (what the agent knows).
        lumped_position: (B, n, 3) true lumped position disturbance at the end of
            the last period: δ + T(1/m − 1/m°)·n̂ (what observer (20) estimates).
        lumped_attitude: (B, n, 3) true lumped attitude disturbance d' of (29)
            at the last substep (what observer (30) estimates).
        applied: (B, n, 4) thrust (N) and τ applied in the last substep.
        peak: (B, n, 2) max thrust and max |τ|∞ over the last period.
        saturated: (B, n) whether a limit clipped the command in the last period.
        steps: (B,) control periods since reset.
    """

    x: FloatArray
    t: FloatArray
    ctrl: FloatArray
    params: FloatArray
    pos_dist: ChannelArrays
    att_dist: ChannelArrays
    u_real: FloatArray
    lumped_position: FloatArray
    lumped_attitude: FloatArray
    applied: FloatArray
    peak: FloatArray
    saturated: np.ndarray
    steps: np.ndarray

    @property
    def batch(self) -> int:
        return self.x.shape[0]

    @property
    def n_agents(self) -> int:
        return self.x.shape[1]


def _draw_params(scenario: Scenario, rngs: Sequence[np.random.Generator]) -> FloatArray:
    v = scenario.vehicle
    n = scenario.n_agents
    batch = len(rngs)
    prm = np.empty((batch, n, N_PARAMS))

    def rel(rng_range: tuple[float, float], shape: tuple[int, ...]) -> FloatArray:
        lo, hi = rng_range
        if lo == hi:
            return np.full((batch, *shape), 1.0 + lo)
        return 1.0 + np.stack([rng.uniform(lo, hi, size=shape) for rng in rngs])

    prm[..., P_MASS_NOM] = v.mass
    prm[..., P_J_NOM : P_J_NOM + 3] = v.inertia
    prm[..., P_ARM_NOM] = v.arm_length
    prm[..., P_MOMENT_NOM] = v.moment_factor
    prm[..., P_MASS] = v.mass * (1.0 + v.mass_error) * rel(v.randomize_mass, (n,))
    true_j = np.asarray(v.inertia) + np.asarray(v.inertia_error)
    prm[..., P_J : P_J + 3] = true_j * rel(v.randomize_inertia, (n, 1))
    prm[..., P_ARM] = v.arm_length * rel(v.randomize_arm_length, (n,))
    prm[..., P_MOMENT] = v.moment_factor * rel(v.randomize_moment_factor, (n,))
    return prm


def _initial_state(scenario: Scenario, rngs: Sequence[np.random.Generator]) -> FloatArray:
    n = scenario.n_agents
    x = np.zeros((len(rngs), n, STATE_DIM))
    ini = scenario.initial
    if ini.positions is not None:
        x[..., 0:3] = np.asarray(ini.positions)
    else:
        lo, hi = (np.asarray(r) for r in ini.region)  # type: ignore[union-attr]
        for b, rng in enumerate(rngs):
            x[b, :, 0:3] = rng.uniform(lo, hi, size=(n, 3))
    if ini.attitudes is not None:
        x[..., 6:9] = np.asarray(ini.attitudes)
    return x


def generators(seed: int | None, batch: int) -> list[np.random.Generator]:
    """One generator per env: env k is seeded ``seed + k`` (SB3's convention), so env k
    of a batch reproduces a single env reset with ``seed + k``."""
    if seed is None:
        return [np.random.default_rng() for _ in range(batch)]
    return [np.random.default_rng(seed + k) for k in range(batch)]


def reset(
    scenario: Scenario, rngs: np.random.Generator | Sequence[np.random.Generator]
) -> WorldState:
    """A fresh batch at t = 0, one env per generator in ``rngs``.

    Each env draws only from its own generator, in a fixed order (parameters,
    initial positions, position disturbances, attitude disturbances), so an env
    is reproduced by its generator alone, whatever batch it sits in.
    """
    if isinstance(rngs, np.random.Generator):
        rngs = [rngs]
    batch = len(rngs)
    n = scenario.n_agents
    params = _draw_params(scenario, rngs)
    x = _initial_state(scenario, rngs)
    pos = scenario.position_disturbance.compile(n, rngs)
    att = scenario.attitude_disturbance.compile(n, rngs)
    state = WorldState(
        x=x,
        t=np.zeros(batch),
        ctrl=np.zeros((batch, n, CTRL_DIM)),
        params=params,
        pos_dist=pos,
        att_dist=att,
        u_real=np.zeros((batch, n, 3)),
        lumped_position=np.zeros((batch, n, 3)),
        lumped_attitude=np.zeros((batch, n, 3)),
        applied=np.zeros((batch, n, 4)),
        peak=np.zeros((batch, n, 2)),
        saturated=np.zeros((batch, n), dtype=bool),
        steps=np.zeros(batch, dtype=np.int64),
    )
    state.lumped_position[:] = pos.value(state.t)
    return state


def reset_rows(
    state: WorldState,
    scenario: Scenario,
    rows: np.ndarray,
    rngs: Sequence[np.random.Generator],
) -> None:
    """Reset the envs ``rows`` in place, env r drawing from ``rngs[r]`` as :func:`reset` would.

    Used by vector envs for auto-reset.
    """
    fresh = reset(scenario, [rngs[r] for r in rows])
    state.x[rows] = fresh.x
    state.t[rows] = 0.0
    state.ctrl[rows] = 0.0
    state.params[rows] = fresh.params
    state.pos_dist.reset_rows(rows, fresh.pos_dist)
    state.att_dist.reset_rows(rows, fresh.att_dist)
    for name in ("u_real", "lumped_position", "lumped_attitude", "applied", "peak", "saturated"):
        getattr(state, name)[rows] = getattr(fresh, name)
    state.steps[rows] = 0


def limits_array(scenario: Scenario) -> FloatArray:
    """[T_min, T_max, τ1max, τ2max, τ3max, enforce] for the kernel."""
    a = scenario.actuator
    return np.array([a.thrust_min, scenario.thrust_max, *a.torque_max, 1.0 if a.enforce else 0.0])


def _kernel(
    x,
    t,
    ctrl,
    cmd,
    mode,
    params,
    g,
    h,
    n_sub,
    integrator,
    att_torque,
    pb,
    ps,
    pt,
    ab,
    as_,
    at,
    gains,
    limits,
    u_real,
    lumped_pos,
    lumped_att,
    applied,
    peak,
    saturated,
):
    nb, na = x.shape[0], x.shape[1]
    a_p, a_d, beta1, beta2 = gains[0], gains[1], gains[2], gains[3]
    rho1, rho2, deriv = gains[4], gains[5], int(gains[6])
    lip, omega, psi_d, use_obs = gains[7], gains[8], gains[9], gains[10] > 0.5
    tilt_max = gains[11]
    t_min, t_max, enforce = limits[0], limits[1], limits[5] > 0.5
    for b in prange(nb):
        scratch = np.zeros((6, STATE_DIM))
        tau = np.zeros(3)
        ang_d = np.zeros(3)
        for i in range(na):
            y = x[b, i]
            prm = params[b, i]
            c = ctrl[b, i]
            m_nom = prm[P_MASS_NOM]
            sat = False
            acc_u = np.zeros(3)
            peak_t = 0.0
            peak_tau = 0.0
            thrust = 0.0
            if mode != MODE_THRUST_TORQUE:
                thrust, ang_d[0], ang_d[1] = laws.thrust_and_attitude(
                    cmd[b, i, 0], cmd[b, i, 1], cmd[b, i, 2], m_nom, g, psi_d, tilt_max
                )
                ang_d[2] = psi_d
            else:
                thrust = cmd[b, i, 0]
            if enforce and (thrust < t_min or thrust > t_max):
                thrust = min(t_max, max(t_min, thrust))
                sat = True
            for s in range(n_sub):
                ts = t[b] + s * h
                if mode == MODE_ACCEL_IDEAL:
                    for k in range(3):
                        y[6 + k] = ang_d[k]
                        y[9 + k] = 0.0
                        tau[k] = 0.0
                elif mode == MODE_ACCEL:
                    if c[15] == 0.0:  # first sample: start differentiators at Φ_d
                        for k in range(3):
                            c[6 + 3 * k] = ang_d[k]
                            c[0 + k] = y[9 + k]
                        c[15] = 1.0
                    for k in range(3):
                        z0, z1, z2 = laws.differentiate(
                            c[6 + 3 * k], c[7 + 3 * k], c[8 + 3 * k], ang_d[k], deriv, lip, omega, h
                        )
                        c[6 + 3 * k], c[7 + 3 * k], c[8 + 3 * k] = z0, z1, z2
                        dhat = c[3 + k] if use_obs else 0.0
                        alpha = laws.attitude_law(
                            ang_d[k], z1, z2, y[6 + k], y[9 + k], dhat, a_p, a_d, beta1, beta2
                        )
                        arm = prm[P_MOMENT_NOM] if k == 2 else prm[P_ARM_NOM]
                        tau[k] = prm[P_J_NOM + k] / arm * alpha  # (32)
                else:
                    for k in range(3):
                        tau[k] = cmd[b, i, 1 + k]
                if enforce:
                    for k in range(3):
                        lim = limits[2 + k]
                        if tau[k] > lim or tau[k] < -lim:
                            tau[k] = min(lim, max(-lim, tau[k]))
                            sat = True
                if mode == MODE_ACCEL:  # (30) with the torque actually applied
                    for k in range(3):
                        arm = prm[P_MOMENT_NOM] if k == 2 else prm[P_ARM_NOM]
                        c[k], c[3 + k] = laws.observer_step(
                            c[k],
                            c[3 + k],
                            y[9 + k],
                            arm / prm[P_J_NOM + k] * tau[k],
                            rho1,
                            rho2,
                            h,
                        )
                ex, ey, ez = dynamics.thrust_direction(y[6], y[7], y[8])
                a_nom = thrust / m_nom
                acc_u[0] += a_nom * ex
                acc_u[1] += a_nom * ey
                acc_u[2] += a_nom * ez - g
                peak_t = max(peak_t, thrust)
                for k in range(3):
                    peak_tau = max(peak_tau, abs(tau[k]))
                dynamics.substep(
                    y,
                    thrust,
                    tau,
                    prm,
                    g,
                    ts,
                    h,
                    integrator,
                    b,
                    i,
                    att_torque,
                    pb,
                    ps,
                    pt,
                    ab,
                    as_,
                    at,
                    scratch,
                )
                if mode == MODE_ACCEL_IDEAL:
                    for k in range(3):
                        y[6 + k] = ang_d[k]
                        y[9 + k] = 0.0
            t_end = t[b] + n_sub * h
            ex, ey, ez = dynamics.thrust_direction(y[6], y[7], y[8])
            mass_gap = thrust * (1.0 / prm[P_MASS] - 1.0 / m_nom)
            e = (ex, ey, ez)
            for k in range(3):
                u_real[b, i, k] = acc_u[k] / n_sub
                lumped_pos[b, i, k] = channel_value(pb, ps, pt, b, i, k, t_end) + mass_gap * e[k]
                arm_t = prm[P_MOMENT] if k == 2 else prm[P_ARM]
                arm_n = prm[P_MOMENT_NOM] if k == 2 else prm[P_ARM_NOM]
                d = channel_value(ab, as_, at, b, i, k, t_end - h)
                if att_torque:
                    d = d / prm[P_J + k]
                # (29): d' = (l/J − l°/J°)·τ + d (d as angular acceleration)
                lumped_att[b, i, k] = (arm_t / prm[P_J + k] - arm_n / prm[P_J_NOM + k]) * tau[k] + d
                applied[b, i, 1 + k] = tau[k]
            applied[b, i, 0] = thrust
            peak[b, i, 0] = peak_t
            peak[b, i, 1] = peak_tau
            saturated[b, i] = sat
        t[b] += n_sub * h


def _renamed(fn: types.FunctionType, name: str) -> types.FunctionType:
    """The same function under another name.

    numba names a cache file after a function's qualified name and first line,
    not its compile flags: two dispatchers of one function would share (and
    overwrite) one cache entry, so the serial build could load as the threaded
    one and the reverse.
    """
    copy = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = name
    return copy


_kernel_serial = njit(cache=True)(_kernel)
_kernel_parallel = njit(cache=True, parallel=True)(_renamed(_kernel, "_kernel_parallel"))


def step(
    state: WorldState,
    scenario: Scenario,
    command: FloatArray,
    *,
    mode: str = "acceleration",
    gains: FloatArray | None = None,
    limits: FloatArray | None = None,
    rngs: Sequence[np.random.Generator] | None = None,
) -> None:
    """Advance ``state`` in place by one control period under ``command``.

    Args:
        command: (B, n, 3) virtual control u (m/s²) for the acceleration modes,
            (B, n, 4) ``(T [N], τ1, τ2, τ3)`` for ``"thrust_torque"``. Float64.
        mode: one of ``MODES``.
        gains: packed attitude gains (``Gains.attitude_array()``); default: the
            scenario's.
        limits: packed actuator limits (:func:`limits_array`); default: the scenario's.
        rngs: one generator per env advancing the gust processes (needed only if
            the scenario has gusts).
    """
    m = MODES[mode]
    tc = scenario.time
    if gains is None:
        gains = scenario.gains.attitude_array()
    if limits is None:
        limits = limits_array(scenario)
    if rngs is not None:
        state.pos_dist.advance_gusts(tc.control_period, rngs)
        state.att_dist.advance_gusts(tc.control_period, rngs)
    kernel = _kernel_parallel if state.batch >= PARALLEL_BATCH else _kernel_serial
    pd, ad = state.pos_dist, state.att_dist
    kernel(
        state.x,
        state.t,
        state.ctrl,
        command,
        m,
        state.params,
        scenario.vehicle.gravity,
        tc.physics_step,
        tc.substeps,
        dynamics.INTEGRATORS[tc.integrator],
        scenario.attitude_unit == "torque",
        pd.bias,
        pd.sinusoids,
        pd.steps,
        ad.bias,
        ad.sinusoids,
        ad.steps,
        gains,
        limits,
        state.u_real,
        state.lumped_position,
        state.lumped_attitude,
        state.applied,
        state.peak,
        state.saturated,
    )
    state.steps += 1


@njit(cache=True)
def _errors_and_crash(
    x, pd, edges, offsets, tilt_limit, bound, ground, has_ground, e_f, e_c, reason
):  # pragma: no cover - compiled
    nb, na = x.shape[0], x.shape[1]
    for b in range(nb):
        acc = 0.0
        for e in range(edges.shape[0]):
            i, j = edges[e, 0], edges[e, 1]
            for k in range(3):
                d = (x[b, i, k] - offsets[i, k]) - (x[b, j, k] - offsets[j, k])
                acc += d * d
        e_f[b] = math.sqrt(acc)
        c = np.zeros(3)
        for i in range(na):
            for k in range(3):
                c[k] += x[b, i, k]
        sq = 0.0
        for k in range(3):
            d = c[k] / na - pd[b, k]
            sq += d * d
        e_c[b] = math.sqrt(sq)
        finite = True
        for i in range(na):
            for k in range(x.shape[2]):
                if not math.isfinite(x[b, i, k]):
                    finite = False
        if not finite:
            reason[b] = 1
            continue
        max_tilt, max_dist, min_z = 0.0, 0.0, math.inf
        for i in range(na):
            ct = math.cos(x[b, i, 6]) * math.cos(x[b, i, 7])
            max_tilt = max(max_tilt, math.acos(min(1.0, max(-1.0, ct))))
            dd = 0.0
            for k in range(3):
                dk = x[b, i, k] - pd[b, k]
                dd += dk * dk
            max_dist = max(max_dist, math.sqrt(dd))
            min_z = min(min_z, x[b, i, 2])
        if max_tilt > tilt_limit:
            reason[b] = 2
        elif max_dist > bound:
            reason[b] = 3
        elif has_ground and min_z < ground:
            reason[b] = 4
        else:
            reason[b] = 0


def assess(
    state: WorldState,
    scenario: Scenario,
    reference_position: FloatArray | None = None,
    edges: np.ndarray | None = None,
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Team errors and crash codes of every env in one compiled pass.

    Returns ``(E_f, E_c, reason)``, each (B,): E_f = sqrt(Σ over undirected edges
    i<j with a_ij > 0 or a_ji > 0 of ‖p_i − p_j − (Δ_i − Δ_j)‖²) and
    E_c = ‖mean_i p_i − χ_d(t)‖ (m); reason 0 (none), 1 (non-finite state),
    2 (tilt above ``termination.tilt_limit_deg``), 3 (farther than
    ``bound_radius`` from χ_d), 4 (below ``ground_height``). The O(n²)
    collision check is not done here. ``reference_position`` (B, 3) and
    ``edges`` (E, 2) may be passed to avoid recomputing them.
    """
    if reference_position is None:
        reference_position = scenario.reference(state.t)[0]
    if edges is None:
        edges = scenario.topology.edges()
    term = scenario.termination
    nb = state.batch
    e_f, e_c = np.empty(nb), np.empty(nb)
    reason = np.zeros(nb, dtype=np.int64)
    _errors_and_crash(
        state.x,
        np.ascontiguousarray(reference_position, dtype=np.float64),
        np.ascontiguousarray(edges, dtype=np.int64).reshape(-1, 2),
        np.ascontiguousarray(scenario.offsets, dtype=np.float64),
        float(np.deg2rad(term.tilt_limit_deg)),
        float(term.bound_radius),
        0.0 if term.ground_height is None else float(term.ground_height),
        term.ground_height is not None,
        e_f,
        e_c,
        reason,
    )
    return e_f, e_c, reason


def team_errors(state: WorldState, scenario: Scenario) -> tuple[FloatArray, FloatArray]:
    """Formation error E_f and centroid error E_c, each (B,), in metres (see :func:`assess`)."""
    e_f, e_c, _ = assess(state, scenario)
    return e_f, e_c


def tilt(state: WorldState) -> FloatArray:
    """Tilt of each thrust axis from vertical, (B, n), radians."""
    c = np.cos(state.x[..., 6]) * np.cos(state.x[..., 7])
    return np.arccos(np.clip(c, -1.0, 1.0))


def hover_command(scenario: Scenario, batch: int, mode: str) -> FloatArray:
    """The command that holds a nominal quadrotor level and still (zero u, or T = m°g)."""
    n = scenario.n_agents
    if MODES[mode] == MODE_THRUST_TORQUE:
        cmd = np.zeros((batch, n, 4))
        cmd[..., 0] = scenario.vehicle.hover_thrust
        return cmd
    return np.zeros((batch, n, 3))


__all__ = [
    "MODES",
    "WorldState",
    "hover_command",
    "limits_array",
    "reset",
    "reset_rows",
    "step",
    "team_errors",
    "tilt",
]
