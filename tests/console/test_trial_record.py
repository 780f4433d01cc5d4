"""The console's record of one trial: the page's JSON and the rows its live updates re-read
show the same outcome, as stored."""

from __future__ import annotations

from app.data.db import make_engine, session_factory, upgrade
from app.web.routes.console_trials import _trial_rows
from tests.console.conftest import add_account, login
from tests.export.synthetic import add_participant, add_trial


def test_the_record_and_its_updates_show_the_stored_outcome(make_client, db_url):
    upgrade(db_url)
    engine = make_engine(db_url)
    try:
        pid = add_participant(engine, 1)
        won = add_trial(engine, pid, 1, n_events=5, seed=3)  # odd seed: a success
        lost = add_trial(engine, pid, 2, n_events=5, seed=4)
        with engine.begin() as conn:
            conn.exec_driver_sql("update outcomes set n_commands = 7 where trial_id = ?", (won,))
            conn.exec_driver_sql("delete from outcomes where trial_id = ?", (lost,))
            tokens = {won: "won-trial-token", lost: "unfinished-trial-token"}
            for trial_id, token in tokens.items():  # a token as long as real ones
                conn.exec_driver_sql("update trials set token = ? where id = ?", (token, trial_id))
        add_account(db_url)
        client = make_client()
        assert login(client).status_code == 303
        expected = {
            won: {"success": True, "reason": "time_limit", "time": 300.0, "commands": 7},
            lost: None,  # no outcome yet
        }
        with session_factory(engine)() as s:
            for trial_id, token in tokens.items():
                record = client.get(f"/console/api/trials/{token}").json()
                assert record["outcome"] == expected[trial_id]
                assert _trial_rows(s, token, 0, 0)["outcome"] == expected[trial_id]
    finally:
        engine.dispose()
