"""Disturbance types are one registry: a new type is one registered builder."""

from __future__ import annotations

import numpy as np
import pytest

from quadformation.sim import disturbances as D


def test_every_component_lowers_to_a_known_form() -> None:
    for cls in (D.Constant, D.Sinusoid, D.Step, D.Gust):
        assert cls.FORM in D.FORMS


def test_a_registered_type_is_read_from_scenario_specs(monkeypatch: pytest.MonkeyPatch) -> None:
    """A type added by one ``register`` call (here a two-axis sway made of two
    sinusoids) is accepted by the spec reader, and lowers through the forms."""
    monkeypatch.setattr(D, "TYPES", dict(D.TYPES))

    @D.register("sway", required=("amplitude",), optional=("frequency",))
    def _sway(spec, channel, where):
        a = float(spec["amplitude"])
        f = float(spec.get("frequency", 1.0))
        return (
            D.Sinusoid((a, 0.0, 0.0), (f, f, f)),
            D.Sinusoid((0.0, a, 0.0), (f, f, f), phase=(0.0, 0.5 * np.pi, 0.0)),
        )

    ch = D.channel_from_specs(
        [{"type": "sway", "amplitude": 0.2}, {"type": "wind", "value": [0.1, 0.0, 0.0]}],
        channel="position",
        where="disturbance.position",
    )
    arrays = ch.compile(2, [np.random.default_rng(0), np.random.default_rng(1)])
    assert arrays.sinusoids.shape == (2, 2, 2, 3, 3)
    np.testing.assert_array_equal(arrays.constant[0, 0], [0.1, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"\[0\]: type 'sway' needs key 'amplitude'"):
        D.channel_from_specs([{"type": "sway"}], channel="position", where="d")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['sigma'\] for type 'sway'"):
        D.channel_from_specs(
            [{"type": "sway", "amplitude": 1, "sigma": 2}], channel="position", where="d"
        )


def test_a_name_cannot_be_registered_twice(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(D, "TYPES", dict(D.TYPES))
    with pytest.raises(ValueError, match="'gust' is already registered"):
        D.register("gust")(lambda spec, channel, where: ())
