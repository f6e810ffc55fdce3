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

Adding a mode touches every place that branches on it: ``_modes.Mode`` (with
``MODES`` and ``COMMAND_DIM``); ``_pack`` (command → thrust and Φ_d), ``_torques``,
``_row_state``, ``_plant_rows`` and ``_unpack`` (each compiled per mode through
``_variant`` / ``step_kernel``); ``hover_command``; ``actions.ActionScale``
(the action box); ``task.core.world_mode`` (the env's action_mode and
inner_loop); the expert's output (``control.expert.ExpertCore``); ``rollout``'s
logs of the estimates; ``warmup`` (the kernels it compiles). ``docs/env.md``
documents each mode's action.

The step is one compiled kernel (numba) calling the single implementation of
each equation in ``dynamics`` and ``control.laws``. It works on blocks of
``BLOCK`` agent rows held field-major: per control period a block is packed
(command → thrust and Φ_d, the disturbance series started), advanced substep
by substep (the disturbances at the substep's RK4 stage times, then a loop
over its rows), and unpacked. The maths in that loop uses ``_vmath``'s
polynomial sin/cos and powers instead of C library calls. A threaded build of
the same kernel runs large batches as runs of consecutive blocks in parallel.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit, prange

from .. import _packed as P
from .. import _vmath as vm
from .._compile import PARALLEL_BATCH as PARALLEL_BATCH  # re-exported
from .._compile import inlined, prefer_wide_vectors, serial_and_threaded, specialised
from .._modes import COMMAND_DIM as COMMAND_DIM  # re-exported
from .._modes import MODE_ACCEL, MODE_ACCEL_IDEAL, MODE_THRUST_TORQUE
from .._modes import MODES as MODES  # re-exported
from .._types import (
    N_PARAMS,
    P_ARM,
    P_ARM_NOM,
    P_J,
    P_J_NOM,
    P_MASS,
    P_MASS_NOM,
    P_MOMENT,
    P_MOMENT_NOM,
    P_THRUST_CAP,
    STATE_DIM,
    FloatArray,
)
from ..control import laws
from ..scenario import Scenario
from ..task import metrics
from . import dynamics
from .disturbances import ChannelArrays, series_points, series_size, series_start

# Inner-loop state per agent (slots ``_packed.IL_*``): [ω̂ (3), d̂' (3),
# differentiator z (3 axes × 3), initialised].
CTRL_DIM = P.CTRL_DIM
# The kernel splits the blocks of a batch into at most this many runs of
# consecutive blocks, the threaded build's unit of work (many runs per thread,
# for balance; one allocation and one call per run).
RUNS = 64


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
    prm[..., P_THRUST_CAP] = np.inf  # no failed motor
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
    """The actuator limits packed for the kernel (slots ``_packed.LIM_*``): T_min,
    T_max, τ1..3max, enforce."""
    a = scenario.actuator
    out = np.empty(P.N_LIMITS)
    out[P.LIM_T_MIN], out[P.LIM_T_MAX] = a.thrust_min, scenario.thrust_max
    out[P.LIM_TAU : P.LIM_TAU + 3] = a.torque_max
    out[P.LIM_ENFORCE] = 1.0 if a.enforce else 0.0
    return out


# The step kernel works on blocks of BLOCK agent rows (the rows of all envs laid
# end to end; the last block is padded with copies of its first row, computed
# and dropped). A block's arrays are field-major, BLOCK values per field, so the
# loop over its rows reads contiguous memory with a constant trip count, and
# LLVM (numba 0.68) vectorises it: to 8 float64 lanes on a CPU with AVX-512,
# which _step_blocks asks for (``_compile.prefer_wide_vectors``; LLVM would use 4
# there by default), and to 4 with AVX2. On this machine the row loop of an
# uncached build's ``_step_blocks.inspect_llvm(...)`` holds packed
# ``<8 x double>`` FMAs, sqrt and floor, and no library call: sin/cos and the
# attitude law's powers come from ``_vmath`` (``benchmarks/inspect_kernel.py``
# prints the counts). Both kernels use blocks of 16 rows. Blocks of 8 (the serial
# kernel's size until 2026-12-18) cost a single n = 3 env 5 padding rows instead
# of 13, but LLVM then unrolled the loops of 3·BLOCK = 24 powers and of the
# unpacking whole instead of vectorising them, and the per-block work (packing,
# the disturbance series, loop set-up) spread over half the rows: the serial
# kernel ran 1.4 to 2.2 times slower per row from 8 envs of 3 up, on both
# targets (docs/performance.md). Blocks of 32 were a few per cent slower than 16.
# The block functions take the size as their first argument (a compile-time
# constant of each _step_blocks copy).
BLOCK = 16
N_CHANNELS = 6  # δ (3, m/s²) then d (3, rad/s²)
# Fields of a block's work array, each BLOCK values long.
_X = 0  # plant state, 12 fields
_C = 12  # inner-loop state, CTRL_DIM fields
_THRUST = _C + CTRL_DIM  # thrust held over the period (N)
_ANG = _THRUST + 1  # Φ_d, 3
_ACC = _ANG + 3  # Σ of the nominal realised acceleration over the substeps, 3
_PEAK_T = _ACC + 3
_PEAK_TAU = _PEAK_T + 1
_SAT = _PEAK_TAU + 1  # how many times a limit clipped the command (> 0: saturated)
_TAU = _SAT + 1  # τ of the last substep, 3
_CMD_TAU = _TAU + 3  # commanded τ (thrust_torque mode), 3
_A_TRUE = _CMD_TAU + 3  # T/m
_A_NOM = _A_TRUE + 1  # T/m°
_LJ = _A_NOM + 1  # true l/J (c/J for yaw), 3
_JL_NOM = _LJ + 3  # nominal J°/l° (J°/c° for yaw), 3
_LJ_NOM = _JL_NOM + 3  # nominal l°/J° (c°/J° for yaw), 3
_J = _LJ_NOM + 3  # true J, 3 (a torque disturbance is divided by it)
_DIST = _J + 3  # this substep's channels at t, t + h/2, t + h: 3 × N_CHANNELS
_E = _DIST + 3 * N_CHANNELS  # thrust axis at the end of the period, 3
_U = _E + 3  # the period's command u (acceleration modes), 3
_MASS = _U + 3  # true and nominal mass, 2
_WU = _MASS + 2  # this substep's commanded angular accelerations l/J·τ, 3
_FAR = _WU + 3  # 1.0 where the row's RK4 stages turn by more than _vmath.SMALL_TURN
_SIG = _FAR + 1  # (32)'s arguments of sig, then their powers: angle errors 3, rate errors 3
_CAP = _SIG + 6  # a failed motor's thrust cap (N; inf when none)
_XFAR = _CAP + 1  # the plant state after a substep by sincos (rows flagged in _FAR), 12
_Z0_HELD = _XFAR + STATE_DIM  # each axis's differentiator z0 as ctrl holds it, 3
N_FIELDS = _Z0_HELD + 3  # then the two channels' series states (disturbances.series_start)


@inlined
def _series_at(BLOCK: int, ps: FloatArray) -> tuple[int, int]:
    """Where in a block's work array the position and attitude series states start:
    after the N_FIELDS fields, each series field 3·BLOCK values."""
    return N_FIELDS * BLOCK, (N_FIELDS + 3 * series_size(ps)) * BLOCK


@njit(cache=True, inline="always")
def _pack(
    BLOCK, w, ix, r0, rows, na, x, t, ctrl, cmd, mode, params, g, h, pb, ps, ab, as_, psi_d,
    head, t_min, t_max, enforce,
):  # fmt: skip
    """Load block rows ``r0 .. r0 + BLOCK`` into ``w`` (past the end: row r0 again) and
    start their disturbance series at the envs' ``t``; ``ix`` gets each row's env
    (first BLOCK) and agent (next BLOCK). ``head`` is ``laws.heading(psi_d, ...)``."""
    for r in range(BLOCK):  # the gather: scalar
        row = r0 + r if r0 + r < rows else r0
        b, i = row // na, row % na
        ix[r], ix[BLOCK + r] = b, i
        y, c, prm = x[b, i], ctrl[b, i], params[b, i]
        for k in range(STATE_DIM):
            w[(_X + k) * BLOCK + r] = y[k]
        for k in range(CTRL_DIM):
            w[(_C + k) * BLOCK + r] = c[k]
        if mode == MODE_ACCEL:
            # A new inner loop (flag 0): its observers' ω̂ start at the measured rates,
            # and (in the loop of (26) below) its differentiators' z0 at Φ_d; z1, z2
            # and d̂' keep what ctrl holds (zero after a reset). The choices are made
            # here, in scalar code, and below between two fields: a choice between a
            # new value and the field's own is a masked store in a vectorised loop
            # (VMASKMOVPD on AVX2, several plain stores' cost on AMD Zen 3).
            new = c[P.IL_READY] == 0.0
            for k in range(3):
                w[(_Z0_HELD + k) * BLOCK + r] = c[P.IL_DIFF + 3 * k]
                w[(_C + P.IL_RATE_HAT + k) * BLOCK + r] = y[9 + k] if new else c[P.IL_RATE_HAT + k]
        if mode != MODE_THRUST_TORQUE:
            for k in range(3):
                w[(_U + k) * BLOCK + r] = cmd[b, i, k]
        else:
            w[_THRUST * BLOCK + r] = cmd[b, i, 0]
            for k in range(3):
                w[(_CMD_TAU + k) * BLOCK + r] = cmd[b, i, 1 + k]
        w[_MASS * BLOCK + r] = prm[P_MASS]
        w[(_MASS + 1) * BLOCK + r] = prm[P_MASS_NOM]
        w[_CAP * BLOCK + r] = prm[P_THRUST_CAP]
        w[_PEAK_TAU * BLOCK + r] = 0.0
        for k in range(3):
            w[(_ACC + k) * BLOCK + r] = 0.0
            w[(_TAU + k) * BLOCK + r] = 0.0
            arm_t = prm[P_MOMENT] if k == 2 else prm[P_ARM]
            arm_n = prm[P_MOMENT_NOM] if k == 2 else prm[P_ARM_NOM]
            w[(_LJ + k) * BLOCK + r] = arm_t / prm[P_J + k]
            w[(_JL_NOM + k) * BLOCK + r] = prm[P_J_NOM + k] / arm_n
            w[(_LJ_NOM + k) * BLOCK + r] = arm_n / prm[P_J_NOM + k]
            w[(_J + k) * BLOCK + r] = prm[P_J + k]
    for r in range(BLOCK):  # (26) and the limits: a constant trip count, vectorised
        thrust = w[_THRUST * BLOCK + r]
        ang = (0.0, 0.0, psi_d)
        if mode != MODE_THRUST_TORQUE:
            thrust, phi_d, theta_d = laws.thrust_and_attitude(
                w[_U * BLOCK + r],
                w[(_U + 1) * BLOCK + r],
                w[(_U + 2) * BLOCK + r],
                w[(_MASS + 1) * BLOCK + r],
                g,
                head,
            )
            ang = (phi_d, theta_d, psi_d)
            if mode == MODE_ACCEL:
                # A new inner loop's z0 start at Φ_d (see the gather above). Here, not
                # in the substep loop, where a per-row choice between two loads
                # became a gather.
                new = w[(_C + P.IL_READY) * BLOCK + r] == 0.0
                z = (_C + P.IL_DIFF) * BLOCK + r  # axis k's z0 at z + 3·k·BLOCK
                w[z] = phi_d if new else w[_Z0_HELD * BLOCK + r]
                w[z + 3 * BLOCK] = theta_d if new else w[(_Z0_HELD + 1) * BLOCK + r]
                w[z + 6 * BLOCK] = psi_d if new else w[(_Z0_HELD + 2) * BLOCK + r]
                w[(_C + P.IL_READY) * BLOCK + r] = 1.0
        sat = 0.0
        if enforce and (thrust < t_min or thrust > t_max):
            thrust = min(t_max, max(t_min, thrust))
            sat = 1.0
        # A failed motor's cap (inf when none), whatever the command and the limits.
        thrust = min(thrust, w[_CAP * BLOCK + r])
        w[_THRUST * BLOCK + r] = thrust
        w[_A_TRUE * BLOCK + r] = thrust / w[_MASS * BLOCK + r]
        w[_A_NOM * BLOCK + r] = thrust / w[(_MASS + 1) * BLOCK + r]
        w[_SAT * BLOCK + r] = sat
        # The thrust holds over the period: its peak over the substeps is this max.
        w[_PEAK_T * BLOCK + r] = max(0.0, thrust)
        w[_ANG * BLOCK + r], w[(_ANG + 1) * BLOCK + r], w[(_ANG + 2) * BLOCK + r] = ang
    # The disturbances' series, points at the stage times t + j·h/2 (_disturb).
    env, agent = ix[:BLOCK], ix[BLOCK:]
    at_p, at_a = _series_at(BLOCK, ps)
    series_start(pb, ps, env, agent, t, 0.5 * h, w, at_p, BLOCK)
    series_start(ab, as_, env, agent, t, 0.5 * h, w, at_a, BLOCK)


@njit(cache=True, inline="always")
def _disturb(BLOCK, w, ix, s, t, h, att_torque, ps, pt, as_, at):
    """Substep ``s``'s disturbances into the ``_DIST`` fields: both channels at its
    three RK4 stage times t + j·h/2, j = 2s .. 2s + 2 (series points, continuing the
    previous substep's)."""
    env, agent = ix[:BLOCK], ix[BLOCK:]
    stride, j = N_CHANNELS * BLOCK, 2 * s
    at_p, at_a = _series_at(BLOCK, ps)
    series_points(ps, pt, env, agent, t, 0.5 * h, j, w, at_p, _DIST * BLOCK, stride, BLOCK)
    series_points(as_, at, env, agent, t, 0.5 * h, j, w, at_a, (_DIST + 3) * BLOCK, stride, BLOCK)
    if att_torque:  # a torque disturbance as an angular acceleration: divided by J
        for m in range(3):
            for k in range(3):
                d = (_DIST + 3 + k) * BLOCK + m * stride
                for r in range(BLOCK):
                    w[d + r] /= w[(_J + k) * BLOCK + r]


@inlined
def _axis_torque(
    mode, acc_d, sig_ang, sig_rate, rate, what, dhat, cmd_tau, jl_nom, lj_nom, h, a_p, a_d,
    rho1, rho2, use_obs, enforce, lim,
):  # fmt: skip
    """One axis of the inner loop for one substep, on scalars.

    Acceleration mode: (32) from its two powers (``_powers``) and the
    differentiator's ``acc_d``, the limit, then observer (30) fed the applied τ;
    thrust_torque mode: the commanded τ, limited; ideal mode: 0. ``(what, dhat)``
    is the observer's state. Returns ``(τ, clipped, what, dhat)``. (Arrays stay
    out of this function: numba would reference-count them on every call, and
    those calls keep LLVM from vectorising the loop around it.)
    """
    tau = 0.0
    if mode == MODE_ACCEL:
        alpha = laws.attitude_law_of_powers(
            acc_d, sig_ang, sig_rate, dhat if use_obs else 0.0, a_p, a_d
        )
        tau = jl_nom * alpha  # (32)
    elif mode == MODE_THRUST_TORQUE:
        tau = cmd_tau
    clipped = enforce and (tau > lim or tau < -lim)
    if clipped:
        tau = min(lim, max(-lim, tau))
    if mode == MODE_ACCEL:  # (30) with the torque actually applied
        what, dhat = laws.observer_step(what, dhat, rate, lj_nom * tau, rho1, rho2, h)
    return tau, clipped, what, dhat


@njit(cache=True, inline="always")
def _sig_arguments(BLOCK, w, r, k, ang_d, rate_d):
    """(32)'s two arguments of sig for axis ``k`` of row ``r`` into ``_SIG``: Φ_d − Φ and
    Φ̇_d − Φ̇, with Φ_d = ``ang_d`` and Φ̇_d = ``rate_d`` (the differentiator's z1)."""
    w[(_SIG + k) * BLOCK + r] = ang_d - w[(_X + 6 + k) * BLOCK + r]
    w[(_SIG + 3 + k) * BLOCK + r] = rate_d - w[(_X + 9 + k) * BLOCK + r]


@njit(cache=True, inline="always")
def _attitude_errors(BLOCK, w, differentiate, source, deriv, lip, omega, h):
    """Acceleration mode, first part of a substep: each axis's differentiator of Φ_d
    advanced, and (32)'s two arguments of sig (Φ_d − Φ, Φ̇_d − Φ̇) into ``_SIG``.

    ``deriv`` is the gains' source. Where it is ``DERIV_NONE``, z0 is kept and z1 = z2
    = 0; else ``differentiate`` (``laws.differentiate``, or in a copy that never runs
    Levant's ``laws.differentiate_without_levant``) runs ``source``, the one other
    source of the copy, a compile-time constant. The choice is made here, around the
    row loops, not inside the differentiator: there, with the source known only at
    run time, the none branch's unchanged z0 was a conditional store, which LLVM makes
    a masked one (VMASKMOVPD, several times a plain store's cost on AMD Zen 3)."""
    if deriv == laws.DERIV_NONE:
        for r in range(BLOCK):
            for k in range(3):
                zi = (_C + P.IL_DIFF + 3 * k) * BLOCK + r
                w[zi + BLOCK], w[zi + 2 * BLOCK] = 0.0, 0.0
                _sig_arguments(BLOCK, w, r, k, w[(_ANG + k) * BLOCK + r], 0.0)
    else:
        for r in range(BLOCK):
            for k in range(3):
                zi = (_C + P.IL_DIFF + 3 * k) * BLOCK + r
                ang_d = w[(_ANG + k) * BLOCK + r]
                z = differentiate(
                    w[zi], w[zi + BLOCK], w[zi + 2 * BLOCK], ang_d, source, lip, omega, h
                )
                w[zi], w[zi + BLOCK], w[zi + 2 * BLOCK] = z[0], z[1], z[2]
                _sig_arguments(BLOCK, w, r, k, ang_d, z[1])


@njit(cache=True, inline="always")
def _powers(BLOCK, w, beta1, beta2, three_quarters):
    """(32)'s powers, in place of their arguments: sig^β1 of the angle errors and
    sig^β2 of the rate errors.

    Flat loops of 3·BLOCK values, apart from the row loop: there, the six
    powers in flight at once (two per axis) competed for the vector registers
    with the rest of the row's state (moves to memory and back). Taken out, they
    left the row loop with about half its instructions, and a step ran a few per
    cent faster (docs/performance.md). β1 = 3/4 (the paper's, and every preset's)
    goes by square roots (``laws.sig_three_quarters``, within 2 ulps as
    ``_vmath.pow`` is), which made the step 14 % faster on AVX2 targets and a
    few per cent on AVX-512; any other β1 by ``laws.sig``, in a copy of the block
    code of its own (``_BETA1_THREE_QUARTERS``, see ``_VARIANTS``)."""
    if three_quarters:  # a compile-time constant of the copy: one of the loops is compiled
        for j in range(3 * BLOCK):
            w[_SIG * BLOCK + j] = laws.sig_three_quarters(w[_SIG * BLOCK + j])
    else:
        for j in range(3 * BLOCK):
            w[_SIG * BLOCK + j] = laws.sig(w[_SIG * BLOCK + j], beta1)
    for j in range(3 * BLOCK, 6 * BLOCK):
        w[_SIG * BLOCK + j] = laws.sig(w[_SIG * BLOCK + j], beta2)


@njit(cache=True, inline="always")
def _torques(
    BLOCK, w, mode, h, a_p, a_d, rho1, rho2, use_obs, enforce, tau_max,
):  # fmt: skip
    """A substep's torques, limits and observers (:func:`_axis_torque`), one loop over
    the block's rows per axis, then each row's peak torque and RK4 turn bound; returns
    how many rows turn by more than ``_vmath.SMALL_TURN`` (flagged in ``_FAR``).

    Straight-line code over one row (its branches can become selects), with a
    constant trip count, so LLVM can vectorise the loop over the rows (see
    ``BLOCK``).
    """
    for k in range(3):  # each axis's torque, limit and observer: a loop over the rows each
        for r in range(BLOCK):
            what, dhat = (_C + P.IL_RATE_HAT + k) * BLOCK + r, (_C + P.IL_DHAT + k) * BLOCK + r
            # The rate only feeds the observer, which ideal mode (rates at rest) skips.
            tau, clipped, w_hat, d_hat = _axis_torque(
                mode,
                w[(_C + P.IL_DIFF + 3 * k + 2) * BLOCK + r],  # z2: Φ̈_d
                w[(_SIG + k) * BLOCK + r],
                w[(_SIG + 3 + k) * BLOCK + r],
                w[(_X + 9 + k) * BLOCK + r],
                w[what],
                w[dhat],
                w[(_CMD_TAU + k) * BLOCK + r],
                w[(_JL_NOM + k) * BLOCK + r],
                w[(_LJ_NOM + k) * BLOCK + r],
                h, a_p, a_d, rho1, rho2, use_obs, enforce, tau_max[k],
            )  # fmt: skip
            w[what], w[dhat], w[(_TAU + k) * BLOCK + r] = w_hat, d_hat, tau
            # A count, stored on every row: `if clipped: w[...] = 1.0` (or a max) is a
            # conditional store, which LLVM makes a masked one (VMASKMOVPD), several
            # times the cost of a plain store on AMD Zen 3 (docs/performance.md).
            w[_SAT * BLOCK + r] += 1.0 if clipped else 0.0
    far = 0  # rows whose RK4 stages turn by more than _vmath.SMALL_TURN (an integer sum:
    # a float one would have to keep its order, and keep the loop scalar)
    for r in range(BLOCK):  # the peak torque and each row's RK4 turn bound
        y = _row_state(BLOCK, w, r, mode)
        tau0, tau1, tau2 = w[_TAU * BLOCK + r], w[(_TAU + 1) * BLOCK + r], w[(_TAU + 2) * BLOCK + r]
        w[_PEAK_TAU * BLOCK + r] = vm.running_max(
            w[_PEAK_TAU * BLOCK + r], max(abs(tau0), max(abs(tau1), abs(tau2)))
        )
        wu = (
            w[(_LJ + 0) * BLOCK + r] * tau0,
            w[(_LJ + 1) * BLOCK + r] * tau1,
            w[(_LJ + 2) * BLOCK + r] * tau2,
        )
        # Three stores, not a loop over k: with the loop, LLVM peeled the row loop's
        # first row, and vectorised the 15 left (below its tiny trip count, 16) with
        # every load and store masked (VMASKMOVPD, several times a plain store's cost
        # on AMD Zen 3; tests/test_compile.py checks that no row loop is peeled).
        w[_WU * BLOCK + r], w[(_WU + 1) * BLOCK + r], w[(_WU + 2) * BLOCK + r] = wu
        turn = dynamics.stage_turns(y, wu, _dist_at(BLOCK, w, r, 0), _dist_at(BLOCK, w, r, 1), h)
        small = (turn[0] <= vm.SMALL_TURN) & (turn[1] <= vm.SMALL_TURN) & (turn[2] <= vm.SMALL_TURN)
        w[_FAR * BLOCK + r] = 0.0 if small else 1.0  # NaN is not small
        far += 0 if small else 1
    return far


@njit(cache=True, inline="always")
def _row_state(BLOCK, w, r, mode):
    """Row ``r``'s 12 plant states from the ``_X`` fields; in ideal mode its attitude
    is Φ_d, at rest."""
    y = (
        w[(_X + 0) * BLOCK + r],
        w[(_X + 1) * BLOCK + r],
        w[(_X + 2) * BLOCK + r],
        w[(_X + 3) * BLOCK + r],
        w[(_X + 4) * BLOCK + r],
        w[(_X + 5) * BLOCK + r],
        w[(_X + 6) * BLOCK + r],
        w[(_X + 7) * BLOCK + r],
        w[(_X + 8) * BLOCK + r],
        w[(_X + 9) * BLOCK + r],
        w[(_X + 10) * BLOCK + r],
        w[(_X + 11) * BLOCK + r],
    )
    if mode == MODE_ACCEL_IDEAL:
        y = (
            y[0], y[1], y[2], y[3], y[4], y[5],
            w[(_ANG + 0) * BLOCK + r], w[(_ANG + 1) * BLOCK + r], w[(_ANG + 2) * BLOCK + r],
            0.0, 0.0, 0.0,
        )  # fmt: skip
    return y


@njit(cache=True, inline="always")
def _dist_at(BLOCK, w, r, m):
    """Row ``r``'s six disturbance channels at the substep's stage point ``m`` (0: t,
    1: t + h/2, 2: t + h), from the ``_DIST`` fields."""
    d = (_DIST + m * N_CHANNELS) * BLOCK + r
    return (
        w[d],
        w[d + BLOCK],
        w[d + 2 * BLOCK],
        w[d + 3 * BLOCK],
        w[d + 4 * BLOCK],
        w[d + 5 * BLOCK],
    )


@njit(cache=True, inline="always")
def _substep_inputs(BLOCK, w, r, mode):
    """Row ``r``'s arguments of ``dynamics.substep`` from the block's fields: its state,
    thrust axis, true T/m, commanded angular accelerations and disturbances."""
    y = _row_state(BLOCK, w, r, mode)
    axis = dynamics.thrust_direction(y[6], y[7], y[8])
    wu = (w[(_WU + 0) * BLOCK + r], w[(_WU + 1) * BLOCK + r], w[(_WU + 2) * BLOCK + r])
    d0, d_mid = _dist_at(BLOCK, w, r, 0), _dist_at(BLOCK, w, r, 1)
    return y, axis, w[_A_TRUE * BLOCK + r], wu, d0, d_mid, _dist_at(BLOCK, w, r, 2)


@njit(cache=True, inline="always")
def _plant_rows(BLOCK, w, mode, g, h, integrator, far_rows):
    """The plant's substep for every row of a block, with the torques of the row loop
    before (``_WU``): ``dynamics.substep`` with ``near=True``; where ``far_rows``
    (rows flagged in ``_FAR``) is not 0, those rows take ``near=False`` instead.

    The far route runs first, for every row of the block into the ``_XFAR`` fields,
    then the near one, then the far rows' states are copied in: the first and last
    loops run only for a block with a far row (as good as never). numba copies an
    inlined function's IR at each call site, and a second copy of the near loop with
    the far route beside it had made the first compile longer (docs/performance.md)."""
    # numba types a constant argument (True) as a literal and compiles the callee
    # once per value; a comparison's result is a plain bool, so dynamics.substep
    # compiles once (about 0.5 s of a first compile), and LLVM still folds the flag
    # where it inlines substep.
    near = BLOCK > 0  # True
    far = not near
    if far_rows:
        for r in range(BLOCK):
            y, axis, a, wu, d0, d_mid, d_end = _substep_inputs(BLOCK, w, r, mode)
            y_far = dynamics.substep(y, axis, a, wu, d0, d_mid, d_end, g, h, integrator, far)
            for k in range(STATE_DIM):
                w[(_XFAR + k) * BLOCK + r] = y_far[k]
    for r in range(BLOCK):
        y, axis, a, wu, d0, d_mid, d_end = _substep_inputs(BLOCK, w, r, mode)
        a_nom = w[_A_NOM * BLOCK + r]
        w[(_ACC + 0) * BLOCK + r] += a_nom * axis[0]
        w[(_ACC + 1) * BLOCK + r] += a_nom * axis[1]
        w[(_ACC + 2) * BLOCK + r] += a_nom * axis[2] - g
        y_new = dynamics.substep(y, axis, a, wu, d0, d_mid, d_end, g, h, integrator, near)
        for k in range(STATE_DIM):
            w[(_X + k) * BLOCK + r] = y_new[k]
    if far_rows:
        for r in range(BLOCK):
            if w[_FAR * BLOCK + r] > 0.0:
                for k in range(STATE_DIM):
                    w[(_X + k) * BLOCK + r] = w[(_XFAR + k) * BLOCK + r]
    if mode == MODE_ACCEL_IDEAL:
        for r in range(BLOCK):
            for k in range(3):
                w[(_X + 6 + k) * BLOCK + r] = w[(_ANG + k) * BLOCK + r]
                w[(_X + 9 + k) * BLOCK + r] = 0.0


@njit(cache=True, inline="always")
def _unpack(
    BLOCK, w, ix, r0, rows, x, ctrl, params, n_sub, u_real, lumped_pos, lumped_att, applied, peak,
    saturated,
):  # fmt: skip
    """Store block rows back and derive the period's outputs.

    The true disturbances are the last substep's (``_DIST``): δ at its end (the
    period's), d at its start (what that substep used)."""
    for r in range(BLOCK):  # constant trip count: vectorised
        e = dynamics.thrust_direction(
            w[(_X + 6) * BLOCK + r], w[(_X + 7) * BLOCK + r], w[(_X + 8) * BLOCK + r]
        )
        # three stores, not a loop over k (see _torques)
        w[_E * BLOCK + r], w[(_E + 1) * BLOCK + r], w[(_E + 2) * BLOCK + r] = e
    end = (_DIST + 2 * N_CHANNELS) * BLOCK
    for r in range(min(BLOCK, rows - r0)):
        b, i = ix[r], ix[BLOCK + r]
        y, c, prm = x[b, i], ctrl[b, i], params[b, i]
        for k in range(STATE_DIM):
            y[k] = w[(_X + k) * BLOCK + r]
        for k in range(CTRL_DIM):
            c[k] = w[(_C + k) * BLOCK + r]
        thrust = w[_THRUST * BLOCK + r]
        mass_gap = thrust * (1.0 / prm[P_MASS] - 1.0 / prm[P_MASS_NOM])
        for k in range(3):
            tau = w[(_TAU + k) * BLOCK + r]
            u_real[b, i, k] = w[(_ACC + k) * BLOCK + r] / n_sub
            e_k = w[(_E + k) * BLOCK + r]
            lumped_pos[b, i, k] = w[end + k * BLOCK + r] + mass_gap * e_k
            d = w[(_DIST + 3 + k) * BLOCK + r]
            # (29): d' = (l/J − l°/J°)·τ + d (d as angular acceleration; the ratios
            # as _pack computed them)
            lj_gap = w[(_LJ + k) * BLOCK + r] - w[(_LJ_NOM + k) * BLOCK + r]
            lumped_att[b, i, k] = lj_gap * tau + d
            applied[b, i, 1 + k] = tau
        applied[b, i, 0] = thrust
        peak[b, i, 0] = w[_PEAK_T * BLOCK + r]
        peak[b, i, 1] = w[_PEAK_TAU * BLOCK + r]
        saturated[b, i] = w[_SAT * BLOCK + r] > 0.0


# The action mode of this copy of _step_blocks, whether it runs Levant's
# differentiator, and whether (32)'s β1 is 3/4 (its power by square roots):
# compile-time constants, replaced in each copy's globals (see _BLOCKS).
_MODE = MODE_ACCEL
_LEVANT = False
_BETA1_THREE_QUARTERS = True
_DIFFERENTIATE = laws.differentiate_without_levant  # laws.differentiate where _LEVANT
# The source the copy's differentiator runs where the gains ask for one (not none).
_SOURCE = laws.DERIV_LINEAR  # laws.DERIV_LEVANT where _LEVANT


def _step_blocks(
    first, last, x, t, ctrl, cmd, params, g, h, n_sub, integrator, att_torque, pb, ps, pt,
    ab, as_, at, gains, limits, u_real, lumped_pos, lumped_att, applied, peak, saturated,
):  # fmt: skip
    """One control period of the blocks ``first .. last − 1`` (rows ``BLOCK·first ..``;
    every env's time unchanged).

    A function of its own, not inlined into the kernels: the block code is large,
    and compiling it once keeps numba's parallel analysis away from it. It takes
    a run of blocks, not one, so that its work arrays are allocated and its
    (long) argument list is passed once per run. Compiled in one copy per action
    mode (in acceleration mode, one for Levant's differentiator and one for the
    other sources, and one for a β1 other than 3/4), which the serial and the
    threaded kernel share (``_BLOCKS``).
    """
    prefer_wide_vectors()  # the row loop in 8 lanes where the CPU has AVX-512
    mode = _MODE
    na = x.shape[1]
    rows = x.shape[0] * na
    a_p, a_d = gains[P.AG_A_P], gains[P.AG_A_D]
    beta1, beta2 = gains[P.AG_BETA1], gains[P.AG_BETA2]
    rho1, rho2 = gains[P.AG_RHO1], gains[P.AG_RHO2]
    if _LEVANT:
        deriv = laws.DERIV_LEVANT
    else:  # the linear differentiator has no power: both sides of the choice cost little
        linear = int(gains[P.AG_DERIVATIVE]) == laws.DERIV_LINEAR
        deriv = laws.DERIV_LINEAR if linear else laws.DERIV_NONE
    lip, omega = gains[P.AG_LIPSCHITZ], gains[P.AG_BANDWIDTH]
    psi_d, use_obs = gains[P.AG_PSI_D], gains[P.AG_OBSERVER] > 0.5
    head = laws.heading(psi_d, gains[P.AG_TILT], gains[P.AG_PITCH])
    t_min, t_max = limits[P.LIM_T_MIN], limits[P.LIM_T_MAX]
    enforce = limits[P.LIM_ENFORCE] > 0.5
    tau_max = (limits[P.LIM_TAU], limits[P.LIM_TAU + 1], limits[P.LIM_TAU + 2])
    w = np.empty(_series_at(BLOCK, ps)[1] + 3 * series_size(as_) * BLOCK)
    ix = np.empty(2 * BLOCK, np.int64)  # each row's (env, agent): one division per row
    for blk in range(first, last):
        r0 = blk * BLOCK
        _pack(
            BLOCK, w, ix, r0, rows, na, x, t, ctrl, cmd, mode, params, g, h, pb, ps, ab, as_,
            psi_d, head, t_min, t_max, enforce,
        )  # fmt: skip
        for s in range(n_sub):
            # One substep of every row of the block: the stage-time disturbances, the
            # inner loop, limits and observers, then the plant. Each piece is a loop
            # over the rows of its own, inlined here, not through a function that
            # holds them all: numba copies an inlined function's whole IR at its call
            # site, and the copy of one that held the rest took about 2 s of the
            # first compile (docs/performance.md).
            # In w, so the block loop touches one array at constant offsets (no
            # runtime alias checks in the way of SIMD).
            _disturb(BLOCK, w, ix, s, t, h, att_torque, ps, pt, as_, at)
            # The mode, Levant or not and β1 = 3/4 or not are fixed at compile time:
            # LLVM vectorises a loop by computing both sides of its branches, so a
            # runtime choice paid for every mode's work, and for Levant's three
            # powers, on every row. In acceleration mode the differentiators and
            # (32)'s powers come first, in loops of their own.
            if mode == MODE_ACCEL:
                _attitude_errors(BLOCK, w, _DIFFERENTIATE, _SOURCE, deriv, lip, omega, h)
                _powers(BLOCK, w, beta1, beta2, _BETA1_THREE_QUARTERS)
            far = _torques(BLOCK, w, mode, h, a_p, a_d, rho1, rho2, use_obs, enforce, tau_max)
            # The plant (_plant_rows): each row's RK4 stages take their trigonometry
            # by _vmath.turned where its own turns are small, by sincos otherwise
            # (about three times the cost): a row's result never depends on the
            # other rows of its block (a batch's env steps as the same env alone).
            # The turned loop alone where no row of the block needs sincos, as good
            # as always; else the far rows' loop too.
            _plant_rows(BLOCK, w, mode, g, h, integrator, far)
        _unpack(
            BLOCK, w, ix, r0, rows, x, ctrl, params, n_sub, u_real, lumped_pos, lumped_att,
            applied, peak, saturated,
        )  # fmt: skip


def _kernel(
    x, t, ctrl, cmd, params, g, h, n_sub, integrator, att_torque, pb, ps, pt, ab, as_, at,
    gains, limits, u_real, lumped_pos, lumped_att, applied, peak, saturated,
):  # fmt: skip
    """The threaded kernel: runs of blocks in parallel (``prange``), then each env's
    time; the serial kernel is :class:`_SerialKernel`."""
    nb, na = x.shape[0], x.shape[1]
    n_blocks = (nb * na + BLOCK - 1) // BLOCK
    n_runs = min(n_blocks, RUNS)
    for c in prange(n_runs):
        _step_blocks(
            c * n_blocks // n_runs, (c + 1) * n_blocks // n_runs, x, t, ctrl, cmd, params, g, h,
            n_sub, integrator, att_torque, pb, ps, pt, ab, as_, at, gains, limits, u_real,
            lumped_pos, lumped_att, applied, peak, saturated,
        )  # fmt: skip
    for b in range(nb):
        t[b] += n_sub * h


# fastmath={"contract"} only: LLVM may fuse a·b + c into one FMA (one rounding
# instead of two), which shortens the row loop; no reassociation, and inf/NaN
# keep their meaning (the crash check relies on NaN reaching the state).
# error_model="numpy": a float division by zero gives inf/NaN (the crash check
# reports it) instead of raising, which also keeps the block loop free of
# exception branches so it can vectorise.
# One copy of the block code per variant (per action mode, and in acceleration
# mode with and without Levant's differentiator, the only mode that runs one, and
# for β1 = 3/4 or another), shared by the serial and the threaded kernel (both
# use blocks of BLOCK rows); one kernel per variant and threading (the serial one
# is _SerialKernel, the threaded one a compiled _kernel). numba compiles each on
# its first call, about 10 s for a block copy, so a process compiles the row
# loops it uses: with the defaults (acceleration, derivative source "none"), the
# block copy for batches below PARALLEL_BATCH envs, and the threaded kernel
# around it for larger batches.
# In acceleration mode, with and without Levant, one copy more for a β1 other than
# 3/4 (the presets'), whose power of (32) is _vmath's and not square roots: each
# copy compiles only its own loop, so the default env's first step compiles one.
_VARIANTS = {
    "acceleration": (MODE_ACCEL, False, True),
    "acceleration_levant": (MODE_ACCEL, True, True),
    "acceleration_any_beta1": (MODE_ACCEL, False, False),
    "acceleration_levant_any_beta1": (MODE_ACCEL, True, False),
    "acceleration_ideal": (MODE_ACCEL_IDEAL, False, True),
    "thrust_torque": (MODE_THRUST_TORQUE, False, True),
}
_BLOCKS = {
    variant: njit(cache=True, error_model="numpy", fastmath={"contract"})(
        specialised(
            _step_blocks,
            f"_step_blocks_{variant}",
            _MODE=mode,
            _LEVANT=levant,
            _BETA1_THREE_QUARTERS=three_quarters,
            _DIFFERENTIATE=laws.differentiate if levant else laws.differentiate_without_levant,
            _SOURCE=laws.DERIV_LEVANT if levant else laws.DERIV_LINEAR,
        )
    )
    for variant, (mode, levant, three_quarters) in _VARIANTS.items()
}


class _SerialKernel:
    """The serial kernel: a variant's block code (``BLOCK`` rows a block) over every
    block of the batch in one run, then each env's time, from Python.

    Not a compiled ``_kernel`` as the threaded one is: numba links a callee's code
    into its caller and generates its machine code again there, and for the block
    code that second copy cost about 1.3 s of the first env step's compile. A
    threaded kernel needs ``prange`` around the block code; a serial one only the
    loop over the blocks, which the block code already is. Same arguments
    (:func:`kernel_args`) and the same results, bit for bit."""

    def __init__(self, blocks: Any) -> None:
        self.blocks = blocks

    def __call__(
        self, x: FloatArray, t: FloatArray, ctrl: FloatArray, cmd: FloatArray,
        params: FloatArray, g: float, h: float, n_sub: int, *rest: Any,
    ) -> None:  # fmt: skip
        n_blocks = (x.shape[0] * x.shape[1] + BLOCK - 1) // BLOCK
        self.blocks(0, n_blocks, x, t, ctrl, cmd, params, g, h, n_sub, *rest)
        t += n_sub * h  # as _kernel: each env's time, one product and one sum


_KERNELS: dict[tuple[str, bool], Any] = {
    (variant, True): njit(cache=True, parallel=True, error_model="numpy")(
        specialised(
            _kernel,
            f"_kernel_{variant}_parallel",
            _step_blocks=_BLOCKS[variant],
        )
    )
    for variant in _VARIANTS
}
_KERNELS.update({(variant, False): _SerialKernel(_BLOCKS[variant]) for variant in _VARIANTS})


def _variant(mode: str, gains: FloatArray) -> str:
    """The block code's copy for action mode ``mode`` and packed attitude gains."""
    if mode not in MODES:
        raise ValueError(f"mode={mode!r} is not one of {sorted(MODES)}")
    code = float(gains[P.AG_DERIVATIVE])
    if code not in laws.DERIVATIVE_SOURCES.values():
        raise ValueError(
            f"gains[{P.AG_DERIVATIVE}] (derivative source code) is {code!r}; expected one of "
            f"{sorted(laws.DERIVATIVE_SOURCES.values())} ({laws.DERIVATIVE_SOURCES})"
        )
    if mode != "acceleration":
        return mode  # no power of (32) in the other modes
    variant = "acceleration_levant" if code == laws.DERIV_LEVANT else "acceleration"
    return variant if float(gains[P.AG_BETA1]) == 0.75 else variant + "_any_beta1"


def step_kernel(mode: str, gains: FloatArray, threaded: bool) -> Any:
    """The compiled kernel for action mode ``mode`` and packed attitude gains
    ``gains`` (the copy for both), serial or threaded; it takes :func:`kernel_args`."""
    return _KERNELS[_variant(mode, gains), threaded]


def block_kernel(mode: str, gains: FloatArray) -> Any:
    """The compiled block code ``_step_blocks`` that both kernels of :func:`step_kernel`
    call (blocks of ``BLOCK`` rows); it takes a run's first and last block, then
    :func:`kernel_args`."""
    return _BLOCKS[_variant(mode, gains)]


def kernel_args(
    state: WorldState,
    scenario: Scenario,
    command: FloatArray,
    gains: FloatArray | None = None,
    limits: FloatArray | None = None,
) -> tuple[Any, ...]:
    """The step kernel's arguments for one control period, in its order (see :func:`step`;
    the action mode is not one: each mode has its copy, :func:`step_kernel`).

    For :func:`step` and for inspecting the compiled code
    (``benchmarks/inspect_kernel.py``); :func:`block_kernel`'s ``_step_blocks``
    takes a run's first and last (exclusive) block and then these.
    """
    tc = scenario.time
    if gains is None:
        gains = scenario.gains.attitude_array()
    if limits is None:
        limits = limits_array(scenario)
    pd, ad = state.pos_dist, state.att_dist
    return (
        state.x,
        state.t,
        state.ctrl,
        command,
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
        rngs: one generator per env advancing the gust processes: required if the
            scenario has gusts (without them the gusts would freeze), unused otherwise.
    """
    if rngs is None and (state.pos_dist.gust_tau.size or state.att_dist.gust_tau.size):
        raise ValueError(
            "this scenario has gusts: pass rngs, one generator per env "
            "(world.generators(seed, batch)); without them the gusts would not move"
        )
    if gains is None:
        gains = scenario.gains.attitude_array()
    kernel = step_kernel(mode, gains, state.batch >= PARALLEL_BATCH)
    args = kernel_args(state, scenario, command, gains, limits)
    if rngs is not None:
        dt = scenario.time.control_period
        state.pos_dist.advance_gusts(dt, rngs)
        state.att_dist.advance_gusts(dt, rngs)
    kernel(*args)
    state.steps += 1


def _errors_and_crash(
    x, pd, edges, offsets, mean_offset, alive, failed, tilt_limit, bound, ground, has_ground,
    e_f, e_c, reason, leave,
):  # pragma: no cover - compiled  # fmt: skip
    # alive (B, n): agents still in the team (not dropped out); failed (B, n): agents
    # whose failure spares the team: one that would crash leaves instead (leave).
    # Without [[failures]] all three are None, and numba compiles those branches out.
    nb, na = x.shape[0], x.shape[1]
    cos_tilt_limit = math.cos(min(tilt_limit, math.pi))  # limits >= 180° never trigger
    for b in prange(nb):
        n_alive = na
        if alive is not None:
            n_alive = 0
            for i in range(na):
                n_alive += 1 if alive[b, i] else 0
        acc = 0.0
        for e in range(edges.shape[0]):
            i, j = edges[e, 0], edges[e, 1]
            if alive is not None and not (alive[b, i] and alive[b, j]):
                continue
            for k in range(3):
                d = (x[b, i, k] - offsets[i, k]) - (x[b, j, k] - offsets[j, k])
                acc += d * d
        e_f[b] = math.sqrt(acc)
        c0, c1, c2 = 0.0, 0.0, 0.0  # scalars: an array here was one allocation per env
        if n_alive == na:
            for i in range(na):
                c0 += x[b, i, 0]
                c1 += x[b, i, 1]
                c2 += x[b, i, 2]
            d0, d1, d2 = c0 / na - pd[b, 0], c1 / na - pd[b, 1], c2 / na - pd[b, 2]
        elif alive is not None:
            # The remaining agents' slots: their centroid should be at χ_d plus the
            # mean of their offsets minus the mean of all (the slots stay put).
            o0, o1, o2 = 0.0, 0.0, 0.0
            for i in range(na):
                if alive[b, i]:
                    c0 += x[b, i, 0]
                    c1 += x[b, i, 1]
                    c2 += x[b, i, 2]
                    o0 += offsets[i, 0]
                    o1 += offsets[i, 1]
                    o2 += offsets[i, 2]
            m = max(n_alive, 1)
            d0 = (c0 - o0) / m + mean_offset[0] - pd[b, 0]
            d1 = (c1 - o1) / m + mean_offset[1] - pd[b, 1]
            d2 = (c2 - o2) / m + mean_offset[2] - pd[b, 2]
            if n_alive == 0:
                d0, d1, d2 = 0.0, 0.0, 0.0
        e_c[b] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        finite = True
        min_cos_tilt, max_dist, min_z = 1.0, 0.0, math.inf
        for i in range(na):
            if leave is not None:
                leave[b, i] = False
            if alive is not None and not alive[b, i]:
                continue
            fin = True
            for k in range(x.shape[2]):
                if not math.isfinite(x[b, i, k]):
                    fin = False
            # tilt = acos(cφ·cθ) > limit  ⟺  cφ·cθ < cos(limit) (acos decreases): no acos.
            # And cφ·cθ >= cos(|φ| + |θ|) while |φ| + |θ| <= π, so an agent whose
            # |φ| + |θ| is below the limit (less 1e-9 rad, for the cosines' rounding)
            # cannot trip it: no cosine for it (two library calls per agent were most
            # of this pass's time). The decisions are the same as with them.
            tilt_sum = abs(x[b, i, 6]) + abs(x[b, i, 7])
            ct = 1.0
            if not tilt_sum < tilt_limit - 1e-9:
                ct = math.cos(x[b, i, 6]) * math.cos(x[b, i, 7])
            dd = 0.0
            for k in range(3):
                dk = x[b, i, k] - pd[b, k]
                dd += dk * dk
            dist = math.sqrt(dd)
            z = x[b, i, 2]
            if failed is not None and leave is not None and failed[b, i]:
                if not fin or ct < cos_tilt_limit or dist > bound or (has_ground and z < ground):
                    leave[b, i] = True
                continue
            finite = finite and fin
            min_cos_tilt = min(min_cos_tilt, ct)
            max_dist = max(max_dist, dist)
            min_z = min(min_z, z)
        if not finite:
            reason[b] = 1
        elif min_cos_tilt < cos_tilt_limit:
            reason[b] = 2
        elif max_dist > bound:
            reason[b] = 3
        elif has_ground and min_z < ground:
            reason[b] = 4
        else:
            reason[b] = 0


# Serial and threaded builds: the threaded one for batches of PARALLEL_BATCH envs
# or more, as for the step kernel.
_ERRORS_AND_CRASH = serial_and_threaded(_errors_and_crash)


def assess(
    state: WorldState,
    scenario: Scenario,
    reference_position: FloatArray | None = None,
    edges: np.ndarray | None = None,
    alive: np.ndarray | None = None,
    failed: np.ndarray | None = None,
    leave: np.ndarray | None = None,
    check_tilt: bool = True,
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Team errors and crash codes of every env in one compiled pass.

    Returns ``(E_f, E_c, reason)``, each (B,): E_f = sqrt(Σ over undirected edges
    i<j with a_ij > 0 or a_ji > 0 of ‖p_i − p_j − (Δ_i − Δ_j)‖²) and
    E_c = ‖mean_i p_i − χ_d(t)‖ (m); reason 0 (none), 1 (non-finite state),
    2 (tilt above ``termination.tilt_limit_deg``), 3 (farther than
    ``bound_radius`` from χ_d), 4 (below ``ground_height``). The O(n²)
    collision check is not done here. ``reference_position`` (B, 3) and
    ``edges`` (E, 2) may be passed to avoid recomputing them.

    With ``[[failures]]``: ``alive`` (B, n) bool leaves dropped-out agents out of
    the errors (edges between remaining agents; their centroid against χ_d plus
    their mean offset minus the team's) and the checks; an agent of ``failed``
    (B, n) that would crash sets its entry of ``leave`` (B, n, written) instead of
    the env's reason. None: every agent alive, none failed.

    ``check_tilt=False`` skips the tilt check (the ideal inner loop, where the
    attitude is not flown and a tilt means nothing).
    """
    if reference_position is None:
        reference_position = scenario.reference(state.t)[0]
    if edges is None:
        edges = scenario.topology.edges()
    term = scenario.termination
    nb = state.batch
    e_f, e_c = np.empty(nb), np.empty(nb)
    reason = np.zeros(nb, dtype=np.int64)
    if alive is None and (failed is not None or leave is not None):
        raise ValueError("failed and leave need alive")
    offsets = np.ascontiguousarray(scenario.offsets, dtype=np.float64)
    _ERRORS_AND_CRASH[nb >= PARALLEL_BATCH](
        state.x,
        np.ascontiguousarray(reference_position, dtype=np.float64),
        np.ascontiguousarray(edges, dtype=np.int64).reshape(-1, 2),
        offsets,
        offsets.mean(axis=0),
        alive,
        failed,
        float(np.deg2rad(term.tilt_limit_deg)) if check_tilt else math.inf,
        float(term.bound_radius),
        0.0 if term.ground_height is None else float(term.ground_height),
        term.ground_height is not None,
        e_f,
        e_c,
        reason,
        leave,
    )
    return e_f, e_c, reason


def team_errors(state: WorldState, scenario: Scenario) -> tuple[FloatArray, FloatArray]:
    """Formation error E_f and centroid error E_c, each (B,), in metres (see :func:`assess`)."""
    e_f, e_c, _ = assess(state, scenario)
    return e_f, e_c


def tilt(state: WorldState) -> FloatArray:
    """Tilt of each thrust axis from vertical, (B, n), radians (:func:`metrics.tilt`)."""
    return metrics.tilt(state.x[..., 6:9])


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
