"""The replay viewer's data: a trial replayed from its seed and logged inputs, every tick checked
against the log; a tampered log is caught at the tick it was changed.

Trials come from a simulated study (synthetic participants through the live rooms, stored as
the server stores them, trust-preserved repair included) and from a demo trial played over a
real websocket, still running when it is replayed.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from typing import Any

import orjson
import pytest
from hypothesis import given
from hypothesis import strategies as st
from sqlalchemy import create_engine, text

from app.console.replay import diff, patch, state_digest
from app.data.db import upgrade
from app.game.inputs import parse_input
from app.live.rooms.messages import NOT_APPLIED
from app.live.trials.factory import build_game
from app.simulation.study import simulate_study
from app.study.protocol import load_protocol
from tests.console.conftest import add_account, login
from tests.console.conftest import sql as run
from tests.live.conftest import new_trial, recv_until, send_input

SHORT = """\
name: replayshort
practice: {min_trials: 1, max_trials: 1}
main: {trials_per_condition: 2}
game: {time_limit: 40, explosion_time_min: 25, explosion_time_max: 35, gas_replan_density: 0.9}
"""


@pytest.fixture
def db_url(migrated_database) -> str:
    """SQLite, then PostgreSQL (migrated: ``tests/conftest.py``)."""
    return migrated_database


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> Iterator[Callable[[str, str], str]]:
    """``simulated(backend, empty_url)``: the URL of a database holding one synthetic
    participant's whole study (a practice and four main games) and the console account, made
    once per backend for the module (on ``empty_url``, a migrated database of the test that needs
    it first), and never handed to a test itself: each test gets a copy (:func:`study_db`)."""
    made: dict[str, str] = {}

    def make(backend: str, empty_url: str) -> str:
        if backend not in made:
            if backend == "sqlite":
                template = tmp_path_factory.mktemp("replay-study") / "study.sqlite"
                shutil.copyfile(_sqlite_path(empty_url), template)
                url = f"sqlite:///{template}"
            else:
                name = _pg_name(empty_url)
                url = f"{empty_url.rsplit('/', 1)[0]}/{name}_study"
                _pg_admin(empty_url, f'CREATE DATABASE "{name}_study" TEMPLATE "{name}"')
            protocol = tmp_path_factory.mktemp("replay-protocol") / "short.yaml"
            protocol.write_text(SHORT)
            upgrade(url)
            simulate_study(load_protocol(protocol), url, 1, seed=4)
            add_account(url)
            if backend == "sqlite":  # everything in the main file: nothing left in a WAL
                with sqlite3.connect(_sqlite_path(url)) as conn:
                    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
                conn.close()
            made[backend] = url
        return made[backend]

    yield make


@pytest.fixture
def study_db(db_url, simulated) -> str:
    """``db_url`` (nobody connected to it yet) made a copy of the module's simulated study: the
    simulation runs once per backend, and a test that tampers with its copy changes no other's."""
    if db_url.startswith("sqlite"):
        shutil.copyfile(_sqlite_path(simulated("sqlite", db_url)), _sqlite_path(db_url))
    else:
        template = _pg_name(simulated("postgresql", db_url))
        _pg_admin(db_url, f'DROP DATABASE "{_pg_name(db_url)}"')
        _pg_admin(db_url, f'CREATE DATABASE "{_pg_name(db_url)}" TEMPLATE "{template}"')
    return db_url


def _sqlite_path(url: str) -> str:
    return url.removeprefix("sqlite:///")


def _pg_name(url: str) -> str:
    return url.rsplit("/", 1)[1]


def _pg_admin(url: str, statement: str) -> None:
    """``statement`` on the server of ``url``, from its maintenance database."""
    engine = create_engine(url.rsplit("/", 1)[0] + "/postgres", isolation_level="AUTOCOMMIT")
    try:
        with engine.connect() as conn:
            conn.execute(text(statement))
    finally:
        engine.dispose()


def tokens(db_url: str) -> list[str]:
    return [t for (t,) in run(db_url, "select token from trials order by id")]


def fetch(client, token: str, query: str = "") -> dict[str, Any]:
    response = client.get(f"/console/api/trials/{token}/replay{query}")
    assert response.status_code == 200, response.text
    assert response.headers["cache-control"] == "no-store"
    return response.json()


def states(data: dict[str, Any]) -> list[dict[str, Any]]:
    """Every tick's full state rebuilt from the initial state and the patches."""
    out = [data["initial"]]
    for ops in data["patches"]:
        out.append(patch(out[-1], ops))
    return out


def logged_replay(db_url: str, token: str) -> list[dict[str, Any]]:
    """The trial stepped again here, from its row and its logged inputs (not through the
    console's code): each tick's full state as JSON gives it back."""
    ((trial_id, seed, settings, autonomy, repair, tick),) = run(
        db_url,
        "select id, seed, settings, autonomy, repair, tick from trials where token = :t",
        t=token,
    )
    load = lambda v: json.loads(v) if isinstance(v, str) else v  # noqa: E731
    game = build_game({"seed": seed, "settings": load(settings), "autonomy": load(autonomy),
                       "repair": load(repair)})  # fmt: skip
    by_tick: dict[int, list] = defaultdict(list)
    for k, payload, reason in run(
        db_url,
        "select tick, payload, reason from trial_inputs where trial_id = :i order by tick, position",
        i=trial_id,
    ):
        if not (reason or "").startswith(NOT_APPLIED):
            by_tick[k].append(parse_input(load(payload)))
    out = [orjson.loads(orjson.dumps(game.full_state()))]
    while game.tick < tick and game.outcome is None:
        game.step(by_tick.get(game.tick + 1, []))
        out.append(orjson.loads(orjson.dumps(game.full_state())))
    return out


def test_every_tick_of_every_stored_trial_replays_as_logged(study_db, make_client):
    client = make_client(live={"compute": "thread"})
    assert login(client).status_code == 303
    all_tokens = tokens(study_db)
    assert len(all_tokens) == 5
    repaired = 0
    for token in all_tokens:
        data = fetch(client, token)
        check = data["check"]
        assert check["ok"], check["message"]
        assert check["differs_at"] is None and check["differing_ticks"] == []
        # a main game's controller ran again: its controls and trust windows are the logged
        ((controller,),) = run(study_db, "select controller from trials where token = :t", t=token)
        if controller == "study":
            assert check["controller_checked"] and check["controller_note"] is None
        else:
            assert check["controller_note"] == "the trial has no controller"
        ((tick, status),) = run(study_db, "select tick, status from trials where token = :t",
                                t=token)  # fmt: skip
        assert status == "ended"
        assert data["last_tick"] == tick == check["ticks"] == len(data["patches"])
        # the frames are the game's states, tick by tick, and the digests are theirs
        rebuilt = states(data)
        assert rebuilt == logged_replay(study_db, token)
        assert [state_digest(s) for s in rebuilt] == data["digests"]
        (outcome,) = run(study_db, "select o.tick, o.reason from outcomes o join trials t "
                         "on t.id = o.trial_id where t.token = :t", t=token)  # fmt: skip
        assert rebuilt[-1]["outcome"]["tick"] == outcome[0]
        assert rebuilt[-1]["outcome"]["reason"] == outcome[1]
        # messages with their ticks, as logged; the marks are the commands' ticks
        logged = run(study_db, "select e.tick, e.sender, e.type, e.text from relational_events e "
                     "join trials t on t.id = e.trial_id where t.token = :t "
                     "order by e.tick, e.position", t=token)  # fmt: skip
        shown = [(m["tick"], m["sender"], m["type"], m["text"]) for m in data["trial"]["messages"]]
        assert shown == logged
        assert data["marks"]["command"] == sorted(
            {
                k
                for k, sender, kind, _ in logged
                if sender == "H" and kind in ("inquire", "instruct")
            }
        )
        repaired += any(rebuilt[0]["agents"][r]["repair"] for r in ("R1", "R2"))
    assert repaired  # a trust-preserved game (repair strategies from tick 0) is among them


def test_the_replay_in_pieces_is_the_whole_replay(study_db, make_client):
    client = make_client(live={"compute": "thread"})
    assert login(client).status_code == 303
    token = tokens(study_db)[3]
    whole = fetch(client, token)
    assert whole["from"] == 0 and whole["to"] == whole["last_tick"] and whole["done"]
    first = fetch(client, token, "?from=0&to=100")
    assert (first["from"], first["to"], first["done"]) == (0, 100, False)
    assert first["last_tick"] == whole["last_tick"]  # where it will end, known at once
    assert first["initial"] == whole["initial"] and len(first["patches"]) == 100
    assert first["check"]["ok"] and first["check"]["ticks"] == 100
    pieces = [first]
    while not pieces[-1]["done"]:
        at = pieces[-1]["to"]
        pieces.append(fetch(client, token, f"?from={at}&to={at + 150}"))
        assert pieces[-1]["from"] == at and pieces[-1]["initial"] is None
    assert [p for piece in pieces for p in piece["patches"]] == whole["patches"]
    assert [d for piece in pieces for d in piece["digests"]] == whole["digests"]
    assert pieces[-1]["check"] == whole["check"]
    # a bad range is refused
    assert client.get(f"/console/api/trials/{token}/replay?from=-1").status_code == 422
    assert client.get(f"/console/api/trials/{token}/replay?to=x").status_code == 422


def _tampered(client, db_url: str, sql: str, **params: Any) -> dict[str, Any]:
    run(db_url, sql, **params)
    return fetch(client, params["token"])["check"]


def test_a_tampered_log_differs_at_the_tick_it_was_changed(study_db, make_client):
    client = make_client(live={"compute": "thread"})
    assert login(client).status_code == 303
    token = tokens(study_db)[1]
    trial = "(select id from trials where token = :token)"

    # a relational event's text
    ((event_id, k, original),) = run(study_db, "select id, tick, text from relational_events "
                                     f"where trial_id = {trial} order by tick, position limit 1",
                                     token=token)  # fmt: skip
    check = _tampered(client, study_db, "update relational_events set text = 'forged' "
                      "where id = :e", e=event_id, token=token)  # fmt: skip
    assert not check["ok"] and check["differs_at"] == k
    assert check["message"].startswith(f"replay differs at tick {k}: relational event 1: logged")
    assert '"text":"forged"' in check["message"]
    run(study_db, "update relational_events set text = :x where id = :e", e=event_id, x=original)
    assert fetch(client, token)["check"]["ok"]

    # a game event removed
    ((game_id, g),) = run(study_db, f"select id, tick from game_events where trial_id = {trial} "
                          "and tick > 5 order by tick, position limit 1", token=token)  # fmt: skip
    check = _tampered(client, study_db, "delete from game_events where id = :e", e=game_id,
                      token=token)  # fmt: skip
    assert check["differs_at"] == g
    assert check["message"].startswith(f"replay differs at tick {g}: game event")


def test_each_kind_of_tampering_is_caught(study_db, make_client):
    client = make_client(live={"compute": "thread"})
    assert login(client).status_code == 303
    token = tokens(study_db)[2]
    trial = "(select id from trials where token = :token)"

    # a participant's input moved to another tick: the replay differs there at the latest
    ((input_id, k),) = run(study_db, f"select id, tick from trial_inputs where trial_id = {trial}"
                           " and source = 'participant' order by tick limit 1",
                           token=token)  # fmt: skip
    check = _tampered(client, study_db, "update trial_inputs set tick = tick + 1 where id = :i",
                      i=input_id, token=token)  # fmt: skip
    assert check["differs_at"] == k, check
    run(study_db, "update trial_inputs set tick = tick - 1 where id = :i", i=input_id)
    assert fetch(client, token)["check"]["ok"]

    # the outcome's reason
    check = _tampered(client, study_db, f"update outcomes set reason = 'forged' where trial_id = "
                      f"{trial}", token=token)  # fmt: skip
    ((end,),) = run(study_db, "select tick from trials where token = :t", t=token)
    assert check["differs_at"] == end and "outcome: logged" in check["message"]
    assert "'forged'" in check["message"]


def test_the_controllers_decisions_are_checked_too(study_db, make_client):
    client = make_client(live={"compute": "thread"})
    assert login(client).status_code == 303
    trial = "(select id from trials where token = :token)"
    # a trust window's level (what the strategy acted on)
    token = tokens(study_db)[1]
    ((window_id, k),) = run(study_db, f"select id, tick from trust_windows where trial_id = "
                            f"{trial} and level is not null order by tick, id limit 1",
                            token=token)  # fmt: skip
    check = _tampered(client, study_db, "update trust_windows set level = level + 0.01 "
                      "where id = :w", w=window_id, token=token)  # fmt: skip
    assert check["differs_at"] == k
    assert check["message"].startswith(f"replay differs at tick {k}: trust window 1: logged")
    # a control the controller issued, removed from the log: the game differs at that tick
    controlled = [t for t in tokens(study_db)
                  if run(study_db, f"select count(*) from trial_inputs where trial_id = {trial} "
                         "and source = 'controller'", token=t)[0][0]]  # fmt: skip
    assert controlled  # a trust-preserved game changed a robot's autonomy or repair
    token = controlled[0]
    ((input_id, c),) = run(study_db, f"select id, tick from trial_inputs where trial_id = "
                           f"{trial} and source = 'controller' order by tick desc limit 1",
                           token=token)  # fmt: skip
    check = _tampered(client, study_db, "delete from trial_inputs where id = :i", i=input_id,
                      token=token)  # fmt: skip
    assert check["differs_at"] == c, check


def _committed(db_url: str, token: str, tick: int, within: float = 60.0) -> None:
    """Wait until the trial's row says ``tick`` or later is committed (fails after ``within``
    seconds): the ticks a socket has seen may not all be in the database yet."""
    deadline = time.monotonic() + within
    while run(db_url, "select tick from trials where token = :t", t=token)[0][0] < tick:
        assert time.monotonic() < deadline, f"tick {tick} not committed within {within} s"
        time.sleep(0.01)


def test_a_running_trial_replays_to_its_last_committed_tick(make_client, db_url):
    add_account(db_url)
    client = make_client(live={"compute": "thread"})
    token = new_trial(client)
    with client.websocket_connect(f"/ws/trial/{token}") as ws:
        recv_until(ws, lambda m: m["type"] == "state")
        send_input(ws, 1, {"kind": "move", "target": 1})
        recv_until(ws, lambda m: m["type"] == "ack" and m["seq"] == 1)
        send_input(ws, 2, {"kind": "inquire", "robot": "R2"})
        recv_until(ws, lambda m: m["type"] == "ack" and m["seq"] == 2)
        recv_until(ws, lambda m: m["type"] == "tick" and m["tick"] >= 30)
        assert login(client).status_code == 303
        _committed(db_url, token, 30)  # the writer commits a little behind the ticks sent
        data = fetch(client, token)
        ((tick, status),) = run(db_url, "select tick, status from trials where token = :t",
                                t=token)  # fmt: skip
    assert status == "running"
    assert data["check"]["ok"], data["check"]["message"]
    assert 30 <= data["last_tick"] <= tick and data["trial"]["status"] == "running"
    rebuilt = states(data)
    assert rebuilt[-1]["tick"] == data["last_tick"]
    assert rebuilt[-1]["human"]["target"] == 1 or rebuilt[-1]["human"]["location"] == 1
    assert [m["type"] for m in data["trial"]["messages"]][:1] == ["inquire"]


def test_the_replay_is_gzipped_for_a_browser_and_needs_a_login(study_db, make_client):
    client = make_client(live={"compute": "process"})  # the replay runs in the compute
    # process, as in production: what it is given and returns crosses a process boundary
    token = tokens(study_db)[0]
    assert client.get(f"/console/api/trials/{token}/replay").status_code == 401
    assert login(client).status_code == 303
    raw = client.get(f"/console/api/trials/{token}/replay", headers={"Accept-Encoding": "gzip"})
    assert raw.headers["content-encoding"] == "gzip"
    assert client.get(f"/console/api/trials/{token}/replay",
                      headers={"Accept-Encoding": "identity"}).json() == raw.json()  # fmt: skip
    assert client.get("/console/api/trials/nosuchtrial0/replay").status_code == 404
    page = client.get(f"/console/trials/{token}/replay")
    assert page.status_code == 200 and f'data-replay="{token}"' in page.text


JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-5, 5)
    | st.floats(allow_nan=False)
    | st.text(max_size=3),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from("abcd"), inner, max_size=4)
    ),
    max_leaves=20,
)


@given(JSON, JSON)
def test_a_patch_turns_the_old_state_into_the_new_and_leaves_the_old_alone(old, new):
    before = orjson.dumps(old)
    ops: list = []
    diff(old, new, [], ops)
    assert patch(old, ops) == new
    assert orjson.dumps(old) == before
    if old == new:
        assert ops == []


def test_a_growing_list_is_sent_as_what_it_gained():
    ops: list = []
    diff({"m": [1, 2], "t": 1}, {"m": [1, 2, 3], "t": 1}, [], ops)
    assert ops == [["a", ["m"], [3]]]
