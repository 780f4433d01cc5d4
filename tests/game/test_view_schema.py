"""The human view of whole trials matches its schema (app/game/view_schema.py) every tick:
every key the schema names, none more, each of its type (strict)."""

from __future__ import annotations

import random

import pytest

from app.game.engine import Game
from app.game.scenario import generate_scenario
from app.game.scripted_human import ScriptedHuman
from app.game.settings import DEFAULT_SETTINGS
from app.game.view_schema import HumanView
from tests.game.test_view_cache import _noise  # inputs a participant might send at random


@pytest.mark.parametrize("seed", [0, 3, 8, 21])
def test_every_view_of_a_trial_matches_the_schema(seed):
    settings = DEFAULT_SETTINGS.model_copy(update={"presence_checks": (20.0, 90.0)})
    game = Game(generate_scenario(seed, settings), settings, {"R1": 0.5, "R2": 0.5}, seed)
    game.set_repair("R1", {"seek_confirmation", "convey_uncertainty", "show_critical_states"})
    human = ScriptedHuman(seed)
    rng = random.Random(seed)
    seen: set[str] = set()
    while True:
        view = game.human_view()
        HumanView.model_validate(view)
        seen.update(k for k in ("gas", "last_rejected", "outcome", "presence") if view[k])
        if game.outcome is not None:
            break
        inputs = human.decide(view)
        if rng.random() < 0.05:
            inputs.append(_noise(rng))
        game.step(inputs)
    # the optional parts were there at some tick, so their schemas were checked too
    assert {"last_rejected", "outcome", "presence"} <= seen


def test_the_schema_refuses_a_key_more_or_less():
    game = Game(generate_scenario(1, DEFAULT_SETTINGS), DEFAULT_SETTINGS, {"R1": 0.5, "R2": 0.5}, 1)
    view = dict(game.human_view())
    HumanView.model_validate(view)
    with pytest.raises(ValueError, match="extra"):
        HumanView.model_validate({**view, "surprise": 1})
    del view["positions"]
    with pytest.raises(ValueError, match="positions"):
        HumanView.model_validate(view)
