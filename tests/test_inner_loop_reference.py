"""The compiled inner loop against a slow per-agent reference of one control period.

``world.step`` runs (26) → differentiator → (32) → limits → (30) → RK4 in one
numba kernel, on blocks of agent rows, with ``_vmath``'s polynomial sin/cos/pow
and FMA contraction. The reference below is one agent, one control period, in
plain Python loops, in the order ``world``'s module docstring and ``_pack`` /
``_step_blocks`` / ``_plant_rows`` / ``_unpack`` document:

* per period: (26) (``laws.thrust_and_attitude``, with ``laws.heading``'s tilt
  cone) from the command u; in acceleration mode the inner loop's start rule (a
  loop whose flag is 0 starts its differentiators at Φ_d and its observer ω̂ at
  the measured rates); the thrust limits, then a failed motor's cap;
* per substep: the disturbances at the RK4 stage times t + j·h/2; in
  acceleration mode, each axis's differentiator advanced (``laws.differentiate``),
  (32) (``laws.attitude_law``) as τ = J°/l°·α, the torque limit, and observer (30)
  (``laws.observer_step``) fed l°/J°·τ of the applied τ; in thrust_torque mode the
  commanded τ, limited; in acceleration_ideal mode no torque, the attitude set to
  Φ_d at rest before and after the substep; then the plant (2)-(3)
  (``dynamics.derivative``) by the classical RK4, written out here;
* the period's outputs: the mean nominal realised acceleration, the lumped
  disturbances of (20) and (29), the last applied (T, τ), the peaks and the
  saturation flag.

Every law is called through its ``py_func`` (the Python source numba compiles),
with its compiled callees replaced by their ``py_func``\\ s too and ``_vmath``
by the C library (``math``; :func:`_python`): the reference is the equations in
double precision, sharing no compiled code, no polynomial and no block layout
with the kernel. The disturbances are evaluated directly (a sine per stage
time), not by the kernel's rotation recurrence.

Since the reference runs the laws' own source, an edit of ``laws.py`` moves the
kernel and the reference alike: the comparison checks how the kernel composes
the laws (order, arguments, limits, stage times, packing), and
:func:`test_the_reference_laws_are_the_printed_equations` anchors the laws
themselves to the equations written out in numpy.

Covered: every action mode; in acceleration mode the derivative sources none,
Levant and linear, the attitude observer's compensation on and off, (32)'s β1
at 3/4 (square roots) and off it (the power); the tilt
cone on and off; true mass, inertia, arm and moment factor off their nominal
values; the actuator limits enforced (with commands past both the thrust and
the torque limits) and not; attitude disturbances as angular accelerations and
as torques; fresh and running inner loops; both RK4 trigonometries of the
kernel; the serial and the threaded builds. Not covered: gusts (their
Ornstein-Uhlenbeck draws happen outside the kernel, in
``ChannelArrays.advance_gusts``, and within a period a gust is a constant part
of the bias, which the constant disturbance exercises), a failed motor's thrust
cap (``[[failures]]``; the reference applies ``P_THRUST_CAP`` but it is inf
here) and the semi-implicit Euler integrator.
"""

from __future__ import annotations

import functools
import math
import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from numba import njit
from numba.core.dispatcher import Dispatcher

from quadformation import _vmath, load_scenario
from quadformation._packed import IL_DHAT, IL_DIFF, IL_RATE_HAT, IL_READY
from quadformation._types import (
    P_ARM,
    P_ARM_NOM,
    P_J,
    P_J_NOM,
    P_MASS,
    P_MASS_NOM,
    P_MOMENT,
    P_MOMENT_NOM,
    P_THRUST_CAP,
)
from quadformation.control import laws
from quadformation.scenario import Scenario
from quadformation.sim import disturbances, dynamics, world

# Tolerance, |kernel − reference| <= ATOL + RTOL·|reference| elementwise. The two
# differ by rounding only: the kernel's _vmath sin/cos (2.3e-16 absolute), pow (3
# ulps), atan2/asin (3 and 4 ulps), its FMA contraction and the disturbance
# sinusoids' rotation recurrence (a few ulps of the amplitude per stage point),
# against the C library here. Measured over all cases and seeds: at most 2.6e-13
# absolute (the inner-loop state and the lumped d' of (29), whose values reach
# hundreds: l/J·τ is ~100·τ), about 1e-15 to 1e-14 of the magnitudes, using at most
# 2.2 % of this tolerance, which is still far below what a wrong sign, gain,
# argument or stage time does to one period.
RTOL = 1e-12
ATOL = 1e-12

B, N = 5, 4  # envs × agents: 20 rows, a full kernel block of 16 and a padded one
SEEDS = (0, 1, 2)
PERIODS = 2  # the second period starts from the first's inner-loop state (flag 1)
PSI_D = 0.3  # rad, a non-zero desired yaw so that (26)'s heading matters
T_STEP = 1.0  # s, when the step disturbances switch on (within the stepped periods)
FAST_RATE = 80.0  # rad/s: h·|Φ̇| > _vmath.SMALL_TURN, the kernel's sincos RK4 stages


# -- the laws as plain Python ----------------------------------------------------------

# The C library in place of _vmath: what the polynomials approximate.
_LIBM = types.SimpleNamespace(
    sin=math.sin,
    sincos=lambda x: (math.sin(x), math.cos(x)),
    pow=lambda x, a: x**a,
    asin=math.asin,
    atan2=math.atan2,
)


@functools.cache
def _python(fn: Any) -> Callable[..., Any]:
    """The plain-Python function behind a compiled helper (``fn.py_func``), its
    compiled callees replaced by theirs in turn and ``_vmath`` by :data:`_LIBM`,
    so that calling it runs no numba code (as ``_compile.specialised`` copies a
    function with globals replaced)."""
    py = fn.py_func
    scope = dict(py.__globals__)
    for name in py.__code__.co_names:
        obj = scope.get(name)
        if isinstance(obj, Dispatcher):
            scope[name] = _python(obj)
        elif obj is _vmath:
            scope[name] = _LIBM
    return types.FunctionType(py.__code__, scope, py.__name__, py.__defaults__, py.__closure__)


thrust_and_attitude = _python(laws.thrust_and_attitude)  # (26)
heading = _python(laws.heading)
ATAN2 = laws.PITCH_ATAN2
differentiate = _python(laws.differentiate)
attitude_law = _python(laws.attitude_law)  # (32)
observer_step = _python(laws.observer_step)  # (30)
derivative = _python(dynamics.derivative)  # (2)-(3)
thrust_direction = _python(dynamics.thrust_direction)
channel_value = _python(disturbances.channel_value)


def test_the_reference_runs_no_compiled_code() -> None:
    """Every global a reference law can reach is plain Python or the C library."""
    seen: set[int] = set()

    def walk(fn: types.FunctionType) -> None:
        if id(fn) in seen:
            return
        seen.add(id(fn))
        for name in fn.__code__.co_names:
            obj = fn.__globals__.get(name)
            assert not isinstance(obj, Dispatcher), (fn.__name__, name)
            assert obj is not _vmath, (fn.__name__, name)
            if isinstance(obj, types.FunctionType):
                walk(obj)

    for fn in (thrust_and_attitude, heading, differentiate, attitude_law, observer_step):
        walk(fn)
    for fn in (derivative, thrust_direction, channel_value):
        walk(fn)
    # the compiled helper has no Python wrapper: called from a compiled function
    compiled = njit(lambda a, b, c: dynamics.thrust_direction(a, b, c))
    assert thrust_direction(0.1, -0.2, 0.3) == pytest.approx(compiled(0.1, -0.2, 0.3), abs=1e-15)


def _axis_of(phi: float, theta: float, psi: float) -> np.ndarray:
    """The thrust axis of (2), written out (``_types``' frame conventions)."""
    cf, sf, ct, st, cp, sp = (f(a) for a in (phi, theta, psi) for f in (np.cos, np.sin))
    return np.array([cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct])


def test_the_reference_laws_are_the_printed_equations() -> None:
    """The laws the reference runs, against the equations written out here: the
    kernel comparison below checks how the kernel composes the laws, not the laws
    (both would follow an edit of ``laws.py``), so these anchor them."""
    rng = np.random.default_rng(7)
    sig = lambda v, a: np.sign(v) * abs(v) ** a  # noqa: E731  (8)
    m, g, h = 0.468, 9.81, 1e-3
    for _ in range(50):
        u = rng.uniform(-15.0, 15.0, 3)
        psi = rng.uniform(-1.0, 1.0)
        # (26) as printed (no cone): T_d·n̂(φ_d, θ_d, ψ_d) = m°·(u_p, u_q, u_r + g)
        thrust, phi, theta = thrust_and_attitude(*u, m, g, heading(psi, 0.0, ATAN2))
        want = m * (u + np.array([0.0, 0.0, g]))
        np.testing.assert_allclose(thrust * _axis_of(phi, theta, psi), want, atol=1e-12)
        np.testing.assert_allclose(thrust_direction(phi, theta, psi), _axis_of(phi, theta, psi))
        # the printed pitch: θ_d = arctan((u_p cψ + u_q sψ)/(u_r + g)), φ_d and T_d as above
        printed = thrust_and_attitude(*u, m, g, heading(psi, 0.0, laws.PITCH_ARCTAN))
        along = u[0] * math.cos(psi) + u[1] * math.sin(psi)
        assert printed[0] == pytest.approx(thrust, rel=1e-12)
        assert printed[1] == pytest.approx(phi, rel=1e-12, abs=1e-12)
        assert printed[2] == pytest.approx(math.atan(along / (u[2] + g)), rel=1e-12, abs=1e-12)
        # the cone: u_r + g raised to 0.25 g, the horizontal part cut to (u_r + g)·tan
        tilt = rng.uniform(0.2, 1.3)
        thrust, phi, theta = thrust_and_attitude(*u, m, g, heading(psi, tilt, ATAN2))
        w = max(u[2] + g, 0.25 * g)
        horiz = math.hypot(u[0], u[1])
        shrink = min(1.0, w * math.tan(tilt) / horiz)
        want = m * np.array([shrink * u[0], shrink * u[1], w])
        np.testing.assert_allclose(thrust * _axis_of(phi, theta, psi), want, atol=1e-12)
        # (32) as an angular acceleration, and (30): one Euler step
        ang_d, rate_d, acc_d, ang, rate, dhat = rng.uniform(-3.0, 3.0, 6)
        a_p, a_d, beta1 = 400.0, 40.0, rng.uniform(0.5, 1.0)
        beta2 = 2 * beta1 / (1 + beta1)
        want_alpha = acc_d + a_p * sig(ang_d - ang, beta1) + a_d * sig(rate_d - rate, beta2) - dhat
        alpha = attitude_law(ang_d, rate_d, acc_d, ang, rate, dhat, a_p, a_d, beta1, beta2)
        assert alpha == pytest.approx(want_alpha, rel=1e-12, abs=1e-12)
        what, bu, k1, k2 = rng.uniform(-3.0, 3.0), rng.uniform(-50, 50), 30.0, 200.0
        e = rate - what
        want_obs = (what + h * (bu + dhat + k1 * sig(e, 0.5)), dhat + h * k2 * np.sign(e))
        assert observer_step(what, dhat, rate, bu, k1, k2, h) == pytest.approx(want_obs, rel=1e-12)
        # the derivative sources: Levant's differentiator and the linear one, one Euler step
        z0, z1, z2, f = rng.uniform(-2.0, 2.0, 4)
        lip, omega = 50.0, 40.0
        v0 = -3.0 * lip ** (1 / 3) * sig(z0 - f, 2 / 3) + z1
        v1 = -1.5 * lip**0.5 * sig(z1 - v0, 0.5) + z2
        v2 = -1.1 * lip * np.sign(z2 - v1)
        levant = differentiate(z0, z1, z2, f, laws.DERIV_LEVANT, lip, omega, h)
        assert levant == pytest.approx((z0 + h * v0, z1 + h * v1, z2 + h * v2), rel=1e-12)
        linear = differentiate(z0, z1, z2, f, laws.DERIV_LINEAR, lip, omega, h)
        e = f - z0
        want_lin = (
            z0 + h * (z1 + 3 * omega * e),
            z1 + h * (z2 + 3 * omega**2 * e),
            z2 + h * omega**3 * e,
        )
        assert linear == pytest.approx(want_lin, rel=1e-12)
        assert differentiate(z0, z1, z2, f, laws.DERIV_NONE, lip, omega, h) == (z0, 0.0, 0.0)


# -- cases -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One configuration of the inner loop: action mode, derivative source, limits
    enforced or not, tilt cone (deg, 0: none), attitude observer's compensation,
    the attitude disturbance's unit, (26)'s pitch formula, and (32)'s β1 (3/4,
    the presets', goes by square roots in the kernel; others by its power)."""

    mode: str
    derivative: str = "none"
    enforce: bool = False
    tilt_deg: float = 60.0
    observer: bool = True
    unit: str = "angular_acceleration"
    pitch: str = "atan2"
    beta1: float = 0.75

    @property
    def name(self) -> str:
        parts = [self.mode, self.derivative if self.mode == "acceleration" else ""]
        parts += ["limits" if self.enforce else "free", f"cone{self.tilt_deg:g}"]
        parts += ["" if self.observer else "no_observer", "" if self.unit[0] == "a" else "torque"]
        parts += ["" if self.pitch == "atan2" else self.pitch]
        parts += ["" if self.beta1 == 0.75 else f"beta{self.beta1:g}"]
        return "-".join(p for p in parts if p)


CASES = [
    Case("acceleration", "none"),
    Case("acceleration", "none", enforce=True),
    Case("acceleration", "none", tilt_deg=0.0, unit="torque"),
    Case("acceleration", "none", tilt_deg=0.0, pitch="arctan"),
    Case("acceleration", "levant"),
    Case("acceleration", "levant", enforce=True, tilt_deg=0.0),
    Case("acceleration", "levant", observer=False, unit="torque"),
    Case("acceleration", "linear"),
    Case("acceleration", "linear", enforce=True, observer=False),
    Case("acceleration", "none", beta1=0.6),
    Case("acceleration", "levant", enforce=True, beta1=0.6),
    Case("acceleration_ideal"),
    Case("acceleration_ideal", enforce=True, tilt_deg=0.0, unit="torque"),
    Case("acceleration_ideal", tilt_deg=0.0, pitch="arctan"),
    Case("thrust_torque"),
    Case("thrust_torque", enforce=True, unit="torque"),
]
assert {c.mode for c in CASES} == set(world.MODES)


def test_the_cases_reach_every_copy_of_the_block_code() -> None:
    for cases in (CASES, THREADED_CASES):
        reached = {world._variant(c.mode, _scenario(c).gains.attitude_array()) for c in cases}
        assert reached == set(world._VARIANTS)


def _scenario(case: Case) -> Scenario:
    """4 agents with true parameters off their nominal ones (mass, inertia, arm and
    moment factor), constant + sinusoid + step disturbances on both channels, the
    default gains with the case's derivative source, cone and observer."""
    # An attitude disturbance given as a torque is divided by J (~2.5e-3 kg m²).
    att = 1.0 if case.unit == "angular_acceleration" else 2.5e-3
    return load_scenario(
        {
            "n_agents": N,
            "topology": {"kind": "ring", "leader": 0},
            "formation": {"kind": "polygon", "radius": 1.2},
            "reference": {"kind": "helix"},
            "initial": {"region": [[-4.0, -4.0, 0.0], [4.0, 4.0, 2.0]]},
            "vehicle": {
                "mass_error": 0.15,
                "randomize_mass": [-0.1, 0.1],
                "randomize_inertia": [-0.2, 0.2],
                "randomize_arm_length": [-0.1, 0.1],
                "randomize_moment_factor": [-0.1, 0.1],
            },
            "actuator": {
                "enforce": case.enforce,
                "thrust_min": 0.3 * 0.468 * 9.81,  # 0.3 m°g
                "thrust_max_ratio": 1.5,
                "torque_max": [3.0, 3.0, 20.0],
            },
            "disturbance": {
                "attitude_unit": case.unit,
                "position": [
                    {"type": "constant", "value": [0.3, -0.2, 0.1]},
                    {
                        "type": "sinusoid",
                        "amplitude": [0.5, 0.4, 0.3],
                        "frequency": [3.0, 5.0, 7.0],
                        "random_phase": True,
                    },
                    {"type": "step", "time": T_STEP, "value": [0.2, -0.1, 0.3]},
                ],
                "attitude": [
                    {"type": "constant", "value": [att * 0.5, att * -0.3, att * 0.2]},
                    {
                        "type": "sinusoid",
                        "amplitude": [att * 2.0, att * 1.5, att * 1.0],
                        "frequency": [4.0, 6.0, 9.0],
                        "random_phase": True,
                    },
                    {"type": "step", "time": T_STEP, "value": [att * 1.0, att * -1.0, att * 0.5]},
                ],
            },
            "controller": {
                "gains": "default",
                "derivative": case.derivative,
                "tilt_limit_deg": case.tilt_deg,
                "attitude_observer": case.observer,
                "psi_d": PSI_D,
                "pitch_formula": case.pitch,
                "beta1": case.beta1,
            },
        }
    )


def _random_state(sc: Scenario, seed: int) -> world.WorldState:
    """A reset batch moved to random states near hover: attitudes within ±0.5 rad,
    rates within ±2 rad/s (one agent of env 1 at ~FAST_RATE, so the kernel's block
    of rows mixes its two RK4 trigonometries), half the inner loops fresh (flag 0,
    zero state, as after a reset) and half running with random observer and
    differentiator states; each env's clock a little before the step disturbances
    (between two RK4 stage times, so that no rounding decides when they switch)."""
    rng = np.random.default_rng(1000 + seed)
    s = world.reset(sc, world.generators(seed, B))
    x = s.x
    x[..., 0:3] = rng.uniform(-5.0, 5.0, (B, N, 3))
    x[..., 3:6] = rng.uniform(-2.0, 2.0, (B, N, 3))
    x[..., 6:9] = rng.uniform(-0.5, 0.5, (B, N, 3))
    x[..., 9:12] = rng.uniform(-2.0, 2.0, (B, N, 3))
    x[1, 2, 9:12] = FAST_RATE * rng.choice([-1.0, 1.0], 3) * rng.uniform(0.9, 1.1, 3)
    s.ctrl[:] = 0.0
    for b in range(B):
        for i in range(N):
            if (b + i) % 2:
                continue  # a fresh inner loop
            c = s.ctrl[b, i]
            c[IL_RATE_HAT : IL_RATE_HAT + 3] = x[b, i, 9:12] + rng.uniform(-0.5, 0.5, 3)  # ω̂
            c[IL_DHAT : IL_DHAT + 3] = rng.uniform(-5.0, 5.0, 3)  # d̂'
            for k in range(3):
                z = IL_DIFF + 3 * k
                c[z] = x[b, i, 6 + k] + rng.uniform(-0.2, 0.2)  # z0 ≈ an angle
                c[z + 1] = rng.uniform(-2.0, 2.0)  # z1
                c[z + 2] = rng.uniform(-20.0, 20.0)  # z2
            c[IL_READY] = 1.0
    n_sub = sc.time.substeps
    tc = sc.time.control_period
    stage = rng.integers(0, 2 * n_sub, B)  # half-way between two stage times
    s.t[:] = T_STEP - tc * (stage + 0.5) / (2 * n_sub)
    return s


def _command(sc: Scenario, mode: str, rng: np.random.Generator) -> np.ndarray:
    """Random commands, (B, N, 3) or (B, N, 4), with agent 0 of each env beyond the
    thrust limit (and the tilt cone), agent 1 below the thrust minimum and, in the
    acceleration modes, agent 2 below free fall (u_r + g < 0: where the printed
    arctan of (26) and atan2 part)."""
    hover = sc.vehicle.hover_thrust
    g = sc.vehicle.gravity
    if mode == "thrust_torque":
        cmd = np.empty((B, N, 4))
        cmd[..., 0] = hover * rng.uniform(0.5, 1.3, (B, N))
        cmd[:, 0, 0] = hover * rng.uniform(1.6, 2.0, B)  # > T_max = 1.5 m°g
        cmd[:, 1, 0] = hover * rng.uniform(0.05, 0.25, B)  # < T_min = 0.3 m°g
        cmd[..., 1:] = rng.uniform(-1.5, 1.5, (B, N, 3)) * np.array(sc.actuator.torque_max)
        return cmd
    cmd = rng.uniform(-4.0, 4.0, (B, N, 3))
    cmd[:, 0, 0:2] *= 6.0  # a tilt past the 60° cone, and ‖u + g‖ > 1.5 g
    cmd[:, 1, 2] = -g * rng.uniform(0.8, 0.95, B)  # u_r + g < 0.25 g: the cone's floor
    cmd[:, 1, 0:2] = rng.uniform(-0.5, 0.5, (B, 2))
    cmd[:, 2, 2] = -g * rng.uniform(1.2, 1.6, B)  # u_r + g < 0
    return cmd


# -- the reference ---------------------------------------------------------------------


@dataclass(frozen=True)
class Setup:
    """A control period's constants, read from the scenario (not from the packed
    arrays the kernel gets)."""

    mode: str
    g: float
    h: float
    n_sub: int
    att_torque: bool
    a_p: float
    a_d: float
    beta1: float
    beta2: float
    rho1: float
    rho2: float
    source: int
    lipschitz: float
    omega: float
    psi_d: float
    tilt: float
    pitch: int
    use_obs: bool
    enforce: bool
    t_min: float
    t_max: float
    tau_max: tuple[float, float, float]

    @classmethod
    def of(cls, sc: Scenario, mode: str) -> Setup:
        gn, act = sc.gains, sc.actuator
        return cls(
            mode=mode,
            g=sc.vehicle.gravity,
            h=sc.time.physics_step,
            n_sub=sc.time.substeps,
            att_torque=sc.attitude_unit == "torque",
            a_p=gn.a_p,
            a_d=gn.a_d,
            beta1=gn.beta1,
            beta2=2.0 * gn.beta1 / (1.0 + gn.beta1),
            rho1=gn.rho1,
            rho2=gn.rho2,
            source=laws.DERIVATIVE_SOURCES[gn.derivative],
            lipschitz=gn.levant_lipschitz,
            omega=gn.linear_bandwidth,
            psi_d=gn.psi_d,
            tilt=math.radians(gn.tilt_limit_deg),
            pitch=laws.PITCH_FORMULAS[gn.pitch_formula],
            use_obs=gn.attitude_observer,
            enforce=act.enforce,
            t_min=act.thrust_min,
            t_max=sc.thrust_max,
            tau_max=tuple(act.torque_max),  # type: ignore[arg-type]
        )


Dist = Callable[[float], tuple[float, ...]]


def _disturbance(s: world.WorldState, b: int, i: int, att_torque: bool) -> Dist:
    """Agent (b, i)'s six channels (δ in m/s², d in rad/s²) as a function of time,
    evaluated directly (a torque disturbance divided by the true inertia)."""
    pd, ad = s.pos_dist, s.att_dist
    j_true = s.params[b, i, P_J : P_J + 3].copy()

    def at(t: float) -> tuple[float, ...]:
        delta = [channel_value(pd.bias, pd.sinusoids, pd.steps, b, i, k, t) for k in range(3)]
        d = [channel_value(ad.bias, ad.sinusoids, ad.steps, b, i, k, t) for k in range(3)]
        if att_torque:
            d = [d[k] / j_true[k] for k in range(3)]
        return (*delta, *d)

    return at


def _rk4(
    y: list[float], a: float, wu: tuple[float, ...], d: tuple[tuple[float, ...], ...], su: Setup
) -> list[float]:
    """One classical RK4 step of (2)-(3) of length h with T/m = ``a`` and l·τ/J = ``wu``
    held, the disturbances ``d`` at t, t + h/2 and t + h."""
    h = su.h

    def f(z: list[float], dist: tuple[float, ...]) -> list[float]:
        return list(derivative(tuple(z), thrust_direction(z[6], z[7], z[8]), a, wu, dist, su.g))

    k1 = f(y, d[0])
    k2 = f([y[m] + 0.5 * h * k1[m] for m in range(12)], d[1])
    k3 = f([y[m] + 0.5 * h * k2[m] for m in range(12)], d[1])
    k4 = f([y[m] + h * k3[m] for m in range(12)], d[2])
    return [y[m] + h / 6.0 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m]) for m in range(12)]


def reference_period(
    x: np.ndarray,
    ctrl: np.ndarray,
    prm: np.ndarray,
    cmd: np.ndarray,
    t: float,
    dist: Dist,
    su: Setup,
) -> dict[str, Any]:
    """One agent over one control period from plant state ``x`` (12), inner-loop
    state ``ctrl`` (``world.CTRL_DIM``: ω̂, d̂', z of the three axes, the flag),
    parameters ``prm`` and command ``cmd`` held from time ``t``. Returns the new
    ``x`` and ``ctrl`` and the period's outputs under ``WorldState``'s names, for
    this agent."""
    y = [float(v) for v in x]
    what = [float(ctrl[IL_RATE_HAT + k]) for k in range(3)]
    dhat = [float(ctrl[IL_DHAT + k]) for k in range(3)]
    z = [[float(ctrl[IL_DIFF + 3 * k + m]) for m in range(3)] for k in range(3)]
    flag = float(ctrl[IL_READY])
    mass, mass_nom = float(prm[P_MASS]), float(prm[P_MASS_NOM])
    arm = [prm[P_ARM], prm[P_ARM], prm[P_MOMENT]]
    arm_nom = [prm[P_ARM_NOM], prm[P_ARM_NOM], prm[P_MOMENT_NOM]]
    lj = [arm[k] / prm[P_J + k] for k in range(3)]  # true l/J (c/J for yaw)
    lj_nom = [arm_nom[k] / prm[P_J_NOM + k] for k in range(3)]
    jl_nom = [prm[P_J_NOM + k] / arm_nom[k] for k in range(3)]

    # The period: thrust and Φ_d, the inner loop's start, the thrust limits.
    sat = False
    ang = [0.0, 0.0, su.psi_d]
    tau_cmd = [0.0, 0.0, 0.0]
    if su.mode == "thrust_torque":
        thrust = float(cmd[0])
        tau_cmd = [float(v) for v in cmd[1:4]]
    else:
        thrust, phi_d, theta_d = thrust_and_attitude(
            cmd[0], cmd[1], cmd[2], mass_nom, su.g, heading(su.psi_d, su.tilt, su.pitch)
        )
        ang = [phi_d, theta_d, su.psi_d]
        if su.mode == "acceleration" and flag == 0.0:
            for k in range(3):
                z[k][0] = ang[k]
                what[k] = y[9 + k]
        if su.mode == "acceleration":
            flag = 1.0
    clips = {"thrust": False, "torque": False}  # which limit clipped (for the test's coverage)
    if su.enforce and (thrust < su.t_min or thrust > su.t_max):
        thrust = min(su.t_max, max(su.t_min, thrust))
        sat = clips["thrust"] = True
    thrust = min(thrust, float(prm[P_THRUST_CAP]))

    acc = [0.0, 0.0, 0.0]
    peak_t = peak_tau = 0.0
    tau = [0.0, 0.0, 0.0]
    d: tuple[tuple[float, ...], ...] = ()
    for s in range(su.n_sub):
        d = tuple(dist(t + j * (0.5 * su.h)) for j in (2 * s, 2 * s + 1, 2 * s + 2))
        if su.mode == "acceleration_ideal":
            y[6:12] = [*ang, 0.0, 0.0, 0.0]
        for k in range(3):
            if su.mode == "acceleration":
                z[k] = list(differentiate(*z[k], ang[k], su.source, su.lipschitz, su.omega, su.h))
                alpha = attitude_law(
                    ang[k], z[k][1], z[k][2], y[6 + k], y[9 + k],
                    dhat[k] if su.use_obs else 0.0, su.a_p, su.a_d, su.beta1, su.beta2,
                )  # fmt: skip
                tau[k] = jl_nom[k] * alpha
            elif su.mode == "thrust_torque":
                tau[k] = tau_cmd[k]
            else:
                tau[k] = 0.0
            if su.enforce and abs(tau[k]) > su.tau_max[k]:
                tau[k] = min(su.tau_max[k], max(-su.tau_max[k], tau[k]))
                sat = clips["torque"] = True
            if su.mode == "acceleration":
                what[k], dhat[k] = observer_step(
                    what[k], dhat[k], y[9 + k], lj_nom[k] * tau[k], su.rho1, su.rho2, su.h
                )
        peak_tau = max(peak_tau, *(abs(v) for v in tau))
        axis = thrust_direction(y[6], y[7], y[8])
        for k in range(3):
            acc[k] += thrust / mass_nom * axis[k] - (su.g if k == 2 else 0.0)
        peak_t = max(peak_t, thrust)
        y = _rk4(y, thrust / mass, tuple(lj[k] * tau[k] for k in range(3)), d, su)
        if su.mode == "acceleration_ideal":
            y[6:12] = [*ang, 0.0, 0.0, 0.0]

    new_ctrl = np.zeros(world.CTRL_DIM)
    new_ctrl[IL_RATE_HAT : IL_RATE_HAT + 3] = what
    new_ctrl[IL_DHAT : IL_DHAT + 3] = dhat
    new_ctrl[IL_DIFF : IL_DIFF + 9] = [*z[0], *z[1], *z[2]]
    new_ctrl[IL_READY] = flag
    e = thrust_direction(y[6], y[7], y[8])
    gap = thrust * (1.0 / mass - 1.0 / mass_nom)
    return {
        "x": np.array(y),
        "ctrl": new_ctrl,
        "u_real": np.array(acc) / su.n_sub,
        # (20)'s lumped δ at the period's end; (29)'s d' in the last substep
        "lumped_position": np.array([d[2][k] + gap * e[k] for k in range(3)]),
        "lumped_attitude": np.array([(lj[k] - lj_nom[k]) * tau[k] + d[0][3 + k] for k in range(3)]),
        "applied": np.array([thrust, *tau]),
        "peak": np.array([peak_t, peak_tau]),
        "saturated": sat,
        "clipped_thrust": clips["thrust"],
        "clipped_torque": clips["torque"],
    }


# -- the comparison --------------------------------------------------------------------

FIELDS = ("x", "ctrl", "u_real", "lumped_position", "lumped_attitude", "applied", "peak")


def reference_step(s: world.WorldState, sc: Scenario, cmd: np.ndarray, mode: str) -> dict:
    """The reference period of every agent of ``s`` (not modified), stacked as
    ``WorldState``'s arrays, with the envs' times after it."""
    su = Setup.of(sc, mode)
    rows = []
    for b in range(s.batch):
        env = []
        for i in range(s.n_agents):
            dist = _disturbance(s, b, i, su.att_torque)
            agent = (s.x[b, i], s.ctrl[b, i], s.params[b, i], cmd[b, i])
            env.append(reference_period(*agent, float(s.t[b]), dist, su))
        rows.append(env)
    extra = ("saturated", "clipped_thrust", "clipped_torque")
    out = {k: np.array([[r[k] for r in env] for env in rows]) for k in (*FIELDS, *extra)}
    out["t"] = s.t + su.n_sub * su.h
    return out


def max_differences(s: world.WorldState, ref: dict) -> dict[str, float]:
    """max |kernel − reference| and max of that over (1 + |reference|), per field."""
    out = {}
    for k in (*FIELDS, "t"):
        diff = np.abs(getattr(s, k) - ref[k])
        out[k] = float(diff.max())
        out[k + "/rel"] = float((diff / (1.0 + np.abs(ref[k]))).max())
    return out


def _step(s: world.WorldState, sc: Scenario, cmd: np.ndarray, mode: str, threaded: bool) -> None:
    """``world.step``, or the same period by the threaded build of the step kernel
    (which ``world.step`` takes for batches of ``world.PARALLEL_BATCH`` envs or more)."""
    if not threaded:
        world.step(s, sc, cmd, mode=mode)
        return
    gains = sc.gains.attitude_array()
    world.step_kernel(mode, gains, threaded=True)(*world.kernel_args(s, sc, cmd, gains))
    s.steps += 1


def run_case(
    case: Case, seed: int, threaded: bool = False
) -> tuple[list[dict[str, float]], dict[str, int]]:
    """Step a random batch of ``case`` PERIODS times, comparing ``world.step`` with the
    reference after each period. Both continue from the reference's state, so each
    comparison covers one period (the second from running inner loops, flag 1).
    Returns the max differences per period and coverage counts over agent-periods:
    thrust or torque clipped by the reference, neither, and beyond the limits (what
    an enforcing actuator would have clipped)."""
    sc = _scenario(case)
    su = Setup.of(sc, case.mode)
    s = _random_state(sc, seed)
    rng = np.random.default_rng(2000 + seed)
    start = {"x": s.x.copy(), "ctrl": s.ctrl.copy()}
    diffs = []
    counts = dict.fromkeys(("thrust", "torque", "free", "beyond_thrust", "beyond_torque"), 0)
    for _ in range(PERIODS):
        cmd = _command(sc, case.mode, rng)
        s.x[:], s.ctrl[:] = start["x"], start["ctrl"]
        ref = reference_step(s, sc, cmd, case.mode)
        _step(s, sc, cmd, case.mode, threaded)
        for k in FIELDS:
            np.testing.assert_allclose(
                getattr(s, k), ref[k], rtol=RTOL, atol=ATOL, err_msg=f"{case.name}: {k}"
            )
        np.testing.assert_array_equal(s.saturated, ref["saturated"], err_msg=case.name)
        np.testing.assert_allclose(s.t, ref["t"], rtol=0, atol=1e-15)
        diffs.append(max_differences(s, ref))
        counts["thrust"] += int(ref["clipped_thrust"].sum())
        counts["torque"] += int(ref["clipped_torque"].sum())
        counts["free"] += int((~ref["saturated"]).sum())
        thrust = ref["applied"][..., 0]
        counts["beyond_thrust"] += int(((thrust > su.t_max) | (thrust < su.t_min)).sum())
        counts["beyond_torque"] += int((np.abs(ref["applied"][..., 1:]) > su.tau_max).sum())
        start = {"x": ref["x"], "ctrl": ref["ctrl"]}
    return diffs, counts


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_step_matches_the_per_agent_reference(case: Case, seed: int) -> None:
    _, counts = run_case(case, seed)
    torques = case.mode != "acceleration_ideal"  # the ideal loop applies no torque
    if case.enforce:  # both limits clipped, and some agents stayed within them
        assert counts["thrust"] > 0 and counts["free"] > 0, counts
        assert (counts["torque"] > 0) == torques, counts
    else:  # the commands went past the limits, which held nothing back
        assert counts["thrust"] == counts["torque"] == 0, counts
        assert counts["beyond_thrust"] > 0, counts
        assert (counts["beyond_torque"] > 0) == torques, counts


# One case per copy of the block code (world._VARIANTS: "linear" shares "none"'s),
# as test_the_cases_reach_every_copy_of_the_block_code checks.
THREADED_CASES = [
    Case("acceleration", "none", enforce=True),
    Case("acceleration", "levant", enforce=True, tilt_deg=0.0),
    Case("acceleration", "none", beta1=0.6),
    Case("acceleration", "levant", beta1=0.6),
    Case("acceleration_ideal", unit="torque"),
    Case("thrust_torque", enforce=True),
]


@pytest.mark.parametrize("case", THREADED_CASES, ids=lambda c: c.name)
def test_the_threaded_build_matches_the_reference(case: Case) -> None:
    """The threaded kernel (its runs of blocks in parallel, around the same block
    code) on the same small batch."""
    run_case(case, 0, threaded=True)


def test_the_cases_reach_every_branch() -> None:
    """The random states and commands are not trivial: the cone shrinks some
    commands and floors others, an RK4 stage turns past _vmath.SMALL_TURN, and
    the inner loops start fresh (flag 0) as well as continue (flag 1)."""
    sc = _scenario(CASES[0])
    s = _random_state(sc, 0)
    cmd = _command(sc, "acceleration", np.random.default_rng(2000))
    g = sc.vehicle.gravity
    cone = math.tan(math.radians(sc.gains.tilt_limit_deg))
    horiz = np.hypot(cmd[..., 0], cmd[..., 1])
    assert np.any(horiz > (cmd[..., 2] + g) * cone)  # shrunk into the cone
    assert np.any(cmd[..., 2] + g < laws.MIN_VERTICAL_FRACTION * g)  # the cone's floor
    assert np.any(sc.time.physics_step * np.abs(s.x[..., 9:12]) > _vmath.SMALL_TURN)
    assert set(np.unique(s.ctrl[..., IL_READY])) == {0.0, 1.0}
    params = s.params
    assert np.all(params[..., P_MASS] != params[..., P_MASS_NOM])
    assert np.all(params[..., P_J : P_J + 3] != params[..., P_J_NOM : P_J_NOM + 3])
