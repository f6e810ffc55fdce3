"""The policy benchmark harness: files, rows, statistics, determinism, policy resolution."""

from __future__ import annotations

import csv
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from quadformation import list_scenarios
from quadformation.envs.core import build_core as make_core
from quadformation.policies import POLICIES, ExpertPolicy
from quadformation.studies import benchmark as bm

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SHORT = {"time": {"duration": 5.0}}
SCENARIOS = "paper,sensor_noise"  # sensor_noise draws per-seed noise: determinism bites
EPISODES = 3
ROW_KEYS = {"policy", "scenario", "episodes", "seed", "n_agents", "duration", "per_episode"}


def run(out: Path | None, policies=("expert", "hover"), scenarios=SCENARIOS, **kw):
    kw.setdefault("episodes", EPISODES)
    kw.setdefault("overrides", SHORT)
    kw.setdefault("progress", False)
    if not isinstance(policies, dict):
        policies = list(policies)
    return bm.run_benchmark(policies, scenarios, seed=0, out=out, **kw)


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict], Path]:
    out = tmp_path_factory.mktemp("bench")
    return run(out, progress=True), out


def by(rows: list[dict], policy: str, scenario: str) -> dict:
    return next(r for r in rows if r["policy"] == policy and r["scenario"] == scenario)


# -- the small run ---------------------------------------------------------------------------
def test_writes_every_file(small: tuple[list[dict], Path]) -> None:
    rows, out = small
    for name in ("results.json", "results.csv", "results.md"):
        assert (out / name).is_file(), name
    pngs = ["final_formation_error", "return", "errors_paper", "errors_sensor_noise"]
    for name in pngs:
        assert (out / "plots" / f"{name}.png").read_bytes()[:8] == PNG_MAGIC, name
    assert json.loads((out / "results.json").read_text()) == rows
    with (out / "results.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert [(r["policy"], r["scenario"]) for r in table] == [
        (r["policy"], r["scenario"]) for r in rows
    ]
    assert float(table[0]["formation_error_rms_mean"]) == rows[0]["formation_error_rms"]["mean"]
    md = (out / "results.md").read_text().splitlines()
    assert md[0].startswith("| scenario | policy |")
    assert len([ln for ln in md if ln.startswith("| paper") or ln.startswith("| sensor")]) == 4


def test_rows_have_the_documented_keys(small: tuple[list[dict], Path]) -> None:
    rows, _ = small
    assert [(r["scenario"], r["policy"]) for r in rows] == [
        (s, p) for s in ("paper", "sensor_noise") for p in ("expert", "hover")
    ]
    for r in rows:
        assert set(r) == ROW_KEYS | set(bm.METRICS)
        assert r["episodes"] == EPISODES and len(r["per_episode"]) == EPISODES
        assert [ep["seed"] for ep in r["per_episode"]] == list(range(EPISODES))
        for key in bm.METRICS:
            assert set(r[key]) == {"mean", "ci95"} and len(r[key]["ci95"]) == 2


def test_intervals_contain_the_means(small: tuple[list[dict], Path]) -> None:
    rows, _ = small
    checked = 0
    for r in rows:
        for key in bm.METRICS:
            mean, (lo, hi) = r[key]["mean"], r[key]["ci95"]
            if mean is None:
                assert lo is None and hi is None
                continue
            assert lo <= mean + 1e-12 * max(1.0, abs(mean)) and mean <= hi + 1e-12 * max(
                1.0, abs(mean)
            ), (r["policy"], r["scenario"], key)
            checked += 1
    assert checked > 30
    # sensor noise varies across seeds: a real interval
    lo, hi = by(rows, "expert", "sensor_noise")["formation_error_rms"]["ci95"]
    assert hi - lo > 0


def test_expert_beats_hover(small: tuple[list[dict], Path]) -> None:
    rows, _ = small
    for s in ("paper", "sensor_noise"):
        key = "formation_error_rms_final"
        assert by(rows, "expert", s)[key]["mean"] < 0.6 * by(rows, "hover", s)[key]["mean"]
        assert by(rows, "expert", s)["return"]["mean"] > by(rows, "hover", s)["return"]["mean"]
    assert by(rows, "hover", "paper")["control_effort"]["mean"] == pytest.approx(0.0, abs=1e-12)


def test_deterministic(small: tuple[list[dict], Path], tmp_path: Path) -> None:
    _, out = small
    run(tmp_path, plots=False)
    assert (tmp_path / "results.json").read_bytes() == (out / "results.json").read_bytes()
    assert (tmp_path / "results.md").read_bytes() == (out / "results.md").read_bytes()


# -- errors ----------------------------------------------------------------------------------
def test_seed_table_averages_each_group_over_its_members(
    small: tuple[list[dict], Path],
) -> None:
    """Two "seeds" (expert and hover here): the group's cell is the mean of their
    means with the lower and the higher one beside it; crash counts add up."""
    from quadformation.studies.benchmark_report import seed_table

    rows, _ = small
    table = seed_table(rows, {"pair": ["expert", "hover"], "absent": ["expert", "nope"]})
    assert "absent" not in table  # a group with a member that did not run is left out
    lines = [ln for ln in table.splitlines() if ln.startswith("| paper | pair (2)")]
    assert len(lines) == 1
    a, b = by(rows, "expert", "paper"), by(rows, "hover", "paper")
    m = [a["formation_error_rms"]["mean"], b["formation_error_rms"]["mean"]]
    want = f"{np.mean(m):.3g} [{min(m):.3g}, {max(m):.3g}]"
    assert lines[0].split(" | ")[2] == want
    bad = round(a["diverged"]["mean"] * EPISODES) + round(b["diverged"]["mean"] * EPISODES)
    assert lines[0].rstrip(" |").endswith(f"{bad}/{2 * EPISODES}")


def test_unknown_policy_names_it_and_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match=r"policy='expertt'.*'expert'.*'linear-consensus'"):
        run(None, policies=["expert", "expertt"], scenarios="paper")
    with pytest.raises(TypeError, match="policy=42"):
        run(None, policies=[42], scenarios="paper")


def test_unknown_scenario_names_it_and_the_available_ones() -> None:
    with pytest.raises(ValueError, match=r"scenario='papr'.*'paper'.*'stress'"):
        run(None, scenarios="paper,papr")


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="episodes=0"):
        run(None, scenarios="paper", episodes=0)
    with pytest.raises(ValueError, match="repeat"):
        run(None, policies=["hover", "hover"], scenarios="paper")
    with pytest.raises(FileNotFoundError, match=r"missing\.zip"):
        run(None, policies=["missing.zip"], scenarios="paper")


# -- policies --------------------------------------------------------------------------------
def zero_acceleration(obs: np.ndarray) -> np.ndarray:
    return np.zeros((obs.shape[0], 3), dtype=np.float32)


def test_callable_policy(small: tuple[list[dict], Path]) -> None:
    rows, _ = small
    got = run(None, policies=[zero_acceleration], scenarios="paper", plots=False)
    assert got[0]["policy"] == "zero_acceleration"
    hover = by(rows, "hover", "paper")
    # zero acceleration is the hover command in acceleration mode
    for key in ("formation_error_rms", "return", "min_separation"):
        assert got[0][key]["mean"] == pytest.approx(hover[key]["mean"], rel=1e-9)
    named = run(None, policies={"zero": zero_acceleration}, scenarios="paper", plots=False)
    assert named[0]["policy"] == "zero"


def test_analytic_names_resolve() -> None:
    core = make_core("paper", 2)
    for name in POLICIES:
        pol = bm.resolve_policy(name, core)
        obs = core.reset(seed=0).reshape(-1, core.layout.size)
        pol.reset()
        a = pol.act(obs)
        assert a.shape == (6, core.actions.dim) and np.all(np.abs(a) <= 1.0)


def test_crashed_episode_is_frozen_and_others_unaffected() -> None:
    n = 3

    def climb_env0(obs: np.ndarray) -> np.ndarray:
        a = np.zeros((obs.shape[0], 3), dtype=np.float32)
        a[:n, 2] = 1.0  # env 0 climbs at full acceleration until out of bounds
        return a

    core = make_core("paper", 3, **SHORT)
    batch = bm.run_episodes(bm.CallablePolicy(climb_env0), core, seed=0)
    hover = bm.run_episodes(bm.resolve_policy("hover", core), core, seed=0)
    e0 = batch.episodes[0]
    assert e0["crash_reason"] == "out_of_bounds" and e0["crashed"] == 1.0
    assert e0["diverged"] == 1.0 and e0["convergence_time"] is None
    assert e0["steps"] < core.max_cycles
    assert np.all(np.isnan(batch.formation_error[e0["steps"] + 1 :, 0]))
    for b in (1, 2):
        assert batch.episodes[b]["steps"] == core.max_cycles
        got, want = batch.episodes[b], hover.episodes[b]
        assert got.keys() == want.keys()
        for key, v in want.items():
            assert got[key] == (pytest.approx(v, rel=1e-9) if isinstance(v, float) else v), key


def test_min_separation_uses_edges_for_large_teams() -> None:
    core = make_core("random_50", 1, time={"duration": 0.02})
    assert core.n_agents > bm.PAIRWISE_MAX_AGENTS  # the edges rule applies here
    ep = bm.run_episodes(bm.resolve_policy("hover", core), core, seed=0).episodes[0]
    p = core.state.x[0, :, 0:3]  # after 2 hover steps, near the initial positions
    e = core.scenario.topology.edges()
    along_edges = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=-1).min()
    assert ep["min_separation"] == pytest.approx(along_edges, rel=0.05)


# -- SB3 models ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sb3_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from quadformation import make_sb3_vec_env

    venv = make_sb3_vec_env("paper", 1)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, seed=0, device="cpu")
    path = tmp_path_factory.mktemp("models") / "tiny.zip"
    model.save(path)
    return path


def test_sb3_residual_model(sb3_model: Path, tmp_path: Path) -> None:
    import shutil

    residual = tmp_path / "res.zip"
    shutil.copy(sb3_model, residual)
    residual.with_suffix(".json").write_text(
        json.dumps({"kind": "residual", "scale": 0.2, "scenario": "paper"})
    )
    core = make_core("paper", 2)
    pol = bm.resolve_policy(str(residual), core)
    plain = bm.resolve_policy(sb3_model, core)
    expert = ExpertPolicy(core)
    obs = core.reset(seed=0).reshape(-1, core.layout.size)
    pol.reset()
    expert.reset()
    pi = plain.act(obs)
    want = np.clip(expert.act(obs) + 0.2 * pi, -1.0, 1.0)
    np.testing.assert_allclose(pol.act(obs), want, atol=1e-6)
    assert pi.shape == (6, 3) and np.all(np.abs(pi) <= 1.0)
    # and through the harness, by path
    rows = run(None, policies=[str(residual)], scenarios="paper", episodes=2, plots=False)
    assert rows[0]["policy"] == str(residual) and rows[0]["return"]["mean"] is not None


def test_observation_normalization_is_applied(sb3_model: Path, tmp_path: Path) -> None:
    import shutil

    normed = tmp_path / "normed.zip"
    shutil.copy(sb3_model, normed)
    core = make_core("paper", 2)
    size = core.layout.size
    mean = np.linspace(-1.0, 1.0, size)
    var = np.linspace(0.5, 4.0, size)
    spec = {"mean": mean.tolist(), "var": var.tolist(), "epsilon": 1e-8, "clip": 2.0}
    normed.with_suffix(".json").write_text(
        json.dumps({"kind": "policy", "observation_normalization": spec})
    )
    pol = bm.resolve_policy(normed, core)
    plain = bm.resolve_policy(sb3_model, core)
    obs = core.reset(seed=0).reshape(-1, size)
    seen = np.clip((obs - mean) / np.sqrt(var + 1e-8), -2.0, 2.0).astype(np.float32)
    assert np.any(np.abs((obs - mean) / np.sqrt(var)) > 2.0)  # the clip is exercised
    np.testing.assert_array_equal(pol.act(obs), plain.act(seen))
    assert not np.array_equal(pol.act(obs), plain.act(obs))


def test_held_model_is_evaluated_every_hold_steps(sb3_model: Path, tmp_path: Path) -> None:
    import shutil

    held = tmp_path / "held.zip"
    shutil.copy(sb3_model, held)
    held.with_suffix(".json").write_text(json.dumps({"kind": "residual", "scale": 0.2, "hold": 3}))
    core = make_core("paper", 2)
    pol = bm.resolve_policy(held, core)
    seen: list[int] = []
    predict = pol.model.predict

    def counting(obs, deterministic=True):
        seen.append(len(obs))
        return predict(obs, deterministic=deterministic)

    pol.model.predict = counting
    obs = core.reset(seed=0).reshape(-1, core.layout.size)
    pol.reset()
    for _ in range(7):
        pol.act(obs)
    assert seen == [6, 6, 6]  # steps 0, 3, 6
    pol.reset(np.array([1, 4]))
    pol.act(obs)
    assert seen == [6, 6, 6, 2]  # only the reset rows start a new hold


def test_model_metadata_is_validated(sb3_model: Path, tmp_path: Path) -> None:
    import shutil

    bad = tmp_path / "bad.zip"
    shutil.copy(sb3_model, bad)
    core = make_core("paper", 1)
    for meta, match in (
        ({"kind": "magic"}, "kind='magic'"),
        ({"kind": "residual"}, "scale=None"),
        ({"kind": "residual", "scale": -1}, "scale=-1"),
        ({"kind": "policy", "action_mode": "thrust_torque"}, "action_mode='thrust_torque'"),
        ({"kind": "policy", "hold": 0}, "hold=0"),
        ({"observation_normalization": [1, 2]}, "observation_normalization=\\[1, 2\\]"),
        ({"observation_normalization": {"mean": [0.0], "var": [1.0]}}, "mean must be 41"),
        (
            {"observation_normalization": {"mean": [0.0] * 41, "var": [-1.0] * 41}},
            "var must be 41 finite numbers >= 0",
        ),
        (
            {
                "observation_normalization": {
                    "mean": [0.0] * 41,
                    "var": [1.0] * 41,
                    "epsilon": 1e-8,
                    "clip": "big",
                }
            },
            "clip='big'",
        ),
    ):
        bad.with_suffix(".json").write_text(json.dumps(meta))
        with pytest.raises(ValueError, match=match):
            bm.resolve_policy(bad, core)
    bad.with_suffix(".json").unlink()
    star = make_core("star_10", 1)  # the hub's in-degree: another observation size
    with pytest.raises(ValueError, match=r"observations of shape .* --pooled reads any in-degree"):
        bm.resolve_policy(bad, star)


def test_a_pair_that_cannot_run_stops_the_run_before_any_episode_or_is_left_out(
    sb3_model: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A per-slot model on a scenario of another in-degree: the run names the pair
    and its reason before any pair runs; ``skip_incompatible`` runs the rest and
    lists the pair in ``skipped.json`` (and removes a list an earlier run left)."""
    ran: list[tuple[str, str]] = []
    run_pair = bm.run_pair

    def recording(job: bm.PairJob, cache: dict | None = None) -> tuple:
        ran.append((job.policy_label, job.scenario_label))
        return run_pair(job, cache)

    monkeypatch.setattr(bm, "run_pair", recording)
    short = {"time": {"duration": 0.05}}
    policies = {"tiny": sb3_model, "hover": "hover"}
    with pytest.raises(
        ValueError,
        match=r"1 \(policy, scenario\) pair cannot run .*"
        r"--skip-incompatible.*tiny on star_10: model .* expects observations",
    ):
        bm.run_benchmark(policies, "paper,star_10", episodes=1, out=tmp_path / "a",
                         progress=False, overrides=short, plots=False)  # fmt: skip
    assert ran == [] and not (tmp_path / "a").exists()
    rows = bm.run_benchmark(policies, "paper,star_10", episodes=1, out=tmp_path / "b",
                            progress=False, overrides=short, plots=False,
                            skip_incompatible=True)  # fmt: skip
    assert [(r["policy"], r["scenario"]) for r in rows] == ran == [
        ("tiny", "paper"), ("hover", "paper"), ("hover", "star_10"),
    ]  # fmt: skip
    (listed,) = json.loads((tmp_path / "b" / "skipped.json").read_text(encoding="utf-8"))
    assert (listed["policy"], listed["scenario"]) == ("tiny", "star_10")
    assert "expects observations of shape" in listed["reason"]
    bm.run_benchmark(policies, "paper", episodes=1, out=tmp_path / "b", progress=False,
                     overrides=short, plots=False, skip_incompatible=True)  # fmt: skip
    assert not (tmp_path / "b" / "skipped.json").exists()


def test_the_cli_lists_the_pairs_it_left_out(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("stable_baselines3")
    from quadformation.cli import main

    argv = ["benchmark", "--policies", "hover,ppo", "--scenarios", "star_10", "--episodes",
            "1", "--out", str(tmp_path), "--no-progress"]  # fmt: skip
    assert main(argv) == 2
    assert "--skip-incompatible" in capsys.readouterr().err
    assert main([*argv, "--skip-incompatible"]) == 0
    out = capsys.readouterr().out
    assert "| star_10 | hover |" in out
    assert "left out 1 (policy, scenario) pair that cannot run" in out
    assert "ppo on star_10" in out


def test_weights_path(monkeypatch: pytest.MonkeyPatch) -> None:
    # The shipped weights are in the checkout and in the wheel.
    for name, file in bm.LEARNED_POLICIES.items():
        p = bm.weights_path(name)
        assert p.is_file() and p.name == file
    # A registered model whose file is missing says how to make it.
    monkeypatch.setitem(bm.LEARNED_POLICIES, "ghost-ppo", "ghost.zip")
    with pytest.raises(FileNotFoundError, match=r"ghost\.zip.*train_residual\.py"):
        bm.weights_path("ghost-ppo")
    with pytest.raises(ValueError, match="'expert'"):
        bm.weights_path("expert")


@pytest.mark.parametrize("name", ["ippo", "residual-ppo"])
def test_a_learned_policy_drives_a_parallel_env_as_the_expert_does(name: str) -> None:
    """make_policy's learned policies take the ParallelEnv's dicts, and give each agent
    the action its row gets from act() (memory features and holds advanced once a
    step); a bad dict is named."""
    pytest.importorskip("stable_baselines3")
    from quadformation import formation_v0, make_policy

    env = formation_v0.parallel_env(scenario="paper", time={"duration": 0.3})
    obs, _ = env.reset(seed=0)
    first = obs
    on_dicts, on_rows = make_policy(name, env), make_policy(name, env)
    on_dicts.reset()
    on_rows.reset()
    agents = env.possible_agents
    steps = 0
    while env.agents:
        acts = on_dicts(obs)
        expect = on_rows.act(np.stack([obs[a] for a in agents]))
        assert list(acts) == list(agents)
        for i, a in enumerate(agents):
            np.testing.assert_array_equal(acts[a], expect[i])
        obs, *_ = env.step(acts)
        steps += 1
    assert steps == 30
    with pytest.raises(ValueError, match=r"lack agents \['drone_1', 'drone_2'\]"):
        on_dicts({"drone_0": first["drone_0"]})
    with pytest.raises(ValueError, match=r"\['drone_7'\] not in the team"):
        on_dicts({**first, "drone_7": first["drone_0"]})
    batched = make_policy(name, make_core("paper", 2))
    with pytest.raises(ValueError, match="batch of 2 envs; pass their rows to act"):
        batched(first)


# -- suites and statistics -------------------------------------------------------------------
def test_suites() -> None:
    available = list_scenarios()
    assert bm.resolve_scenarios("paper") == ["paper"]
    assert bm.resolve_scenarios("all") == available
    stress = bm.resolve_scenarios("stress")
    assert stress == bm.SUITES["stress"] and set(stress) <= set(available)
    assert bm.resolve_scenarios("paper, stress,paper") == ["paper", *stress]
    assert bm.resolve_scenarios(["wind", "paper"]) == ["wind", "paper"]


def test_summarize_and_t_quantiles(monkeypatch: pytest.MonkeyPatch) -> None:
    s = bm.summarize([1.0, 2.0, 3.0, None])
    half = 4.302653 * 1.0 / math.sqrt(3)
    assert s["mean"] == 2.0
    assert s["ci95"] == pytest.approx([2.0 - half, 2.0 + half], rel=1e-6)
    assert bm.summarize([None]) == {"mean": None, "ci95": [None, None]}
    assert bm.summarize([5.0]) == {"mean": 5.0, "ci95": [5.0, 5.0]}
    # Closed forms: df = 1 is Cauchy, t = tan(π(p − 1/2)); df = 2, t = (2p − 1)/√(2p(1 − p)).
    p = 0.975
    closed = {1: math.tan(math.pi * (p - 0.5)), 2: (2 * p - 1) / math.sqrt(2 * p * (1 - p))}
    try:
        from scipy.stats import t as student_t
    except ImportError:
        student_t = None
    monkeypatch.setitem(sys.modules, "scipy", None)  # import fails: the table
    for df, want in closed.items():
        assert bm.t_quantile_975(df) == pytest.approx(want, rel=1e-6)
    table = [bm.t_quantile_975(df) for df in range(1, 31)]
    assert all(a > b for a, b in itertools.pairwise(table))  # falls with df
    assert table[-1] > 1.96 and bm.t_quantile_975(31) == 1.96
    if student_t is not None:
        want = [float(student_t.ppf(p, df)) for df in range(1, 31)]
        assert table == pytest.approx(want, rel=1e-6)


def test_suite_hash_follows_the_suites_content(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert bm.suite_hash("heldout") == bm.suite_hash("heldout")
    assert bm.suite_hash("heldout") != bm.suite_hash("validation")
    held = set(bm.SUITES["heldout"])
    assert not held & set(bm.SUITES["validation"]) and not held & {"train_mix"}
    src = Path(__file__).resolve().parents[1] / "envs" / "heldout_chain10.toml"
    copy = tmp_path / "heldout_chain10.toml"
    copy.write_text(src.read_text(encoding="utf-8"), encoding="utf-8")
    monkeypatch.setitem(bm.SUITES, "heldout", [str(copy)])
    before = bm.suite_hash("heldout")
    copy.write_text(copy.read_text().replace("duration = 40.0", "duration = 41.0"))
    assert bm.suite_hash("heldout") != before
    with pytest.raises(ValueError, match="suite='all'"):
        bm.suite_hash("all")


def test_min_separation_is_one_metric_for_the_rollout_and_the_benchmark() -> None:
    from quadformation.task import metrics

    rng = np.random.default_rng(3)
    p = rng.normal(size=(700, 5, 3))
    brute = min(
        np.linalg.norm(p[t, i] - p[t, j]) for t in range(700) for i in range(5) for j in range(i)
    )
    assert metrics.min_separation(p) == pytest.approx(brute, rel=1e-14)
    per_row = metrics.min_pair_distance(p, metrics.all_pairs(5))
    assert per_row.min() == metrics.min_separation(p)  # the benchmark's streaming form
    assert metrics.min_separation(p[:, :1]) == np.inf  # one agent: no pair
