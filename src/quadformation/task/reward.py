"""The task's reward: formation and centroid errors, effort, the crash penalty.

Pure functions over the world's arrays; :class:`~quadformation.task.core.FormationCore`
calls them every step.

Reward (per env, ``reward_mode="team"``, the same for every agent)::

    r = −(w_f·E_f + w_c·E_c) − w_u·mean_i ‖a_i‖² − crash_penalty·[crash]

``reward_shape="bounded"`` replaces each error term −w·e by ``w·s/(s + e)``, with
``s = error_scale`` (m): a reward in (0, w] per term that is w at zero error,
w/2 at e = s, and still falls, as 1/e, tens of metres away. The team then earns
more by flying on than by crashing, whatever its error; under the default
``"linear"`` shape every step costs the error, so a learner far from the
formation can raise its return by ending the episode early (docs/benchmark.md).

``reward_mode="local"`` gives agent i
``r_i = −(w_f·e_i + w_c·b_i·‖e_L,i‖) − w_u·‖a_i‖² − crash_penalty·[crash]``,
with ``e_i = sqrt(Σ_{j ∈ N_i} ‖p_i − p_j − Δ_ij‖²)`` over its own in-edges and
``e_L,i`` its leader-relative error (13): terms agent i can observe.

On the step that ends an episode by a crash, every error term (E_f, E_c, e_i,
b_i‖e_L,i‖) that is not finite or exceeds its cap is replaced by the cap, so the
terminal reward and infos stay finite (a numerical blow-up gives NaN errors):

    cap_f = sqrt(Σ_{edges i<j} (2R + ‖Δ_i − Δ_j‖)²),  cap_c = R + max_i ‖Δ_i − mean Δ‖,

R the bound radius: the largest values the errors can take while every agent
is within R of the reference, i.e. on any step that did not crash (both at most
``ERROR_CAP_LIMIT``). Steps that did not crash are never touched.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._types import FloatArray
from ..scenario import Scenario

REWARD_MODES = ("team", "local")
REWARD_SHAPES = ("linear", "bounded")
# Upper limit of the error caps (m): far above any bound radius in use, and small
# enough that rewards built from capped errors stay inside float32's range (SB3
# casts rewards to float32) for reward weights up to 1e8.
ERROR_CAP_LIMIT = 1e30


def is_real_number(value: object) -> bool:
    """A Python or numpy int or float, not a bool."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


@dataclass(frozen=True)
class RewardConfig:
    """Reward weights (see the module docstring)."""

    formation_weight: float = 1.0
    centroid_weight: float = 1.0
    effort_weight: float = 0.0
    crash_penalty: float = 10.0
    mode: str = "team"
    shape: str = "linear"
    error_scale: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.mode, str) or self.mode not in REWARD_MODES:
            raise ValueError(f"reward_mode={self.mode!r} is not one of {REWARD_MODES}")
        if not isinstance(self.shape, str) or self.shape not in REWARD_SHAPES:
            raise ValueError(f"reward_shape={self.shape!r} is not one of {REWARD_SHAPES}")
        s = self.error_scale
        if not (is_real_number(s) and np.isfinite(s) and s > 0):
            raise ValueError(f"error_scale={s!r}: expected a finite number > 0 (m)")
        object.__setattr__(self, "error_scale", float(s))
        for name in ("formation_weight", "centroid_weight", "effort_weight", "crash_penalty"):
            v = getattr(self, name)
            if not (is_real_number(v) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}={v!r}: expected a finite number >= 0")
            object.__setattr__(self, name, float(v))  # numpy numbers become Python floats


def error_caps(scenario: Scenario, edges: np.ndarray | None = None) -> tuple[float, float]:
    """``(cap_f, cap_c)`` of the module docstring: the largest formation and centroid
    (or leader-relative) errors possible while every agent is within the bound
    radius R of the reference, at most ``ERROR_CAP_LIMIT``."""
    radius = float(scenario.termination.bound_radius)
    offsets = np.asarray(scenario.offsets, dtype=np.float64)
    if edges is None:
        edges = scenario.topology.edges()
    pairs = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    gaps = np.linalg.norm(offsets[pairs[:, 0]] - offsets[pairs[:, 1]], axis=-1)
    with np.errstate(over="ignore"):
        cap_f = float(np.sqrt(np.sum((2.0 * radius + gaps) ** 2)))
        spread = np.linalg.norm(offsets - offsets.mean(axis=0), axis=-1)
        cap_c = radius + float(spread.max(initial=0.0))
    return min(cap_f, ERROR_CAP_LIMIT), min(cap_c, ERROR_CAP_LIMIT)


def capped(e: FloatArray, cap: float, terminated: np.ndarray) -> FloatArray:
    """``e`` with the crashed envs' entries capped (NaN -> cap); ``e`` itself if none crashed."""
    if not terminated.any():
        return e
    out = e.copy()
    out[terminated] = np.fmin(e[terminated], cap)
    return out


def local_errors(
    scenario: Scenario, x: FloatArray, t: FloatArray, alive: np.ndarray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Per-agent in-edge formation error e_i and leader error b_i‖e_L,i‖, (B, n) each,
    for plant states ``x`` (B, n, 12) at times ``t`` (B,). ``alive`` (B, n): with
    ``[[failures]]``, departed neighbours are out of the formation."""
    topo = scenario.topology
    # A diverged plant gives inf/NaN here (capped by reward() on its crash step).
    with np.errstate(invalid="ignore", over="ignore"):
        rel = x[..., 0:3] - scenario.offsets
        d = rel[:, :, None, :] - rel[:, topo.neighbors, :]
        heard = topo.mask
        if alive is not None:
            heard = heard & alive[:, topo.neighbors]
        sq = np.einsum("bikc,bikc->bik", d, d) * heard
        e_i = np.sqrt(sq.sum(axis=-1))
        pd, _, _ = scenario.reference(t)
        e_l = rel + scenario.offsets.mean(axis=0) - pd[:, None, :]
        lead = (topo.leader > 0) * np.linalg.norm(e_l, axis=-1)
    return e_i, lead


def _linear(e: FloatArray) -> FloatArray:
    return -e


def _bounded(scale: float) -> Callable[[FloatArray], FloatArray]:
    def term(e: FloatArray) -> FloatArray:
        return scale / (scale + e)

    return term


def reward(
    config: RewardConfig,
    e_f: FloatArray,
    e_c: FloatArray,
    actions: np.ndarray,
    terminated: np.ndarray,
    caps: tuple[float, float],
    local: tuple[FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """Rewards (B, n) of the module docstring from the team errors ``e_f``, ``e_c`` (B,)
    (already capped on crash steps), the normalised ``actions`` (B, n, A) and
    ``terminated`` (B,). ``local``: :func:`local_errors` (required in the ``local``
    mode; capped here on crash steps, with ``caps`` = :func:`error_caps`)."""
    rc = config
    crash = rc.crash_penalty * terminated
    term = _linear if rc.shape == "linear" else _bounded(rc.error_scale)
    effort: np.ndarray | float = 0.0
    if rc.effort_weight:
        effort = np.einsum("bia,bia->bi", actions, actions, dtype=np.float64)
    if rc.mode == "team":
        r = rc.formation_weight * term(e_f) + rc.centroid_weight * term(e_c) - crash
        if rc.effort_weight:
            r = r - rc.effort_weight * effort.mean(axis=1)  # type: ignore[union-attr]
        return np.repeat(r[:, None], actions.shape[1], axis=1)
    if local is None:
        raise ValueError("reward mode 'local' needs the local errors (task.reward.local_errors)")
    e_i, lead = local
    if terminated.any():
        cap_f, cap_c = caps
        e_i[terminated] = np.fmin(e_i[terminated], cap_f)  # NaN -> the cap
        lead[terminated] = np.fmin(lead[terminated], cap_c)
    r = rc.formation_weight * term(e_i) + rc.centroid_weight * term(lead)
    r = r - rc.effort_weight * effort
    return r - crash[:, None]
