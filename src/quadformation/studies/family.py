"""A generated family of scenarios, and how often the expert solves it.

``draw_scenario(seed)`` draws one member, from its seed alone:

* n from 4 to 12 agents, in a polygon of about 1 m spacing;
* a ring, a chain or a random connected graph (undirected), with one or two
  leader links on distinct agents;
* Table 1's disturbances plus a constant wind of a uniformly random direction
  and a magnitude up to 0.6 m/s²;
* starts drawn uniformly in a 10 m cube around the origin (each env its own,
  from the reset seed);
* Tc = 10 ms, the coupled plant, the ``default`` gain preset, 60 s.

``quadformation family --draws 100 --out results/family`` flies the expert once
on each of ``draws`` members (draw k from seed ``seed + k``, its episode reset
with the same seed) and writes ``family.json``: per draw its parameters, T*
(max(E_f, E_c) below 5 cm to the end), the final-10 s errors and how it ended,
and the fraction solved (T* within the episode, no crash). It runs on any
backend of :mod:`quadformation.studies.backends`; ``docs/family.md`` shows the
committed run.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..control.gains import Gains
from ..scenario import Scenario
from . import backends
from .benchmark import PairJob, run_pair

GRAPHS = ("ring", "chain", "random")
N_RANGE = (4, 12)
MAX_WIND = 0.6  # m/s²
CUBE = 10.0  # m, edge of the start cube
DURATION = 60.0  # s


def draw_spec(
    seed: int, graph_weight: float = 1.0, gains: str | Gains = "default"
) -> dict[str, Any]:
    """The scenario mapping of family member ``seed`` (see the module docstring).

    ``graph_weight``: every edge's weight a_ij (the family's is 1); the draws do
    not depend on it, so a study of it compares the same members. ``gains``: the
    controller's gain preset or a :class:`~quadformation.control.gains.Gains` (the
    family's is ``default``); the draws do not depend on it either."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(N_RANGE[0], N_RANGE[1] + 1))
    graph = str(rng.choice(GRAPHS))
    leaders = sorted(int(i) for i in rng.choice(n, size=int(rng.integers(1, 3)), replace=False))
    topology: dict[str, Any] = {"kind": graph, "leader": leaders, "weight": graph_weight}
    if graph == "random":
        topology.update(
            edge_probability=float(rng.uniform(0.2, 0.5)), seed=int(rng.integers(2**31))
        )
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    wind = (direction * rng.uniform(0.0, MAX_WIND)).round(6).tolist()
    half = CUBE / 2
    return {
        "name": f"family_{seed}",
        "description": f"family member {seed}: {n} agents, {graph} graph, leaders {leaders}",
        "n_agents": n,
        "time": {"duration": DURATION, "control_period": 0.01},
        "topology": topology,
        "formation": {"kind": "polygon", "radius": max(1.0, n / (2 * math.pi))},
        "reference": {"kind": "helix"},
        "initial": {"region": [[-half, -half, -half], [half, half, half]]},
        "disturbance": {
            "position": [{"type": "paper"}, {"type": "wind", "value": wind}],
            "attitude": [{"type": "paper"}],
        },
        "controller": {"gains": gains}
        if isinstance(gains, str)
        else {"gains": "default", **gains.as_dict()},
    }


def draw_scenario(seed: int, graph_weight: float = 1.0, gains: str | Gains = "default") -> Scenario:
    """Family member ``seed`` as a validated :class:`~quadformation.scenario.Scenario`."""
    return Scenario.from_dict(draw_spec(seed, graph_weight, gains))


def run(
    out: str | Path | None,
    *,
    draws: int = 100,
    seed: int = 0,
    graph_weight: float = 1.0,
    gains: str | Gains = "default",
    backend: str = "local",
    address: str | None = None,
) -> dict[str, Any]:
    """Fly the expert on ``draws`` members; write ``family.json`` in ``out`` (if given)."""
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
        raise ValueError(f"draws={draws!r}: expected a whole number >= 1")
    seeds = [seed + k for k in range(draws)]
    jobs = [
        PairJob(draw_scenario(s, graph_weight, gains), f"family_{s}", "expert", "expert", 1, s)
        for s in seeds
    ]
    results = backends.run(run_pair, jobs, backend=backend, address=address)
    members = []
    for s, (row, _) in zip(seeds, results, strict=True):
        ep = row["per_episode"][0]
        spec = draw_spec(s, graph_weight, gains)
        solved = ep["convergence_time"] is not None and not ep["crashed"]
        members.append(
            {
                "seed": s,
                "n_agents": spec["n_agents"],
                "graph": spec["topology"]["kind"],
                "leaders": spec["topology"]["leader"],
                "wind": spec["disturbance"]["position"][1]["value"],
                "solved": solved,
                "convergence_time": ep["convergence_time"],
                "formation_error_rms_final": ep["formation_error_rms_final"],
                "centroid_error_rms_final": ep["centroid_error_rms_final"],
                "crash_reason": ep["crash_reason"],
            }
        )
    report = {
        "draws": draws,
        "seed": seed,
        "graph_weight": graph_weight,
        "gains": gains if isinstance(gains, str) else gains.as_dict(),
        "solved_fraction": sum(m["solved"] for m in members) / draws,
        "members": members,
    }
    if out is not None:
        d = Path(out)
        d.mkdir(parents=True, exist_ok=True)
        (d / "family.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    return report
