"""The engine's parts built alone on a small hand-made state, without a `Game` around them."""

from __future__ import annotations

import math

import pytest

from app.constants import SeedStream
from app.game.dialogue import Dialogue
from app.game.inputs import Inquire, Instruct
from app.game.planner import Planner
from app.game.scenario import child_rng
from app.game.settings import GameSettings
from app.game.state import GameState
from app.game.subtasks import Subtasks
from app.game.texts import REPORT_CONFIDENCE
from app.game.types import (
    CARRIED,
    EXTINGUISH,
    INJURED,
    INSTRUCTED,
    MOVING,
    SEARCH,
    SEEK,
    SHUT,
    TREATED,
    UNINJURED,
)
from app.game.view_cache import ViewCache
from app.game.views import SCHEMA, Views
from app.trust.events import (
    COMPLY,
    HUMAN,
    INQUIRE,
    REFUSE,
    REPAIR,
    REPORT,
    RelationalEvent,
)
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
    version2, _, patch2 = cache.human_view_patch(version)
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


# -- the dialogue ------------------------------------------------------------------------------
class RecordingRobots:
    """An `Obeys` port that records the obeyed instructions (the planner's part)."""

    def __init__(self) -> None:
        self.obeyed: list[tuple[str, int, int]] = []

    def obey(self, a, k: int, b: int) -> None:
        self.obeyed.append((a.name, k, b))


def dialogue_on(state: GameState):
    robots = RecordingRobots()
    return Dialogue(state, robots), robots


def test_dialogue_inquiry_is_sent_now_and_answered_after_the_reply_delay():
    state = small_state()
    dialogue, robots = dialogue_on(state)
    assert dialogue.command(Inquire("R2"), 30) is None
    assert state.step_relational == [RelationalEvent(3.0, HUMAN, "R2", INQUIRE)]
    assert [m.text for m in state.step_messages] == [state.wording.say("inquire")]
    assert list(state.replies) == [(40, "R2", ("report",))]  # reply_delay 1 s = 10 ticks
    assert robots.obeyed == []


def test_dialogue_refuses_bad_commands_and_changes_nothing():
    state = small_state()
    dialogue, robots = dialogue_on(state)
    assert robots.obeyed == []
    assert dialogue.command(Instruct("R1", 3), 5) == "There is no building 3."
    assert dialogue.command(Inquire("R9"), 5) == "There is no robot R9."
    assert state.step_relational == [] and state.step_events == [] and not state.replies


def test_dialogue_an_idle_robot_complies_by_obeying():
    state = small_state()
    dialogue, robots = dialogue_on(state)
    dialogue.command(Instruct("R1", 2), 12)
    assert robots.obeyed == [("R1", 12, 2)]
    (event,) = state.step_events
    assert (event.kind, event.actor, event.data["decision"]) == ("instruction", "R1", "comply")
    assert list(state.replies) == [(22, "R1", (COMPLY, state.wording.say("comply"), None, {}))]


@pytest.mark.parametrize(("level", "decision"), [(1.0, "refuse"), (0.0, "obey")])
def test_dialogue_a_busy_robot_obeys_with_probability_alpha(level, decision):
    state = small_state()
    r1 = state.agents["R1"]
    r1.autonomy, r1.task, r1.task_building = level, SEARCH, 1
    dialogue, robots = dialogue_on(state)
    dialogue.command(Instruct("R1", 2), 12)
    (event,) = state.step_events
    draw = float(child_rng(7, SeedStream.OBEY).random())  # the game seed's obey stream
    assert event.data == {
        "building": 2,
        "robot_target": 1,
        "alpha": 1.0 - level,
        "draw": draw,
        "decision": decision,
    }
    ((_, robot, reply),) = state.replies
    assert robot == "R1"
    if decision == "refuse":
        assert robots.obeyed == [] and r1.refusals == 1 and r1.refused_for == 1
        assert reply == (
            REFUSE,
            state.wording.say("refuse", place=state.wording.place(1)),
            None,
            {"building": 1},
        )
    else:
        assert robots.obeyed == [("R1", 12, 2)] and r1.refusals == 0
        assert reply[0] == COMPLY


def test_dialogue_report_tells_what_the_robot_does_when_delivered():
    state = small_state()
    r2 = state.agents["R2"]
    r2.task, r2.task_building = SEARCH, 1
    dialogue, _ = dialogue_on(state)
    dialogue.deliver(40, "R2", ("report",))
    (message,) = state.step_messages
    assert message.event == RelationalEvent(4.0, "R2", HUMAN, REPORT)
    assert message.text == state.wording.say("report_to_search", building=1)
    assert message.data == {"task": SEARCH, "building": 1}
    r2.repair = frozenset({"convey_uncertainty"})
    dialogue.deliver(41, "R2", ("report",))
    assert state.step_messages[1].strategy == "convey_uncertainty"
    assert state.step_messages[1].data["confidence"] == REPORT_CONFIDENCE[SEARCH]


def test_dialogue_seek_confirmation_refusal_tells_the_gas_and_a_resend_is_obeyed():
    state = small_state()
    r1 = state.agents["R1"]
    r1.autonomy, r1.task, r1.task_building = 1.0, SEARCH, 1
    r1.repair = frozenset({SEEK})
    dialogue, robots = dialogue_on(state)
    state.tick = 100
    dialogue.command(Instruct("R1", 2), 100)  # refused, with the gas building and density
    ((due, _, reply),) = state.replies
    assert reply[0] == REPAIR and reply[3] == {"gas_building": 2, "density": 0.05}
    assert r1.seek_pending == {2: 100 + state.resend_ticks}
    state.replies.clear()
    dialogue.deliver(due, "R1", reply)
    assert state.gas_known == {"building": 2, "density": 0.05, "as_of": 11.0, "source": "message"}
    assert [e.kind for e in state.step_events[-2:]] == ["gas_learned", "gas_revealed"]
    dialogue.command(Instruct("R1", 2), 120)  # the resend within the window: obeyed
    assert robots.obeyed == [("R1", 120, 2)]
    assert state.step_events[-1].data["decision"] == "obey_resend"


# -- movement and sub-tasks --------------------------------------------------------------------
def test_subtasks_walk_search_and_hand_a_robot_back_to_its_planner():
    state = small_state()
    ready: list[tuple[str, int]] = []
    moves = Subtasks(state, lambda a, k: ready.append((a.name, k)))
    human = state.human
    moves.start_move(human, 0, 2, 5.0)  # 30 m east, 30 m north: 42.43 m at 5 m/s
    assert human.activity == MOVING and human.due == math.ceil(math.hypot(30, 30) / 5 * 10)
    state.tick = 50
    assert state.position(HUMAN) == pytest.approx((50 + 25 / math.sqrt(2), 50 - 25 / math.sqrt(2)))
    moves.complete(human, human.due)
    assert (human.location, human.activity) == (2, "idle")
    moves.start_work(human, 90, SEARCH, 2)
    assert state.busy == {(SEARCH, 2): HUMAN} and human.due == 90 + 50  # search: 5 s
    moves.complete(human, 140)
    assert state.searched[2] and state.n_searched == 1 and state.busy == {}
    assert (state.victim_state[2], state.victim_state[3]) == (UNINJURED, INJURED)
    assert state.gas_known is not None and state.gas_known["source"] == "search"  # the gas
    assert ready == []  # the human has no planner

    r1 = state.agents["R1"]
    moves.start_move(r1, 140, 1, 7.0)
    due = r1.due
    assert due == 140 + math.ceil(math.hypot(30, 30) / 7 * 10)
    moves.complete(r1, due)
    assert ready == [("R1", due)] and r1.location == 1
    kinds = [e.kind for e in state.step_events]
    assert kinds == ["move", "arrive", "subtask_start", "subtask_finish", "victims_revealed",
                     "gas_learned", "move", "arrive"]  # fmt: skip


# -- the planner -------------------------------------------------------------------------------
class RecordingMoves:
    """A `Moves` port that records what the planner sets going, and moves nothing."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def start_move(self, a, k, dest, speed, carrying=False) -> None:
        self.calls.append(("move", a.name, k, dest, speed, carrying))

    def start_work(self, a, k, kind, b, victim=None) -> None:
        self.calls.append(("work", a.name, k, kind, b, victim))


def test_planner_priorities_and_never_the_other_robots_target():
    state = small_state()
    moves = RecordingMoves()
    planner = Planner(state, moves)
    state.world_changed = True
    planner.plan_robots(1)
    # building 1 burns: R1 goes to put it out; R2 may not take R1's target, and cannot search
    # a burning building, so it searches building 2
    speed = state.settings.robot_speed
    assert moves.calls == [("move", "R1", 1, 1, speed, False), ("move", "R2", 1, 2, speed, False)]
    plans = [(e.actor, e.data) for e in state.step_events if e.kind == "robot_plan"]
    assert plans == [("R1", {"task": EXTINGUISH, "target": 1}),
                     ("R2", {"task": SEARCH, "target": 2})]  # fmt: skip
    assert not state.world_changed and not state.replan


def test_planner_gives_the_gas_to_the_robot_that_can_shut_it_first():
    state = small_state()
    state.agents["R2"].x, state.agents["R2"].y = 75.0, 25.0  # R2 stands near the gas building
    moves = RecordingMoves()
    planner = Planner(state, moves)
    planner.raise_alarm(5, "density")
    planner.plan_robots(5)
    assert state.alarm and state.gas_robot == "R2"
    (assigned,) = [e for e in state.step_events if e.kind == "gas_assigned"]
    expected = math.hypot(5, 5) / state.settings.robot_speed + state.settings.shut_gas_duration
    assert assigned.actor == "R2" and assigned.data == {"need": round(expected, 4)}
    assert ("move", "R2", 5, 2, state.settings.robot_speed, False) in moves.calls
    assert state.agents["R2"].task == SHUT


def test_planner_with_real_moves_a_robot_that_obeys_drops_its_subtask():
    state = small_state()
    moves = Subtasks(state, lambda a, k: planner.robot_act(a, k))
    planner = Planner(state, moves)
    r2 = state.agents["R2"]
    r2.x, r2.y, r2.location = 80.0, 20.0, 2
    r2.task, r2.task_building = SEARCH, 2
    moves.start_work(r2, 10, SEARCH, 2)
    planner.obey(r2, 20, 1)
    assert state.busy == {} and (r2.held, r2.task, r2.activity) == (1, INSTRUCTED, MOVING)
    assert [e.kind for e in state.step_events] == ["subtask_start", "subtask_abort", "move"]
    moves.complete(r2, r2.due)  # at building 1 (burning): it puts the fire out first
    assert (r2.location, r2.activity, state.busy) == (1, EXTINGUISH, {(EXTINGUISH, 1): "R2"})


@pytest.mark.parametrize("repair", [frozenset(), frozenset({"apology"})])
def test_planner_owns_up_to_a_failure_only_under_apology(repair):
    state = small_state()
    r1 = state.agents["R1"]
    r1.repair = repair
    Planner(state, RecordingMoves()).mistake(r1, 30, None)
    if repair:
        (message,) = state.step_messages
        assert message.event == RelationalEvent(3.0, "R1", HUMAN, REPAIR)
        assert message.text == state.wording.say("apology_failure")
    else:
        assert state.step_messages == []
