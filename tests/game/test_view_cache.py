"""The incremental human view equals a from-scratch build after every tick of whole trials."""

from __future__ import annotations

import copy
import json
import random

import pytest

from app.game.engine import Game
from app.game.inputs import Inquire, Instruct, Move, Search, ShutGas, Treat
from app.game.scenario import generate_scenario
from app.game.scripted_human import ScriptedHuman
from app.game.settings import DEFAULT_SETTINGS
from app.live.rooms.messages import diff_view


def _noise(rng: random.Random):
    """Inputs a participant might send at random (many of them rejected)."""
    kind = rng.choice(["move", "search", "treat", "shut", "inquire", "instruct"])
    if kind == "move":
        return Move(rng.choice([*range(1, 7), "shelter"]))
    if kind == "inquire":
        return Inquire(rng.choice(["R1", "R2"]))
    if kind == "instruct":
        return Instruct(rng.choice(["R1", "R2"]), rng.randint(1, 6))
    return {"search": Search, "treat": Treat, "shut": ShutGas}[kind]()


@pytest.mark.parametrize(
    ("seed", "autonomy", "controls"),
    [
        (0, {"R1": 0.9, "R2": 0.1}, {}),
        (3, {"R1": 0.6, "R2": 0.3}, {300: ("autonomy", "R1", 0.1)}),
        (
            8,
            {"R1": 0.1, "R2": 0.1},
            {
                200: ("repair", "R1", {"show_critical_states", "explanation"}),
                700: ("repair", "R1", set()),
                900: ("repair", "R2", {"show_critical_states"}),
            },
        ),
        (
            21,
            {"R1": 0.5, "R2": 0.9},
            {
                1: ("repair", "R2", {"seek_confirmation", "convey_uncertainty", "apology"}),
                400: ("autonomy", "R2", 0.0),
                650: ("repair", "R1", {"denial", "show_critical_states"}),
            },
        ),
    ],
)
def test_cached_view_and_patch_equal_a_fresh_build_every_tick(seed, autonomy, controls):
    game = Game(generate_scenario(seed, DEFAULT_SETTINGS), DEFAULT_SETTINGS, autonomy, seed)
    human = ScriptedHuman(seed)
    rng = random.Random(seed)
    version, client, _ = game.human_view_patch(None)
    client = copy.deepcopy(client)  # what a websocket client holds
    handed_out = []  # earlier views must never change under their holders
    seen = set()
    while game.outcome is None:
        control = controls.get(game.tick)
        if control is not None:
            kind, robot, value = control
            (game.set_autonomy if kind == "autonomy" else game.set_repair)(robot, value)
        view = game.human_view()
        inputs = human.decide(view)
        if rng.random() < 0.03:
            inputs.append(_noise(rng))
        game.step(inputs)
        fresh = game.views.fresh_human_view()
        version, cached, patch = game.human_view_patch(version)
        assert cached == fresh
        assert patch == diff_view(client, fresh)  # exactly the changed keys
        client.update(json.loads(json.dumps(patch)))
        assert client == json.loads(json.dumps(fresh))
        assert game.human_view() == fresh
        seen.update(patch)
        if game.tick % 97 == 0:
            handed_out.append((cached, copy.deepcopy(cached)))
    for view, snapshot in handed_out:
        assert view == snapshot
    # the trial exercised the slow keys, not just the moving ones
    slow = {"buildings", "delivered", "messages", "last_rejected", "outcome", "human", "positions"}
    assert slow <= seen
    if any("show_critical_states" in c[2] for c in controls.values() if c[0] == "repair"):
        assert "gas" in seen  # shown live, then (strategy withdrawn) what the human learnt


def test_a_patch_since_an_older_version_covers_every_change_since():
    seed = 5
    game = Game(
        generate_scenario(seed, DEFAULT_SETTINGS), DEFAULT_SETTINGS, {"R1": 0.5, "R2": 0.5}, seed
    )
    human = ScriptedHuman(seed)
    version, base, _ = game.human_view_patch(None)
    base = copy.deepcopy(base)
    while game.outcome is None:
        game.step(human.decide(game.human_view()))  # other callers refresh the view too
        if game.tick % 37 == 0:
            version, _, patch = game.human_view_patch(version)
            base.update(patch)
            assert base == game.views.fresh_human_view()
