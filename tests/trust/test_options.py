"""The filter's value sets are typed once (app.trust.options): the settings, the filter, the model
and both command lines offer exactly those values, and no module keeps a copy of its own."""

import argparse

import pydantic
import pytest

from app.trust import cli as trust_cli
from app.trust import filter as trust_filter
from app.trust import model as trust_model
from app.trust import priors
from app.trust.options import DRIFT_MODELS, EFFECTS, PRIORS
from app.trust.settings import FilterSettings
from app.validity import cli as validity_cli

#: each settings field with its value set
SETS = {"effects": EFFECTS, "prior": PRIORS, "drift_model": DRIFT_MODELS}


def choices(parser: argparse.ArgumentParser, flag: str) -> tuple[str, ...]:
    (action,) = [a for a in parser._actions if flag in a.option_strings]
    return tuple(action.choices or ())


def test_the_value_sets():
    assert EFFECTS == ("shared", "type_specific")
    assert PRIORS == ("uniform", "reported")
    assert DRIFT_MODELS == ("uniform", "mixture")


@pytest.mark.parametrize("name", sorted(SETS))
def test_the_settings_accept_exactly_the_value_set(name):
    values = SETS[name]
    assert tuple(FilterSettings.model_json_schema()["properties"][name]["enum"]) == values
    for value in values:
        assert getattr(FilterSettings(**{name: value}), name) == value
    with pytest.raises(pydantic.ValidationError):
        FilterSettings(**{name: "neither"})


def test_the_models_and_the_filters_checks_use_the_same_sets():
    assert trust_model.EFFECTS is EFFECTS
    assert priors.PRIORS is PRIORS
    assert trust_filter.DRIFT_MODELS is DRIFT_MODELS
    with pytest.raises(ValueError, match="trust effects"):
        trust_model.ModelSpec("neither")


@pytest.mark.parametrize(
    ("parser", "flag", "values"),
    [
        (trust_cli.build_parser("fit"), "--effects", EFFECTS),
        (trust_cli.build_parser("infer"), "--prior", PRIORS),
        (trust_cli.build_parser("infer"), "--drift-model", DRIFT_MODELS),
        (validity_cli.build_parser(), "--effects", EFFECTS),
        (validity_cli.build_parser(), "--prior", PRIORS),
        (validity_cli.build_parser(), "--drift-model", DRIFT_MODELS),
    ],
    ids=lambda v: v if isinstance(v, str) and v.startswith("--") else None,
)
def test_the_command_lines_offer_the_value_sets(parser, flag, values):
    assert choices(parser, flag) == values
