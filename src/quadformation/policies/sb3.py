"""Policies from Stable-Baselines3 models: the shipped weights and any saved PPO model.

stable-baselines3 and torch are imported only when a model is loaded.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..control.gains import Gains, get_gains
from ..task.core import FormationCore
from ..task.memory import WIDTH, Memory, check_seconds
from ..task.pooling import SlotPooling, pooled_layout, pooling_of
from .analytic import ExpertPolicy, check_gate_radius, combine_residual, residual_gate

#: Shipped SB3 models: name -> file name (searched by :func:`weights_path`).
LEARNED_POLICIES = {
    "residual-ppo": "residual_ppo.zip",  # training seed 0
    "residual-ppo-seed1": "residual_ppo_seed1.zip",
    "residual-ppo-seed2": "residual_ppo_seed2.zip",
    "ppo": "ppo_scratch.zip",  # from scratch on the raw observation, training seed 0
    "ppo-seed1": "ppo_scratch_seed1.zip",
    "ppo-seed2": "ppo_scratch_seed2.zip",
    "ippo": "ippo.zip",  # learned-only, training seed 0
    "ippo-seed1": "ippo_seed1.zip",
    "ippo-seed2": "ippo_seed2.zip",
}
#: The learned rows trained on several seeds: row name -> its models, one per seed
#: (the row is seed 0; its other seeds are the names ``<row>-seed<k>`` above).
SEED_GROUPS = {
    row: (row, *others)
    for row in LEARNED_POLICIES
    if (others := tuple(n for n in LEARNED_POLICIES if n.startswith(f"{row}-seed")))
}
TRAINING_COMMAND = "python baselines/train_residual.py"
MODEL_KINDS = ("residual", "policy")
#: A model's ``actor`` (its JSON): the error actor, or the edge actor (any in-degree).
ACTORS = ("errors", "edge", "edge_leader")


@dataclass(frozen=True)
class ObservationNormalizer:
    """``clip((o − mean)/√(var + epsilon), −clip, clip)``: SB3 ``VecNormalize``'s rule, frozen."""

    mean: np.ndarray
    var: np.ndarray
    epsilon: float
    clip: float

    @classmethod
    def from_metadata(cls, spec: Any, size: int, where: str) -> ObservationNormalizer:
        """Validate the ``observation_normalization`` entry of a model's metadata."""
        if not isinstance(spec, Mapping):
            raise ValueError(f"{where}: observation_normalization={spec!r}, expected an object")
        arrays = {}
        for key in ("mean", "var"):
            try:
                v = np.asarray(spec.get(key), dtype=np.float64)
            except (TypeError, ValueError):
                v = np.full(0, np.nan)
            if v.shape != (size,) or not np.all(np.isfinite(v)) or (key == "var" and v.min() < 0):
                raise ValueError(
                    f"{where}: observation_normalization.{key} must be {size} finite numbers"
                    + (" >= 0" if key == "var" else "")
                )
            arrays[key] = v
        scalars = {}
        for key in ("epsilon", "clip"):
            x = spec.get(key)
            bad = isinstance(x, bool) or not isinstance(x, int | float)
            if bad or not (0 < x < math.inf):
                raise ValueError(
                    f"{where}: observation_normalization.{key}={x!r}, expected a number > 0"
                )
            scalars[key] = float(x)
        return cls(arrays["mean"], arrays["var"], scalars["epsilon"], scalars["clip"])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        z = (obs - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(z, -self.clip, self.clip).astype(np.float32)


class SB3Policy:
    """An SB3 model, optionally as a residual on the expert.

    ``act(o) = π(n(o))`` or, with ``scale``, ``clip(expert(o) + scale·π(n(o)), −1, 1)``
    (the rule of :class:`~quadformation.envs.residual.ResidualVecEnv`), where
    ``n`` is the model's frozen observation normalisation (identity if none).
    With ``hold`` > 1, π is evaluated at the first step of an episode and every
    ``hold`` steps after it, and held in between (the expert runs every step).
    ``seen``: the number of leading observation entries π reads (None: all); a
    model trained without ``[comms]`` reads the observation without its data ages.
    ``base_gains``: the gains of the expert the residual was trained on (None: the
    scenario's); a residual is only meaningful on top of the base it learned.
    ``gate_radius`` (m): the residual's dead-zone (:func:`~.analytic.error_gate`,
    evaluated every step on the current observation); None: no gate.
    ``followers_only``: the residual acts only on agents without a leader link
    (:func:`~.analytic.follower_mask`).
    ``leak_seconds``, ``filter_seconds``: π also reads each agent's leaky error
    integral (with that τ) and disturbance estimate (with that τ_d) after the
    observation (:mod:`~quadformation.task.memory`), advanced at every step as
    in training; None: it does not read that feature.
    ``pooled``: π reads the observation with its neighbour slots summed into one
    (True or ``"sum"``), or into two split by hops to the leader (``"hop"``,
    ``"hop_normalised"``; :mod:`~quadformation.task.pooling`), so it runs on any graph (``seen`` is
    then unused: the pooled view has no data ages).
    ``edge``: the model's actor is the edge actor
    (:class:`~quadformation.policies.learn.EdgeMlpExtractor`), evaluated on every
    neighbour slot of the observation whatever the graph's in-degree.
    """

    def __init__(
        self,
        model: Any,
        core: FormationCore,
        scale: float | None = None,
        normalizer: ObservationNormalizer | None = None,
        hold: int = 1,
        seen: int | None = None,
        base_gains: Gains | None = None,
        gate_radius: float | None = None,
        leak_seconds: float | None = None,
        filter_seconds: float | None = None,
        pooled: bool | str = False,
        followers_only: bool = False,
        edge: bool = False,
    ) -> None:
        if edge and (pooled or normalizer is not None or seen is not None):
            raise ValueError("the edge actor reads the raw neighbour slots: no pooling, "
                             "normalisation or truncated view")  # fmt: skip
        if edge and (leak_seconds is not None or filter_seconds is not None):
            raise ValueError("the edge actor reads no memory features")
        self.edge = edge
        self._edge_leader: list[int] | None = None  # the leader entries an edge actor reads
        if edge:
            from .learn import edge_has_leader_term, error_indices

            if edge_has_leader_term(model.policy):
                self._edge_leader = error_indices(core.layout)[0]
        self.followers_only = followers_only
        self.model = model
        self.pooled = pooled
        pooling = pooling_of(pooled, "pooled")
        self._pool = None if pooling is None else SlotPooling(core.scenario, core.layout, pooling)
        self.gate_radius = check_gate_radius(gate_radius, "gate_radius")
        self._layout = core.layout
        self.seen = seen
        self.scale = scale
        self.normalizer = normalizer
        self.hold = hold
        self.expert = ExpertPolicy(core, base_gains) if scale is not None else None
        self._pi: np.ndarray | None = None
        self._age = np.zeros(core.batch * core.n_agents, dtype=np.int64)
        self.memory = (
            None
            if leak_seconds is None and filter_seconds is None
            else Memory(
                core.layout,
                core.batch * core.n_agents,
                core.scenario.time.control_period,
                leak_seconds,
                filter_seconds,
            )
        )

    def reset(self, rows: np.ndarray | None = None) -> None:
        """Clear the expert's observer state (residual models), the held π and
        the memory features."""
        if self.expert is not None:
            self.expert.reset(rows)
        self._age[slice(None) if rows is None else rows] = 0
        if self.memory is not None:
            self.memory.reset(rows)

    def _policy(self, obs: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        if self.edge:  # SB3's predict clips its mean to the action box: so does this
            from .learn import edge_mean, edge_slot_errors

            leader = None if self._edge_leader is None else obs[:, self._edge_leader]
            mean = edge_mean(self.model.policy, edge_slot_errors(obs, self._layout), leader)
            return np.clip(mean, -1.0, 1.0).astype(np.float32)
        if self._pool is not None:
            obs = self._pool(obs, rows)
        elif self.seen is not None:
            obs = obs[:, : self.seen]
        if self.memory is not None:
            obs = self.memory.append(obs, rows)
        seen = obs if self.normalizer is None else self.normalizer(obs)
        pi, _ = self.model.predict(seen, deterministic=True)
        return np.asarray(pi, dtype=np.float32).reshape(obs.shape[0], -1)

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if self.memory is not None:  # 0 on an episode's first step, then one period a step
            self.memory.update(obs)
        if self.hold == 1 or self._pi is None or self._pi.shape[0] != obs.shape[0]:
            self._pi = self._policy(obs)
            self._age = np.zeros(obs.shape[0], dtype=np.int64)
        else:
            due = np.flatnonzero(self._age % self.hold == 0)
            if due.size:
                self._pi[due] = self._policy(obs[due], due)
        self._age += 1
        pi = self._pi
        if self.expert is None:
            return np.clip(pi, -1.0, 1.0)
        gate = residual_gate(obs, self._layout, self.gate_radius, self.followers_only)
        return combine_residual(self.expert.act(obs), pi, self.scale, gate)


def weights_path(name: str) -> Path:
    """The file of a shipped model (a name of ``LEARNED_POLICIES``, e.g. ``"ippo"``).

    Looks in ``<package>/weights`` (installed) and then in the repository's
    ``baselines/weights``; raises FileNotFoundError naming both and the
    training command when neither holds it.
    """
    if name not in LEARNED_POLICIES:
        raise ValueError(f"policy={name!r} is not one of {sorted(LEARNED_POLICIES)}")
    fname = LEARNED_POLICIES[name]
    package = Path(__file__).resolve().parents[1]  # the installed package, or src/quadformation
    candidates = [package / "weights" / fname, package.parents[1] / "baselines" / "weights" / fname]
    for p in candidates:
        if p.is_file():
            return p
    raise FileNotFoundError(
        f"weights of policy {name!r} not found (looked for {[str(p) for p in candidates]}); "
        f"train them with `{TRAINING_COMMAND}`"
    )


def read_model_metadata(path: str | Path) -> dict[str, Any]:
    """The metadata JSON beside an SB3 model (see the module docstring); ``{}`` if absent."""
    meta_path = Path(path).with_suffix(".json")
    if not meta_path.is_file():
        return {"kind": "policy"}
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"model metadata {str(meta_path)!r} is not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise ValueError(f"model metadata {str(meta_path)!r}: expected a JSON object")
    kind = meta.get("kind", "policy")
    if kind not in MODEL_KINDS:
        raise ValueError(f"model metadata {str(meta_path)!r}: kind={kind!r} not in {MODEL_KINDS}")
    hold = meta.get("hold", 1)
    if isinstance(hold, bool) or not isinstance(hold, int) or hold < 1:
        raise ValueError(f"model metadata {str(meta_path)!r}: hold={hold!r}, expected an int >= 1")
    if kind == "residual":
        scale = meta.get("scale")
        if (
            isinstance(scale, bool)
            or not isinstance(scale, int | float)
            or not (math.isfinite(scale) and scale > 0)
        ):
            raise ValueError(
                f"model metadata {str(meta_path)!r}: scale={scale!r}, expected a number > 0"
            )
        check_gate_radius(
            meta.get("gate_radius"), f"model metadata {str(meta_path)!r}: gate_radius"
        )
        followers = meta.get("followers_only", False)
        if not isinstance(followers, bool):
            raise ValueError(
                f"model metadata {str(meta_path)!r}: followers_only={followers!r}, "
                "expected true or false"
            )
    return {**meta, "kind": kind}


def load_sb3(path: Path, core: FormationCore, cache: dict[Path, Any] | None) -> SB3Policy:
    meta = read_model_metadata(path)
    for key, have in (
        ("action_mode", core.action_mode),
        ("absolute_observations", core.layout.absolute),
    ):
        if key in meta and meta[key] != have:
            raise ValueError(
                f"model {str(path)!r} was trained with {key}={meta[key]!r}; the benchmark "
                f"env has {key}={have!r}"
            )
    if cache is not None and path in cache:
        model = cache[path]
    else:
        try:
            from stable_baselines3 import PPO
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ImportError(
                "SB3 policies need stable-baselines3: pip install 'quadformation[rl]'"
            ) from exc
        model = PPO.load(str(path), device="cpu")
        if cache is not None:
            cache[path] = model
    where = f"model metadata {str(path.with_suffix('.json'))!r}"
    seconds: dict[str, float | None] = {}
    for entry, key in (
        ("error_integral", "leak_seconds"),
        ("disturbance_estimate", "filter_seconds"),
    ):
        spec = meta.get(entry)
        if spec is not None and not isinstance(spec, Mapping):
            raise ValueError(f"{where}: {entry}={spec!r}, expected an object")
        seconds[key] = (
            None if spec is None else check_seconds(spec.get(key), f"{where}: {entry}.{key}")
        )
    pooled = meta.get("pooled_slots", False)
    pooling = pooling_of(pooled, where)
    actor = meta.get("actor", "errors")
    if actor not in ACTORS:
        raise ValueError(f"{where}: actor={actor!r}, expected one of {ACTORS}")
    edge = actor != "errors"
    if edge and (pooling is not None or any(v is not None for v in seconds.values())):
        raise ValueError(f"{where}: the edge actor takes no pooled_slots or memory features")
    if edge:
        from .learn import EdgeMlpExtractor, edge_has_leader_term

        extractor = getattr(model.policy, "mlp_extractor", None)
        has = isinstance(extractor, EdgeMlpExtractor) and edge_has_leader_term(model.policy)
        if not isinstance(extractor, EdgeMlpExtractor) or has != (actor == "edge_leader"):
            what = "an edge actor with a leader term" if has else type(extractor).__name__
            raise ValueError(f"{where}: actor={actor!r}, but the model's actor is {what}")
    full = tuple(model.observation_space.shape)
    extra = WIDTH * sum(v is not None for v in seconds.values())  # π reads them after the obs
    shape = (full[0] - extra,) if len(full) == 1 else full
    lay = core.layout
    # A model trained without [comms] reads a comms scenario's observation without
    # the data ages at its end (the entries before them have the same layout).
    seen = lay.comms_start if lay.comms and shape == (lay.comms_start,) else None
    given = lay.size if pooling is None else pooled_layout(lay, pooling).size
    if edge:  # any in-degree: it reads each neighbour slot through the scenario's layout
        seen, given = None, shape[0]
    if shape != (given,) and (seen is None or pooling is not None):
        raise ValueError(
            f"model {str(path)!r} expects observations of shape {full}"
            + (f" ({shape[0]} + {extra} of memory features)" if extra else "")
            + f"; scenario {core.scenario.name!r} gives ({given},)"
            + (
                " with its slots pooled (another action mode or absolute part)"
                if pooling is not None
                else " (another max in-degree or action mode; a model trained with "
                "train_residual.py --pooled reads any in-degree)"
            )
        )
    scale = float(meta["scale"]) if meta["kind"] == "residual" else None
    norm = meta.get("observation_normalization")
    if norm is not None:
        norm = ObservationNormalizer.from_metadata(norm, full[0], where)
        if edge:
            raise ValueError(f"{where}: the edge actor takes no observation_normalization")
    base = meta.get("base_gains")  # weights trained before 0.2 name fast_attitude here
    base_gains = (
        None if base is None else get_gains(base, f"{path.with_suffix('.json')}: base_gains")
    )
    layer = meta.get("base_observer_layer")  # the base's observer (20) boundary layer, m/s
    if layer is not None:
        try:
            base_gains = (base_gains or core.scenario.gains).replace(position_observer_layer=layer)
        except ValueError as exc:
            raise ValueError(f"{path.with_suffix('.json')}: base_observer_layer: {exc}") from None
    gate = meta.get("gate_radius") if meta["kind"] == "residual" else None
    followers = bool(meta.get("followers_only", False)) and meta["kind"] == "residual"
    hold = int(meta.get("hold", 1))
    return SB3Policy(
        model, core, scale, norm, hold, None if pooling is not None else seen, base_gains, gate,
        seconds["leak_seconds"], seconds["filter_seconds"], pooled, followers, edge,
    )  # fmt: skip
