"""``simulate``: run a policy on a scenario and log everything (the reproduction API)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._packed import IL_DHAT
from .._types import FloatArray
from ..codes import CRASH_REASONS
from ..control.expert import make_expert
from ..control.gains import Gains, get_gains
from ..scenario import Scenario, load_scenario
from ..sim.world import team_errors
from ..task import metrics
from ..task.actions import DEFAULT_ACCELERATION_SCALE
from ..task.core import FormationCore

PLANTS = {"coupled": "finite_time", "ideal": "ideal"}


@dataclass(eq=False)
class Rollout:
    """A logged run, sampled once per control period (T samples including t = 0).

    Attributes (n agents):
        t: (T,) s.  positions, velocities, attitudes, rates: (T, n, 3).
        thrust: (T, n) N applied in the period that starts at t (last sample: repeat).
        torque: (T, n, 3) τ likewise.  peak_thrust_per_step, peak_torque_per_step: (T, n).
        reference: (T, 3) χ_d.  formation_error, centroid_error: (T,) m.
        delta_true: (T, n, 3) lumped position disturbance the observer (20) estimates.
        delta_hat: (T, n, 3) its estimate.  dprime_true, dprime_hat: (T, n, 3) for (30).
        crashed: crash reason or "" ; diverged: see ``metrics``.
    """

    scenario: Scenario
    config: dict[str, Any]
    t: FloatArray
    positions: FloatArray
    velocities: FloatArray
    attitudes: FloatArray
    rates: FloatArray
    thrust: FloatArray
    torque: FloatArray
    peak_thrust_per_step: FloatArray
    peak_torque_per_step: FloatArray
    reference: FloatArray
    formation_error: FloatArray
    centroid_error: FloatArray
    delta_true: FloatArray
    delta_hat: FloatArray
    dprime_true: FloatArray
    dprime_hat: FloatArray
    crashed: str = ""
    saturated_fraction: float = 0.0
    clipped_fraction: float = 0.0

    def metrics(self, window: float = metrics.FINAL_WINDOW) -> dict[str, Any]:
        """The reproduction's metrics (units: s, m, N, deg); ``window`` is the final window."""
        t = self.t
        err = np.maximum(self.formation_error, self.centroid_error)
        fin = metrics.final_window(t, window)
        finite = bool(np.all(np.isfinite(self.positions)))
        steady = metrics.rms(err, fin) if finite else float("inf")
        tilt = np.degrees(metrics.tilt(self.attitudes))
        t5, t1 = metrics.CONVERGENCE_THRESHOLD, metrics.FINE_CONVERGENCE_THRESHOLD
        out = {
            "convergence_time_5cm": metrics.convergence_time(t, err, t5) if finite else None,
            "convergence_time_1cm": metrics.convergence_time(t, err, t1) if finite else None,
            "formation_error_rms_final": metrics.rms(self.formation_error, fin),
            "centroid_error_rms_final": metrics.rms(self.centroid_error, fin),
            "observer_error_rms_position": _observer_rms(self.delta_hat, self.delta_true, fin),
            "observer_error_rms_attitude": _observer_rms(self.dprime_hat, self.dprime_true, fin),
            "peak_thrust": float(np.nanmax(self.peak_thrust_per_step)),
            "peak_tilt_deg": float(np.nanmax(tilt)),
            "peak_torque": float(np.nanmax(self.peak_torque_per_step)),
            "min_separation": metrics.min_separation(self.positions),
            "crashed": self.crashed,
            "saturated_fraction": self.saturated_fraction,
            "action_clipped_fraction": self.clipped_fraction,
            "diverged": metrics.diverged((not finite) or self.crashed != "", steady),
            "duration": float(t[-1]),
        }
        return {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in out.items()
        }


def _observer_rms(estimate: FloatArray, truth: FloatArray, window: np.ndarray) -> float:
    """RMS estimation error over the samples of ``window`` where an estimate exists
    (none at the final sample, nor anywhere for the ideal plant's attitude)."""
    err = estimate - truth
    rows = window & np.isfinite(err).all(axis=(1, 2))
    return metrics.rms(err, rows) if rows.any() else float("nan")


#: Most logged (sample, agent) pairs of one rollout: each holds 30 float64 (240 bytes),
#: so the logs stay under about 1.9 GB (the paper's run logs 4001 × 3).
MAX_LOG_ENTRIES = 8_000_000
_LOG_BYTES_PER_ENTRY = 30 * 8  # 9 (T, n, 3) logs and 3 (T, n) logs of float64


def _check_log_size(sc: Scenario) -> None:
    """Refuse a rollout whose preallocated logs would exceed MAX_LOG_ENTRIES."""
    samples = sc.time.max_cycles + 1
    entries = samples * sc.n_agents
    if entries > MAX_LOG_ENTRIES:
        raise ValueError(
            f"simulate: duration={sc.time.duration:g} s at control_period="
            f"{sc.time.control_period:g} s logs {samples} samples × {sc.n_agents} agents = "
            f"{entries} entries ({entries * _LOG_BYTES_PER_ENTRY / 1e9:.1f} GB); allowed at "
            f"most {MAX_LOG_ENTRIES} entries ({MAX_LOG_ENTRIES * _LOG_BYTES_PER_ENTRY / 1e9:.1f}"
            " GB): shorten the duration, lengthen the control period, or step an env instead"
        )


def simulate(
    scenario: str | Path | Scenario = "paper",
    policy: str | Callable[[np.ndarray], np.ndarray] = "expert",
    *,
    plant: str = "coupled",
    gains: str | Gains | None = None,
    derivative: str | None = None,
    action_mode: str = "acceleration",
    acceleration_scale: float = DEFAULT_ACCELERATION_SCALE,
    observation_dtype: str = "float32",
    control_period: float | None = None,
    physics_step: float | None = None,
    duration: float | None = None,
    seed: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> Rollout:
    """Run ``policy`` on ``scenario`` and log the rollout.

    Args:
        scenario: a preset or file name, a path, or a ``Scenario``.
        policy: ``"expert"`` (the paper's controller from local observations) or a
            callable mapping observations (n, obs_dim) float32 to actions (n, A).
        plant: ``"coupled"`` (the attitude loop in the loop) or ``"ideal"`` (the
            commanded thrust vector is realised exactly).
        gains: ``"default"``, ``"paper"`` or a ``Gains``; default: the scenario's.
        derivative: override of the Φ_d derivative source ("none", "levant", "linear").
        action_mode: ``"acceleration"`` (the world runs the attitude loop at the
            physics rate) or ``"thrust_torque"`` (the expert runs both loops at the
            control period).
        acceleration_scale: m/s² per unit action in acceleration mode, the box the
            expert's virtual control u is clipped to per axis (default 40, the
            env's); raise it for starts far enough that the first commands clip.
        observation_dtype: ``"float32"`` (the env's default) or ``"float64"``: the
            expert's observers then integrate the observations as computed.
        control_period: override of the scenario's control period (s).
        physics_step: override of the scenario's physics step (s).
        duration: override of the scenario's duration (s).
        seed: seed of the scenario's randomisation.
        progress: called with the number of steps done, for progress bars.
    """
    if plant not in PLANTS:
        raise ValueError(f"plant={plant!r} is not one of {sorted(PLANTS)}")
    sc = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    time = {
        k: v
        for k, v in (
            ("control_period", control_period),
            ("physics_step", physics_step),
            ("duration", duration),
        )
        if v is not None
    }
    g = get_gains(gains) if gains is not None else sc.gains
    if derivative is not None:
        g = g.replace(derivative=derivative)
    ctrl = {"gains": "default", **g.as_dict()}
    sc = sc.replace(time=time, controller=ctrl)
    _check_log_size(sc)
    core = FormationCore(
        sc,
        1,
        action_mode=action_mode,
        inner_loop=PLANTS[plant],
        acceleration_scale=acceleration_scale,
        observation_dtype=observation_dtype,
    )
    n = sc.n_agents
    if policy == "expert":
        expert = make_expert(core)

        def act(o: np.ndarray) -> np.ndarray:
            return expert(o)

    elif callable(policy):
        expert = None
        act = policy  # type: ignore[assignment]
    else:
        raise ValueError(f"policy={policy!r}: expected 'expert' or a callable")
    steps = core.max_cycles
    T = steps + 1
    log = {
        k: np.full((T, n, 3), np.nan)
        for k in (
            "positions",
            "velocities",
            "attitudes",
            "rates",
            "torque",
            "delta_true",
            "delta_hat",
            "dprime_true",
            "dprime_hat",
        )
    }
    thrust = np.full((T, n), np.nan)
    peak_t = np.full((T, n), np.nan)
    peak_tau = np.full((T, n), np.nan)
    t = np.arange(T) * sc.time.control_period
    e_f = np.full(T, np.nan)
    e_c = np.full(T, np.nan)
    obs = core.reset(seed=seed)
    s = core.state
    assert s is not None
    log["delta_true"][0] = s.lumped_position[0]
    crashed = ""
    sat = 0
    clipped = 0

    def record(k: int) -> None:
        log["positions"][k] = s.x[0, :, 0:3]
        log["velocities"][k] = s.x[0, :, 3:6]
        log["attitudes"][k] = s.x[0, :, 6:9]
        log["rates"][k] = s.x[0, :, 9:12]

    record(0)
    e_f0, e_c0 = team_errors(s, sc)
    e_f[0], e_c[0] = e_f0[0], e_c0[0]
    for k in range(steps):
        action = np.asarray(act(obs.reshape(n, -1)), dtype=np.float32).reshape(1, n, -1)
        if expert is not None:
            clipped += int(expert.clipped.sum())
            # After its call at sample k the expert holds its estimates for time t_k.
            log["delta_hat"][k] = expert.delta_hat
            if core.mode == "thrust_torque":
                log["dprime_hat"][k] = expert.dprime_hat
        obs, _, term, _, info = core.step(action)
        sat += int(info["saturated"].sum())
        thrust[k] = s.applied[0, :, 0]
        log["torque"][k] = s.applied[0, :, 1:4]
        peak_t[k] = s.peak[0, :, 0]
        peak_tau[k] = s.peak[0, :, 1]
        # True disturbances at the end of the period (sample k + 1); the inner
        # loop's attitude estimate is advanced through the period too.
        log["delta_true"][k + 1] = s.lumped_position[0]
        log["dprime_true"][k + 1] = s.lumped_attitude[0]
        if core.mode == "acceleration":
            log["dprime_hat"][k + 1] = s.ctrl[0, :, IL_DHAT : IL_DHAT + 3]
        record(k + 1)
        e_f[k + 1] = info["formation_error_measured"][0]  # computed by the step itself
        e_c[k + 1] = info["centroid_error_measured"][0]
        if progress is not None:
            progress(k + 1)
        if term[0]:
            crashed = CRASH_REASONS[int(info["crash_code"][0])]
            T = k + 2
            break
    cut = slice(0, T)
    return Rollout(
        scenario=sc,
        config={
            "plant": plant,
            "gains": g.as_dict(),
            "action_mode": action_mode,
            "acceleration_scale": acceleration_scale,
            "observation_dtype": observation_dtype,
            "control_period": sc.time.control_period,
            "physics_step": sc.time.physics_step,
            "duration": sc.time.duration,
            "seed": seed,
        },
        t=t[cut],
        positions=log["positions"][cut],
        velocities=log["velocities"][cut],
        attitudes=log["attitudes"][cut],
        rates=log["rates"][cut],
        thrust=thrust[cut],
        torque=log["torque"][cut],
        peak_thrust_per_step=peak_t[cut],
        peak_torque_per_step=peak_tau[cut],
        reference=sc.reference(t[cut])[0],
        formation_error=e_f[cut],
        centroid_error=e_c[cut],
        delta_true=log["delta_true"][cut],
        delta_hat=log["delta_hat"][cut],
        dprime_true=log["dprime_true"][cut],
        dprime_hat=log["dprime_hat"][cut],
        crashed=crashed,
        saturated_fraction=sat / max(1, n * (T - 1)),
        clipped_fraction=clipped / max(1, n * (T - 1)),
    )
