"""The room acknowledges each input with the engine's own answer to it, in input order, even
when the same input comes twice in one tick and only the first can apply."""

from __future__ import annotations

from app.data.models import TrialInput, TrialStatus
from app.game.engine import Game
from app.game.inputs import Move, Search
from app.game.settings import GameSettings
from app.live.metrics import LiveMetrics
from app.live.rooms.input_gate import Pending
from app.live.rooms.room import TrialRoom
from app.live.settings import LiveSettings
from app.live.storage.writer import WriteSet
from tests.game.conftest import make_scenario


def test_two_identical_inputs_in_one_tick_get_their_own_answers():
    # two fires keep both robots busy, so B1 is left to the human
    scenario = make_scenario([(10, 30, False), (90, 90, True), (90, 10, True)], victims=[(1, True)])
    game = Game(scenario, GameSettings(), {"R1": 0.5, "R2": 0.5}, seed=1)
    game.step([Move(1)])
    while game.human.location != 1:
        game.step()
    room = TrialRoom(
        trial_id=1,
        token="t",
        kind="demo",
        game=game,
        status=TrialStatus.RUNNING,
        live=LiveSettings(),
        metrics=LiveMetrics(),
        submit=lambda ws: None,
        on_status=lambda room, old, new: None,
        loop_time=lambda: 0.0,
    )
    room.started = True
    room.pending = [Pending(1, Search(), None), Pending(2, Search(), None)]  # type: ignore[arg-type]
    batch = WriteSet()
    room.step(batch, 0.0)
    for done in batch.on_commit:
        done()
    # the first search starts; the second finds the human busy with it
    assert (room.acks[1].accepted, room.acks[1].reason) == (True, None)
    assert (room.acks[2].accepted, room.acks[2].reason) == (False, "You are busy (search).")
    rows = batch.inserts[TrialInput.__table__]
    assert [(r["seq"], r["position"], r["accepted"], r["reason"]) for r in rows] == [
        (1, 0, True, None),
        (2, 1, False, "You are busy (search)."),
    ]
