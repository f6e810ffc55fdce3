"""How an episode ends, and who is still in the team: collisions and ``[[failures]]``.

The compiled crash check (non-finite state, tilt, bounds, ground) is
``world.assess``; this module adds what it does not know: the collision check
(:data:`~quadformation.codes.CrashCode.COLLISION`) and the scenario's failures,
applied before a period's step (:func:`apply_failures`) and taken into the
errors and crash codes after it (:func:`assess_with_failures`). A failed drone
that would crash leaves the team instead of ending the episode.
"""

from __future__ import annotations

import numpy as np

from .._types import P_THRUST_CAP, FloatArray
from ..codes import CrashCode
from ..scenario import Scenario
from ..sim import world

#: ``failed`` codes (``infos["failed"]``): 0 none, then these.
FAILED_MOTOR_OUT = 1
FAILED_DROP_OUT = 2


def collisions(scenario: Scenario, x: FloatArray, alive: np.ndarray | None = None) -> np.ndarray:
    """Per env (B,) int64: ``CrashCode.COLLISION`` where two agents are closer than
    ``termination.collision_radius``, else 0 (O(n²)). ``alive`` (B, n): departed
    drones are out of the way."""
    batch, n = x.shape[0], x.shape[1]
    radius = scenario.termination.collision_radius
    if radius is None or n < 2:
        return np.zeros(batch, dtype=np.int64)
    p = x[..., 0:3]
    gap = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
    idx = np.arange(n)
    gap[:, idx, idx] = np.inf
    if alive is not None:
        gone = ~alive
        gap[gone[:, :, None] | gone[:, None, :]] = np.inf
    return np.where(gap.min(axis=(1, 2)) < radius, int(CrashCode.COLLISION), 0)


def apply_failures(
    scenario: Scenario, state: world.WorldState, failed: np.ndarray, alive: np.ndarray
) -> None:
    """Fail the agents whose failure time has come (before this period's step), in
    place: ``failed`` (B, n) gets their ``FAILED_*`` code; a motor_out caps the
    agent's thrust (``P_THRUST_CAP``), a drop_out clears ``alive``."""
    tol = 1e-9 * scenario.time.control_period
    for f in scenario.failures:
        hit = (state.t + tol >= f.time) & (failed[:, f.agent] == 0) & alive[:, f.agent]
        if not hit.any():
            continue
        if f.kind == "motor_out":
            failed[hit, f.agent] = FAILED_MOTOR_OUT
            state.params[hit, f.agent, P_THRUST_CAP] = f.fraction * scenario.thrust_max
        else:
            failed[hit, f.agent] = FAILED_DROP_OUT
            alive[hit, f.agent] = False


def assess_with_failures(
    state: world.WorldState,
    scenario: Scenario,
    reference_position: FloatArray,
    edges: np.ndarray,
    alive: np.ndarray,
    failed: np.ndarray,
    *,
    check_tilt: bool,
) -> tuple[FloatArray, FloatArray, np.ndarray]:
    """Errors and crash codes over the agents still in the team; a failed agent that
    would crash leaves it (``alive`` is cleared in place) and the errors are taken
    again without it. Returns ``(E_f, E_c, crash_code)``, (B,) each."""
    leave = np.zeros_like(alive)
    spared = alive & (failed > 0)
    args = (state, scenario, reference_position, edges)
    e_f, e_c, code = world.assess(*args, alive, spared, leave, check_tilt=check_tilt)
    if leave.any():
        alive &= ~leave
        e_f, e_c, code = world.assess(*args, alive, spared & alive, leave, check_tilt=check_tilt)
    return e_f, e_c, code
