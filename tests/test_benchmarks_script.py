"""benchmarks/run.py --quick runs end to end, with its peers and without them.

Subprocess runs (the script silences warnings itself; pytest's filterwarnings
applies to in-process code only). Both runs together take ~20 s with a warm
numba cache, ~50 s with a cold one.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from _scripts import ROOT, load_script

SCRIPT = ROOT / "benchmarks" / "run.py"
KEYS = {
    "machine",
    "config",
    "quick",
    "peers_skipped",
    "pz",
    "batched",
    "scaling",
    "expert",
    "memory",
    "physics",
    "peak",
    "cold_start",
    "seconds",
    "table",
}


def _needs(*modules: str) -> None:
    for m in modules:
        try:
            found = importlib.util.find_spec(m) is not None
        except ModuleNotFoundError:  # a dotted name whose parent is not installed
            found = False
        if not found:
            pytest.skip(f"needs {m} (the bench extra)")


def _run(tmp_path: Path, *extra: str, env: dict[str, str] | None = None) -> dict:
    out, png = tmp_path / "bench.json", tmp_path / "p.png"
    cmd = [sys.executable, str(SCRIPT), "--quick", "--out", str(out), "--plot", str(png), *extra]
    r = subprocess.run(
        cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, env=env or dict(os.environ)
    )
    assert r.returncode == 0, r.stderr[-3000:]
    res = json.loads(out.read_text(encoding="utf-8"))
    assert KEYS <= set(res), KEYS - set(res)
    assert res["quick"] is True
    assert png.stat().st_size > 0
    assert res["table"] in r.stdout
    return res


def test_quick_run_with_peers(tmp_path: Path) -> None:
    _needs("mpe2.simple_spread_v3", "vmas", "stable_baselines3", "matplotlib")
    res = _run(tmp_path)
    assert res["peers_skipped"] == {}
    # Each ratio is its two measured rates' (no timing goal is asserted: the
    # numbers are the script's to report, and a loaded CI machine would fail it).
    pz, b = res["pz"], res["batched"]
    assert pz["ratio"] == pytest.approx(pz["qf_env_steps_per_s"] / pz["mpe_env_steps_per_s"])
    for key in ("core", "gym", "sb3"):
        rate = b[f"{key}_agent_steps_per_s"]
        assert rate > 0 and math.isfinite(rate)
        assert b[f"ratio_{key}"] == pytest.approx(rate / b["vmas_agent_steps_per_s"])
        # the row is the best of the windows the JSON keeps, one per repeat
        windows = b["windows_ms"][key]
        assert len(windows) == res["config"]["repeats"]
        assert b[f"{key}_step_ms"] == pytest.approx(min(windows), rel=1e-3)
    assert res["batched"]["ratio_gym"] > 0
    assert "MPE2 simple_spread_v3: " in res["table"]
    assert "same run" in res["table"]


def test_quick_run_without_peers_notes_them(tmp_path: Path) -> None:
    """mpe2 and vmas made unimportable: the script still runs and says why rows are empty."""
    _needs("stable_baselines3", "matplotlib")
    shadow = tmp_path / "shadow"
    for name in ("mpe2", "vmas"):
        (shadow / name).mkdir(parents=True)
        (shadow / name / "__init__.py").write_text(f"raise ImportError('{name} hidden by test')\n")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(shadow), env.get("PYTHONPATH")) if p)
    res = _run(tmp_path, env=env)
    assert set(res["peers_skipped"]) == {"mpe", "vmas"}
    assert all("not installed" in why for why in res["peers_skipped"].values())
    assert "ratio" not in res["pz"]
    assert "ratio_core" not in res["batched"]
    assert res["table"].count("skipped, not installed") == 4  # rows 1, 2a, 2b, 2c
    assert res["table"].count("| n/a |") == 6  # and rows 2e (torchrl) and 7 (cold start, --quick)
    assert res["machine"]["versions"]["vmas"] is None


def _load_script():
    """benchmarks/run.py as a module, without running it."""
    return load_script(SCRIPT, "bench_run")


def test_peers_option() -> None:
    mod = _load_script()
    assert mod.select_peers("none") == {"mpe": "left out (--peers)", "vmas": "left out (--peers)"}
    with pytest.raises(SystemExit, match="unknown peer"):
        mod.select_peers("mpe,gym")


def test_an_mpe2_without_simple_spread_v3_is_reported(tmp_path: Path, monkeypatch) -> None:
    """mpe2 1.2 replaced simple_spread_v3 by v4: the peer is skipped with the reason."""
    mod = _load_script()
    (tmp_path / "mpe2").mkdir()
    (tmp_path / "mpe2" / "__init__.py").write_text("")
    (tmp_path / "mpe2" / "simple_spread_v4.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path))
    for name in [m for m in sys.modules if m == "mpe2" or m.startswith("mpe2.")]:
        monkeypatch.delitem(sys.modules, name)
    why = mod.select_peers("mpe")["mpe"]
    assert why is not None and "simple_spread_v3" in why and "[bench]" in why


def test_avx2_target_runs_itself_again_for_that_cpu(tmp_path: Path) -> None:
    """--target avx2: the kernels (and torch's) are built for Haswell on any host."""
    _needs("stable_baselines3", "matplotlib")
    res = _run(tmp_path, "--peers", "none", "--target", "avx2")
    target = res["machine"]["target"]
    assert target["name"] == "avx2" and target["numba_cpu"] == "haswell"
    assert target["vector_bits"] == 256
    assert res["peak"]["flops_per_s"] > 0


def test_cold_start_reads_the_fresh_process(monkeypatch) -> None:
    """The cold-start row's plumbing: times and notice lines from the subprocess."""
    mod = _load_script()
    script = (
        "import os, sys; print('x'); print(0.25, 0.5, float(os.environ['QF_T']));"
        " print('quadformation: c', file=sys.stderr)"
    )
    monkeypatch.setattr(mod, "_COLD_START", script)
    monkeypatch.setenv("QF_T", "12.5")
    one = {"probe_s": 0.25, "import_s": 0.5, "first_step_s": 12.5, "notice": ["quadformation: c"]}
    assert mod.bench_cold_start({}) == {**one, "runs": [one]}
    # Several runs: the fastest is the row's, and every run is kept.
    times = iter(["14.0", "11.5", "13.0"])
    real_run = mod.subprocess.run

    def run(*args, env, **kwargs):
        return real_run(*args, env={**env, "QF_T": next(times)}, **kwargs)

    monkeypatch.setattr(mod.subprocess, "run", run)
    out = mod.bench_cold_start({"cold_starts": 3})
    assert [r["first_step_s"] for r in out["runs"]] == [14.0, 11.5, 13.0]
    assert out["first_step_s"] == 11.5 and out["probe_s"] == 0.25
