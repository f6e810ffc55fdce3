"""docs/scenarios.md: the worked example loads, the generated schema and table are right."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

import quadformation as qf
from _scripts import load_script
from quadformation import scenario as scn
from quadformation.control.gains import PRESETS
from quadformation.scenario import formations, references
from quadformation.sim import disturbances

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "scenarios.md"


def _hooks():
    pytest.importorskip("mkdocs")
    return load_script(ROOT / "docs" / "hooks.py", "docs_hooks")


def _toml_blocks() -> list[str]:
    return re.findall(r"```toml\n(.*?)```", PAGE.read_text(encoding="utf-8"), re.S)


def test_worked_example_loads(tmp_path: Path) -> None:
    blocks = _toml_blocks()
    assert len(blocks) == 1, "the page should hold exactly one worked TOML example"
    path = tmp_path / "example.toml"
    path.write_text(blocks[0], encoding="utf-8")
    sc = qf.load_scenario(path)
    spec = sc.spec
    # Every section of the schema appears in the example.
    assert set(spec) == scn.SECTIONS - {"expert_solves"}
    assert sc.n_agents == 4
    assert sc.topology.directed
    assert sc.actuator.enforce
    assert len(sc.position_disturbance.components) == 3
    assert sc.comms.active and sc.comms.switching.schedule == ((0.0, 0), (10.0, 1))
    assert [(f.agent, f.kind, f.fraction) for f in sc.failures] == [(3, "motor_out", 0.3)]


def test_minimal_file_gets_the_documented_defaults(tmp_path: Path) -> None:
    """The schema prints the dataclass defaults; a minimal file must load with them."""
    path = tmp_path / "minimal.toml"
    path.write_text(
        "n_agents = 3\n[initial]\npositions = [[0, 0, 0], [1, 0, 0], [2, 0, 0]]\n",
        encoding="utf-8",
    )
    sc = qf.load_scenario(path)
    assert sc.name == "minimal" and sc.description == "" and sc.expert_solves
    for section, cls in (
        (sc.time, scn.TimeConfig),
        (sc.vehicle, scn.Vehicle),
        (sc.actuator, scn.Actuator),
        (sc.sensor_noise, scn.SensorNoise),
        (sc.termination, scn.Termination),
        (sc.comms, scn.Comms),
    ):
        for f in dataclasses.fields(cls):
            assert getattr(section, f.name) == f.default, (cls.__name__, f.name)
    assert sc.gains == PRESETS["default"]
    assert sc.failures == ()
    assert sc.topology.name == "chain"
    assert sc.formation_name == "polygon"
    assert sc.reference == references.Helix()
    assert sc.position_disturbance.components == ()
    assert sc.attitude_disturbance.components == ()
    assert sc.attitude_unit == disturbances.ATTITUDE_UNITS[0]


def test_schema_lists_every_kind() -> None:
    text = _hooks()._scenario_schema()
    for kind in (*formations.FORMATIONS, *references.REFERENCES, *disturbances.DISTURBANCE_TYPES):
        assert f'`"{kind}"`' in text, kind
    # The topology kinds are those the validator accepts.
    with pytest.raises(ValueError, match="is not one of") as err:
        qf.load_scenario("paper", topology={"kind": "nope"})
    kinds = re.findall(r"'(\w+)'", str(err.value).split("is not one of", 1)[1])
    assert kinds
    for kind in kinds:
        assert f'`"{kind}"`' in text, kind
    for section in ("time", "vehicle", "actuator", "initial", "sensor_noise", "termination"):
        assert f"### `[{section}]`" in text
    for key in dataclasses.fields(scn.Vehicle):
        assert f"| `{key.name}` |" in text


def _unescaped_pipes(line: str) -> int:
    return len(re.findall(r"(?<!\\)\|", line))


def test_scenarios_table_escapes_pipes(monkeypatch: pytest.MonkeyPatch) -> None:
    hooks = _hooks()
    table = hooks._scenarios().splitlines()
    assert all(_unescaped_pipes(line) == 6 for line in table), table
    assert any("\\|τ\\|" in line for line in table)  # saturation's description

    real = qf.load_scenario

    def fake(name, **kw):
        sc = real(name, **kw)
        return dataclasses.replace(sc, description="a | b || c")

    monkeypatch.setattr(qf, "list_scenarios", lambda: ["paper"])
    monkeypatch.setattr(qf, "load_scenario", fake)
    rows = hooks._scenarios().splitlines()
    assert _unescaped_pipes(rows[-1]) == 6
    assert "a \\| b \\|\\| c" in rows[-1]


def test_sphinx_roles_become_plain_code() -> None:
    hooks = _hooks()
    text = (
        "see :func:`load_scenario`, :class:`~quadformation.scenario.Scenario`, "
        ":meth:`Scenario.replace`, :data:`FORMATIONS` and :py:func:`the builder <make>`"
    )
    assert hooks.plain_roles(text) == (
        "see `load_scenario`, `Scenario`, `Scenario.replace`, `FORMATIONS` and `the builder`"
    )
