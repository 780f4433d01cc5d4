"""The in-game attention question ("are you still there?"): it opens at its game times, an
answer within the window is logged with its latency, no answer is logged as missed, and a
replay of the logged inputs gives the same events; the cached view equals the full one."""

from __future__ import annotations

from app.game.engine import Game, replay
from app.game.inputs import Present
from app.game.scenario import generate_scenario
from app.game.settings import GameSettings

SETTINGS = GameSettings(presence_checks=[2.0, 5.0], presence_window=1.0)


def game(settings: GameSettings = SETTINGS) -> Game:
    return Game(generate_scenario(4, settings), settings, {"R1": 0.5, "R2": 0.5}, 4)


def presence_events(g: Game) -> list[tuple]:
    return [(e.tick, e.kind, e.data) for e in g.game_log if e.kind.startswith("presence")]


def test_a_question_opens_is_missed_and_the_next_one_answered():
    g = game()
    for _ in range(19):
        g.step()
    assert g.human_view()["presence"] is None
    g.step()  # tick 20: 2.0 s
    assert g.human_view()["presence"] == {"index": 1, "since": 2.0, "until": 3.0}
    for _ in range(10):
        g.step()  # to tick 30: the window is over
    assert g.human_view()["presence"] is None
    while g.tick < 53:
        g.step()
    assert g.human_view()["presence"] == {"index": 2, "since": 5.0, "until": 6.0}
    result = g.step([Present()])  # tick 54
    assert result.inputs[0].reason is None
    assert g.human_view()["presence"] is None
    assert presence_events(g) == [
        (20, "presence_prompt", {"index": 1, "since": 2.0, "until": 3.0}),
        (30, "presence_missed", {"index": 1}),
        (50, "presence_prompt", {"index": 2, "since": 5.0, "until": 6.0}),
        (54, "presence_answer", {"index": 2, "latency": 0.4}),
    ]
    # an answer with no question open is refused, with the reason shown to the participant
    again = g.step([Present()])
    assert again.inputs[0].reason == "There is no question to answer."
    # the logged inputs replay to the same events, the view built from scratch the same
    replayed, _ = replay(4, SETTINGS, {"R1": 0.5, "R2": 0.5}, g.inputs_by_tick(), until_tick=g.tick)
    assert presence_events(replayed) == presence_events(g)
    assert g.human_view() == g.views.fresh_human_view()


def test_without_questions_the_game_is_the_papers():
    plain, asked = game(GameSettings()), game(GameSettings(presence_checks=[]))
    for _ in range(300):
        plain.step()
        asked.step()
    assert plain.human_view() == asked.human_view()
    assert not presence_events(plain) and plain.human_view()["presence"] is None


def test_a_question_due_while_one_is_open_closes_it_as_missed():
    g = game(GameSettings(presence_checks=[1.0, 1.5], presence_window=2.0))
    while g.tick < 16:
        g.step()
    assert [k for _, k, _ in presence_events(g)] == [
        "presence_prompt",
        "presence_missed",
        "presence_prompt",
    ]
    assert g.human_view()["presence"]["index"] == 2
