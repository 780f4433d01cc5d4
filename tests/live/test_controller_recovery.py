"""A study trial left running is recovered with its controller because the web app registers
the study's controllers itself, not because some import registered them on the way.

Each server below runs in a fresh interpreter, so what is imported there is only what that
server's own code imports."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest
from fastapi.testclient import TestClient

from app.game.human_trust import DEFAULT_THETA
from app.live.settings import LiveSettings
from app.study import controller as study_controller
from app.study.protocol.autonomy import AutonomySettings
from app.study.protocol.trust import TrustModelSettings
from app.web.config import Settings
from app.web.main import create_app
from tests.live.conftest import call, recv_until, rows, send_input

pytestmark = pytest.mark.slow  # four servers, two of them in their own interpreters

#: a fresh interpreter: a server on the database (the app, or a bare manager), then what it
#: recovered for the token
SERVER = textwrap.dedent(
    """
    import asyncio, json, sys
    db_url, token, how = sys.argv[1:4]
    from app.live.settings import LiveSettings
    live = LiveSettings(writer="thread", time_scale=10.0, restart_policy="resume")
    if how == "app":
        from fastapi.testclient import TestClient
        from app.web.config import Settings
        from app.web.main import create_app
        app = create_app(Settings(database_url=db_url, live=live))
        with TestClient(app):
            room = app.state.live.rooms.get(token)
            found = None if room is None else [
                type(room.controller).__module__, type(room.controller).__name__,
                str(room.status), room.game.tick,
            ]
            names = app.state.live.controllers.names()
    else:  # the live manager alone, given no controllers
        from app.data.db import make_engine
        from app.live.manager import LiveManager
        imported = "app.study.controller" in sys.modules
        async def run():
            manager = LiveManager(engine=make_engine(db_url), live=live)
            await manager.start()
            try:
                return manager.rooms.get(token), manager.controllers.names()
            finally:
                await manager.stop()
        room, names = asyncio.run(run())
        found = None if room is None else type(room.controller).__name__
        names = [names, imported]
    print(json.dumps({"found": found, "names": names}))
    """
)


def serve_once(db_url: str, token: str, how: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", SERVER, db_url, token, how],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_running_study_trial_is_recovered_with_its_controller_by_the_app(db_url):
    config = study_controller.controller_config(
        strategy="trust_preserved",
        theta=dict(DEFAULT_THETA),
        reported={"R1": 0.5, "R2": 0.5},
        trust=TrustModelSettings(),
        autonomy=AutonomySettings(),
        state=None,
        trial="1",
    )
    live = LiveSettings(writer="thread", time_scale=10.0)
    app = create_app(Settings(database_url=db_url, live=live))
    with TestClient(app) as client:
        manager = app.state.live
        room = call(
            client, manager.trials.create_trial, seed=6, autonomy={"R1": 0.6, "R2": 0.4},
            controller=study_controller.NAME, controller_config=config, kind="main",
        )  # fmt: skip
        token = room.token
        with client.websocket_connect(f"/ws/trial/{token}") as ws:
            recv_until(ws, lambda m: m["type"] == "state")
            send_input(ws, 1, {"kind": "inquire", "robot": "R1"})
            recv_until(ws, lambda m: m["type"] == "ack")
            recv_until(ws, lambda m: m["type"] == "tick" and m["tick"] >= 15)
        assert isinstance(room.controller, study_controller.StudyController)
    ((status, tick),) = rows(db_url, "select status, tick from trials where token = :t", t=token)
    assert status in ("running", "paused") and tick >= 15  # left behind, to be recovered

    # a live manager given no controllers cannot build the study's one, whatever it imported
    bare = serve_once(db_url, token, "manager")
    assert bare == {"found": None, "names": [["none"], False]}
    ((status_after, _),) = rows(db_url, "select status, tick from trials where token = :t", t=token)
    assert status_after == status  # a trial it cannot recover is left as it was

    # the web app registers the study's controllers in its lifespan: recovered, with its own
    served = serve_once(db_url, token, "app")
    assert served["names"] == ["none", study_controller.NAME]
    module, name, recovered_status, recovered_tick = served["found"]
    assert (module, name) == ("app.study.controller", "StudyController")
    assert recovered_status == "paused" and recovered_tick == tick
