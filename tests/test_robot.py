"""The robot spec: validation, the model card entry, and the check against a model's card."""

from __future__ import annotations

import json

import pytest

from swarm.config import ConfigError
from swarm.policy.modelio import load_card
from swarm.policy.registry import model_path
from swarm.robot import RobotSpec, SpecError, check_model_spec, spec_differences


def test_defaults_are_a_sphero_at_20_hz() -> None:
    spec = RobotSpec()
    assert spec.radius == 0.0365 and spec.speed == 0.12 and spec.headings == 8
    assert spec.dt == pytest.approx(0.05) and spec.velocity_tau == 0.15


@pytest.mark.parametrize(
    ("field", "value", "option"),
    [
        ("speed", 0.0, "--robot-speed"),
        ("control_hz", float("nan"), "--robot-control-hz"),
        ("radius", -1.0, "--robot-radius"),
        ("safety_distance", 0.0, "--robot-safety-distance"),
        ("headings", 6, "--robot-headings"),
    ],
)
def test_bad_values_name_the_option(field: str, value: float, option: str) -> None:
    with pytest.raises(ConfigError, match=option):
        RobotSpec(**{field: value})  # type: ignore[arg-type]


def test_card_round_trip_and_old_cards() -> None:
    spec = RobotSpec(speed=0.15, control_hz=10.0)
    assert RobotSpec.from_card(json.loads(json.dumps(spec.card()))) == spec
    assert RobotSpec.from_card(None) == RobotSpec()  # a card written before the spec existed
    with pytest.raises(SpecError, match="unknown"):
        RobotSpec.from_card({"warp": 9})
    with pytest.raises(SpecError, match="number"):
        RobotSpec.from_card({"speed": "fast"})


def test_a_spec_other_than_the_models_is_refused_naming_both_values() -> None:
    card = {"robot": RobotSpec().card()}
    check_model_spec(RobotSpec(), card, "m.json")
    with pytest.raises(SpecError) as exc:
        check_model_spec(RobotSpec(control_hz=10.0), card, "m.json")
    text = str(exc.value)
    assert "\n" not in text and "--robot-control-hz 10" in text and "model's 20" in text
    assert "m.json" in text
    diffs = spec_differences(RobotSpec(control_hz=10.0, speed=0.2), RobotSpec())
    assert len(diffs) == 2


def test_the_shipped_models_record_the_default_spec() -> None:
    for name in ("reach", "keep"):
        card = load_card(model_path("", name))
        assert RobotSpec.from_card(card["robot"]) == RobotSpec()
        assert card["shield"]["tau"] == RobotSpec().velocity_tau
