"""Controller and observer gains of Theorems 11 and 15, Lemmas 10 and 14, with presets.

Three presets ship:

* ``"paper"``: the printed gains of Section 4.1 (k_p = a_p = 3.5, k_d = a_d = 4.5,
  α1 = β1 = 3/4, λ1 = 4, λ2 = 1, ρ1 = 5, ρ2 = 2). Its attitude loop is as slow as
  its position loop; docs/reproduction.md measures what that does in the
  coupled plant.
* ``"fast_attitude"`` (the default of 0.1): the paper's position loop and position
  observer unchanged, with a faster attitude loop and attitude observer so that
  the inner loop realises the virtual control the position loop assumes
  (time-scale separation), and a 60° cone limit on the thrust vector of (26) so
  that large formation errors (many neighbours, far starts) cannot command a
  sideways or downward thrust. The values and the measurement that chose them are
  in docs/reproduction.md, whose grid runs it.
* ``"default"``: ``fast_attitude`` with the consensus weights of (23) divided by
  each agent's d_i + b_i (row-stochastic) and the position gains 1.75x the
  paper's. Without the normalisation an agent's gain grows with its number of
  neighbours and, sampled at 10 ms behind the attitude loop, the law falls into a
  limit cycle on larger teams; docs/family.md measures both on a generated family.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from .. import _packed as P
from .. import _validate as V
from .laws import DERIVATIVE_SOURCES, PITCH_FORMULAS

# Weights of the consensus and leader terms of (23): "graph" uses a_ij and b_i
# as given (the paper); "normalised" divides both by agent i's d_i + b_i
# (row-stochastic weights), so that every agent's total gain is k_p, k_d
# whatever its number of neighbours.
CONSENSUS_WEIGHTS = ("graph", "normalised")


@dataclass(frozen=True)
class Gains:
    """Gains of the distributed formation law (23), observers (20)/(30) and attitude law (32).

    Attributes:
        k_p, k_d: position-loop gains of (23) (1/s², 1/s in the linear limit).
        alpha1: exponent α1 ∈ (0, 1) of (23) (1: the linear PD limit); α2 = 2α1/(1 + α1).
        lambda1, lambda2: position observer (20) gains λ1 (√(m/s²)·… ), λ2 (m/s³).
        a_p, a_d: attitude-law gains of (32).
        beta1: exponent β1 ∈ (0, 1) of (32); β2 = 2β1/(1 + β1) is derived.
        rho1, rho2: attitude observer (30) gains ρ1, ρ2 (rad/s³ for ρ2).
        derivative: source of φ̇_d, φ̈_d (θ, ψ alike) in (32): "none" (zero
            feed-forward), "levant" (finite-time differentiator), "linear"
            (linear tracking differentiator).
        levant_lipschitz: L of the Levant differentiator (bound on |Φ_d'''|, rad/s³).
        linear_bandwidth: ω of the linear tracking differentiator (rad/s).
        psi_d: desired yaw ψ_d (rad), the free variable of (26).
        tilt_limit_deg: cone limit on the thrust vector of (26), degrees; 0 applies
            (26) as printed (see ``laws.thrust_and_attitude``).
        pitch_formula: θ_d of (26): "atan2" (keeps the quadrant; the default) or
            "arctan", the paper's printed arctan(·/(u_r + g)), which tilts the
            thrust back upward when u_r + g < 0 (it matters only without a cone).
        position_observer, attitude_observer: switch the observers' compensation
            on or off (off gives the "no observer" ablation).
        consensus_weights: weights of the neighbour and leader terms of (23):
            "graph" (a_ij and b_i as given, the paper) or "normalised"
            (a_ij/(d_i + b_i) and b_i/(d_i + b_i), d_i = Σ_j a_ij: row-stochastic,
            so an agent's total gain does not grow with its number of neighbours).
        position_observer_layer: boundary layer of observer (20)'s sign, m/s: 0
            (every preset) is the printed sign(v − v̂), whose Euler step keeps δ̂
            on a lattice of spacing λ2·Tc; > 0 replaces it by
            sat((v − v̂)/layer) (``laws.observer_step_layered``).
    """

    k_p: float = 3.5
    k_d: float = 4.5
    alpha1: float = 0.75
    lambda1: float = 4.0
    lambda2: float = 1.0
    a_p: float = 3.5
    a_d: float = 4.5
    beta1: float = 0.75
    rho1: float = 5.0
    rho2: float = 2.0
    derivative: str = "none"
    levant_lipschitz: float = 50.0
    linear_bandwidth: float = 40.0
    psi_d: float = 0.0
    tilt_limit_deg: float = 0.0
    pitch_formula: str = "atan2"
    position_observer: bool = True
    attitude_observer: bool = True
    consensus_weights: str = "graph"
    position_observer_layer: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            where = f"gains.{f.name}"
            if f.name in ("derivative", "pitch_formula", "consensus_weights"):
                choices = {
                    "derivative": DERIVATIVE_SOURCES,
                    "pitch_formula": PITCH_FORMULAS,
                    "consensus_weights": CONSENSUS_WEIGHTS,
                }[f.name]
                V.check_choice(v, where, sorted(choices))
                continue
            if f.type in ("bool", bool):
                v = V.check_bool(v, where)
            # α = 1 is the linear (Lipschitz, asymptotic) PD limit; Theorems 11
            # and 15 need α < 1 for finite time.
            elif f.name in ("alpha1", "beta1"):
                v = V.check_real(v, where, low=0.0, low_open=True, high=1.0)
            elif f.name == "tilt_limit_deg":
                v = V.check_real(v, where, low=0.0, high=90.0, high_open=True, unit="deg")
            elif f.name == "position_observer_layer":
                v = V.check_real(v, where, low=0.0, high=V.MAX_GAIN, unit="m/s")
            elif f.name == "psi_d":
                v = V.check_real(v, where, low=-V.MAX_ANGLE, high=V.MAX_ANGLE, unit="rad")
            else:
                v = V.check_real(v, where, low=0.0, low_open=True, high=V.MAX_GAIN)
            # Canonical types (a NumPy scalar becomes a float, np.bool_ a bool).
            object.__setattr__(self, f.name, v)

    @property
    def alpha2(self) -> float:
        """α2 = 2α1/(1 + α1) of Theorem 11."""
        return 2.0 * self.alpha1 / (1.0 + self.alpha1)

    @property
    def beta2(self) -> float:
        """β2 = 2β1/(1 + β1) of Theorem 15."""
        return 2.0 * self.beta1 / (1.0 + self.beta1)

    def replace(self, **changes: Any) -> Gains:
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise TypeError(
                f"unknown gain(s) {sorted(unknown)}; allowed: {[f.name for f in fields(self)]}"
            )
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def attitude_array(self) -> np.ndarray:
        """Packed attitude-loop gains for the compiled inner loop (slots ``_packed.AG_*``)."""
        a = np.empty(P.N_ATT_GAINS)
        a[P.AG_A_P], a[P.AG_A_D] = self.a_p, self.a_d
        a[P.AG_BETA1], a[P.AG_BETA2] = self.beta1, self.beta2
        a[P.AG_RHO1], a[P.AG_RHO2] = self.rho1, self.rho2
        a[P.AG_DERIVATIVE] = DERIVATIVE_SOURCES[self.derivative]
        a[P.AG_LIPSCHITZ], a[P.AG_BANDWIDTH] = self.levant_lipschitz, self.linear_bandwidth
        a[P.AG_PSI_D] = self.psi_d
        a[P.AG_OBSERVER] = 1.0 if self.attitude_observer else 0.0
        a[P.AG_TILT] = np.deg2rad(self.tilt_limit_deg)
        a[P.AG_PITCH] = PITCH_FORMULAS[self.pitch_formula]
        return a

    def position_array(self) -> np.ndarray:
        """Packed position-loop gains for the compiled expert (slots ``_packed.PG_*``)."""
        a = np.empty(P.N_POS_GAINS)
        a[P.PG_K_P], a[P.PG_K_D] = self.k_p, self.k_d
        a[P.PG_ALPHA1], a[P.PG_ALPHA2] = self.alpha1, self.alpha2
        a[P.PG_LAMBDA1], a[P.PG_LAMBDA2] = self.lambda1, self.lambda2
        a[P.PG_OBSERVER] = 1.0 if self.position_observer else 0.0
        a[P.PG_NORMALISE] = 1.0 if self.consensus_weights == "normalised" else 0.0
        a[P.PG_LAYER] = self.position_observer_layer
        return a


PAPER = Gains()
# 0.1's default: the paper's position loop with a faster attitude loop and the cone.
FAST_ATTITUDE = Gains(
    a_p=400.0, a_d=40.0, rho1=30.0, rho2=200.0, derivative="none", tilt_limit_deg=60.0
)
# The default since 0.2: fast_attitude with row-stochastic consensus weights, so that
# an agent's total position-loop gain does not grow with its number of neighbours,
# and the position gains 1.75x the paper's: the largest multiple that keeps the
# outer loop's total velocity gain k_d = 7.9 1/s at about sqrt(a_p)/2.5 (time-scale
# separation from the 20 rad/s attitude loop). Chosen on the generated family's
# validation draws, seeds 1000-1099 (docs/family.md).
DEFAULT = FAST_ATTITUDE.replace(consensus_weights="normalised", k_p=6.125, k_d=7.875)
PRESETS: dict[str, Gains] = {"paper": PAPER, "fast_attitude": FAST_ATTITUDE, "default": DEFAULT}


def get_gains(gains: str | Gains, where: str = "gains") -> Gains:
    """Resolve a preset name or pass a ``Gains`` through; ``where`` names it in errors."""
    if isinstance(gains, Gains):
        return gains
    return PRESETS[V.check_choice(gains, where, sorted(PRESETS))]


def observer_condition(k1: float, k2: float, bound: float) -> float | None:
    """Smallest admissible k1 of (21)/(31) for rate bound ``bound``, or None if k2 <= bound.

    (21): λ2 > M2 and λ1 > √(2/(λ2 − M2))·(λ2 + M2)(1 + h)/(1 − h) for some
    h ∈ (0, 1); the infimum over h is at h → 0.
    """
    if k2 <= bound:
        return None
    return math.sqrt(2.0 / (k2 - bound)) * (k2 + bound)


def check_observer_gains(
    gains: Gains, *, position_rate_bound: float, attitude_rate_bound: float, warn: bool = True
) -> list[str]:
    """Check (21) and (31) against disturbance-rate bounds M2 and L2; report violations.

    Returns the list of violated conditions (empty when both hold) and, with
    ``warn``, emits a ``UserWarning`` for each.
    """
    problems = []
    for name, (k1, k2, bound, n1, n2) in {
        "(21) position observer": (
            gains.lambda1,
            gains.lambda2,
            position_rate_bound,
            "lambda1",
            "lambda2",
        ),
        "(31) attitude observer": (gains.rho1, gains.rho2, attitude_rate_bound, "rho1", "rho2"),
    }.items():
        need = observer_condition(k1, k2, bound)
        if need is None:
            problems.append(f"{name}: {n2}={k2} must exceed the disturbance-rate bound {bound:.4g}")
        elif k1 <= need:
            problems.append(f"{name}: {n1}={k1} must exceed {need:.4g} for bound {bound:.4g}")
    if warn:
        for p in problems:
            warnings.warn(f"observer gain condition violated: {p}", UserWarning, stacklevel=2)
    return problems
