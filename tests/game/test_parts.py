"""The engine's parts built alone on a small hand-made state, without a `Game` around them."""

from __future__ import annotations

import pytest

from app.game.settings import GameSettings
from app.game.state import GameState
from app.game.types import CARRIED, INJURED, MOVING, TREATED, UNINJURED
from app.game.view_cache import ViewCache
from app.game.views import SCHEMA, Views
from app.trust.events import HUMAN
from tests.game.conftest import make_scenario

AUTONOMY = {"R1": 0.5, "R2": 0.5}


def small_state(**kw) -> GameState:
    """Two buildings: 1 burning with an injured victim, 2 (the gas) with two victims."""
    scenario = make_scenario(
        [(20.0, 20.0, True), (80.0, 20.0, False)],
        victims=[(1, True), (2, False), (2, True)],
        gas_building=2,
        explosion_time=200.0,
        shelter=(50.0, 50.0),
    )
    return GameState(scenario, GameSettings(**kw), AUTONOMY, seed=7)


# -- views -------------------------------------------------------------------------------------
def test_views_of_a_fresh_state_show_only_what_the_human_knows():
    state = small_state()
    view = Views(state).fresh_human_view()
    assert view["schema"] == SCHEMA
    assert (view["tick"], view["time"], view["time_left"]) == (0, 0.0, 300.0)
    assert view["buildings"] == [
        {"id": 1, "x": 20.0, "y": 20.0, "fire": True, "searched": False, "victims": None},
        {"id": 2, "x": 80.0, "y": 20.0, "fire": False, "searched": False, "victims": None},
    ]
    assert view["positions"] == {name: {"x": 50.0, "y": 50.0} for name in (HUMAN, "R1", "R2")}
    assert view["human"] == {
        "x": 50.0,
        "y": 50.0,
        "location": "shelter",
        "action": "idle",
        "target": None,
        "progress": None,
        "remaining": None,
    }
    assert view["gas"] is None  # the gas building is hidden until learned
    assert (view["messages"], view["outcome"], view["presence"]) == ([], None, None)
    assert [m["target"] for m in view["actions"]["move"]] == ["shelter", 1, 2]


def test_views_follow_the_state_they_read():
    state = small_state()
    views = Views(state)
    state.searched[2] = True
    state.victim_state.update({2: UNINJURED, 3: CARRIED})
    assert views.buildings()[1]["victims"] == [
        {"id": 2, "state": UNINJURED},
        {"id": 3, "state": TREATED},  # a carried victim shows as treated
    ]
    assert views.buildings()[0]["victims"] is None

    state.tick = 40
    state.learn_gas(40, "search", 0.2)
    assert views.gas() == {
        "building": 2,
        "density": 0.2,
        "as_of": 4.0,
        "source": "search",
        "shut": False,
    }
    state.agents["R1"].repair = frozenset({"show_critical_states"})
    assert views.gas() == {  # shown: the live density, as of now
        "building": 2,
        "density": round(4.0 / 200.0, 4),
        "as_of": 4.0,
        "shut": False,
        "source": "shown",
    }


def test_views_activity_of_a_moving_agent_is_its_progress_and_time_left():
    state = small_state()
    r1 = state.agents["R1"]
    r1.activity, r1.dest, r1.t0, r1.due = MOVING, 1, 10, 30
    state.tick = 15
    assert Views(state).activity(r1) == {
        "action": MOVING,
        "target": 1,
        "progress": 0.25,
        "remaining": 1.5,
    }


def test_views_full_state_adds_what_only_the_robots_know():
    state = small_state()
    views = Views(state)
    full = views.full_state(views.fresh_human_view())
    assert full["gas_truth"] == {
        "building": 2,
        "density": 0.0,
        "open": True,
        "alarm": False,
        "assigned": None,
        "explosion_time": 200.0,
    }
    assert full["human_gas"] is None
    assert [v["injured"] for v in full["victims"]] == [True, False, True]
    assert full["agents"]["R2"]["autonomy"] == 0.5


# -- the view cache ----------------------------------------------------------------------------
class CountingViews:
    """The real `Views`, counting how often each slow part is rebuilt."""

    def __init__(self, views: Views) -> None:
        self.views = views
        self.calls = {"fresh_human_view": 0, "buildings": 0, "gas": 0}

    def fresh_human_view(self) -> dict:
        self.calls["fresh_human_view"] += 1
        return self.views.fresh_human_view()

    def buildings(self) -> list[dict]:
        self.calls["buildings"] += 1
        return self.views.buildings()

    def gas(self) -> dict | None:
        self.calls["gas"] += 1
        return self.views.gas()

    def activity(self, a) -> dict:
        return self.views.activity(a)


def test_view_cache_rebuilds_a_key_only_when_what_it_reads_changed():
    state = small_state()
    views = Views(state)
    parts = CountingViews(views)
    cache = ViewCache(state, parts)
    version, view, patch = cache.human_view_patch(None)
    assert view == views.fresh_human_view() and patch == view
    assert parts.calls == {"fresh_human_view": 1, "buildings": 0, "gas": 0}

    state.tick = 1  # time passes, nothing else
    version2, view2, patch2 = cache.human_view_patch(version)
    assert version2 == version + 1
    assert set(patch2) == {"tick", "time", "time_left"}
    assert parts.calls["buildings"] == 0

    state.searched[1] = True  # a discrete change: the world's version says so
    state.victim_state[1] = INJURED
    state.world_version += 1
    version3, view3, patch3 = cache.human_view_patch(version2)
    assert set(patch3) == {"buildings"}  # the actions were recomputed, to the same value
    assert view3["buildings"][0]["victims"] == [{"id": 1, "state": INJURED}]
    assert parts.calls["buildings"] == 1
    assert view3 == views.fresh_human_view()
    assert cache.human_view_patch(version3)[2] == {}  # nothing changed since
    # a stale reader gets every key changed after its version
    assert set(cache.human_view_patch(version)[2]) == {"tick", "time", "time_left", "buildings"}


@pytest.mark.parametrize("since", [None, 0])
def test_view_cache_patch_brings_an_old_view_up_to_date(since):
    state = small_state()
    cache = ViewCache(state, Views(state))
    _, old, _ = cache.human_view_patch(None)
    old = dict(old)
    state.tick = 25
    state.agents[HUMAN].x = 60.0
    state.n_delivered = 1
    _, view, patch = cache.human_view_patch(since)
    old.update(patch)
    assert old == view == Views(state).fresh_human_view()
