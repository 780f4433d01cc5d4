"""A study with every model extension switched on, run by a bot through a real server: the
grounding names the extension's coefficients, and the posterior carried into a condition's
second trial is re-anchored on the probe answered after the first (replayed exactly)."""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest

from app.bots.participant import run_bots
from app.trust.events import RelationalEvent
from app.trust.filter import TrustFilter
from app.trust.model import ModelSpec
from app.trust.priors import probe_update
from tests.bots.conftest import start_server, stop_server

EXTRA = (
    "trust: {effects: type_specific, statistics: [recency, refusal], drift_model: mixture,"
    " drift_sd: 0.08, probe_observation: true, probe_sd: 0.2}\n"
    "trust_probe: {enabled: true}\n"
)
MODEL = ModelSpec("type_specific", ("recency", "refusal"))


@pytest.mark.slow
def test_a_study_with_every_extension(tmp_path):
    server = start_server(
        tmp_path, name="extended", trials=2, limit=30.0, time_scale=60.0, extra=EXTRA
    )
    try:
        (s,) = asyncio.run(run_bots(1, server.url, seed=5, practice_trials=1, timeout=300))
        assert s["status"] == "completed"
        ((grounding,),) = server.sql("select grounding from study_participants")
        theta = json.loads(grounding)["theta"]
        assert list(theta) == list(MODEL.names)
        rows = server.sql(
            "select st.condition, st.\"index\", st.trial_id from study_trials st where st.phase = 'main'"
        )
        by_condition: dict[str, dict[int, int]] = {}
        for condition, index, trial_id in rows:
            by_condition.setdefault(condition, {})[index] = trial_id
        assert len(by_condition) == 2
        for condition, trials in by_condition.items():
            first, second = trials[1], trials[2]
            answers = dict(
                server.sql(
                    "select item, numeric from survey_answers where kind = 'trust_probe'"
                    " and condition = ? and trial = 1",
                    condition,
                )
            )
            assert set(answers) == {"r1", "r2"}
            carried = {}
            for robot in ("R1", "R2"):
                ((post,),) = server.sql(
                    "select posterior from trust_windows where trial_id = ? and robot = ?"
                    " order by window desc limit 1",
                    first,
                    robot,
                )
                carried[robot] = probe_update(json.loads(post), answers[robot.lower()] / 10, 0.2)
            window1 = {
                robot: (t_end, json.loads(post))
                for robot, t_end, post in server.sql(
                    "select robot, t_end, posterior from trust_windows where trial_id = ? and window = 1",
                    second,
                )
            }
            t_end = window1["R1"][0]
            events = [
                RelationalEvent(t, a, b, k, w)
                for t, a, b, k, w in server.sql(
                    "select time, sender, receiver, type, weight from relational_events"
                    " where trial_id = ? and time <= ? order by tick, position",
                    second,
                    t_end,
                )
            ]
            filt = TrustFilter(
                theta,
                ("R1", "R2"),
                prior="reported",
                model=MODEL,
                drift_model="mixture",
                drift_sd=0.08,
            )
            filt.start_trial("replay", 0.0, initial=carried)
            for e in events:
                filt.add(e)
            for r in filt.end_window(t_end):
                np.testing.assert_allclose(r.posterior, window1[r.robot][1], rtol=0, atol=1e-9)
            # the probe moved the carried posterior: without it the replay differs
            plain = TrustFilter(
                theta,
                ("R1", "R2"),
                prior="reported",
                model=MODEL,
                drift_model="mixture",
                drift_sd=0.08,
            )
            last = {}
            for robot in ("R1", "R2"):
                ((post,),) = server.sql(
                    "select posterior from trust_windows where trial_id = ? and robot = ?"
                    " order by window desc limit 1",
                    first,
                    robot,
                )
                last[robot] = json.loads(post)
            plain.start_trial("replay", 0.0, initial=last)
            for e in events:
                plain.add(e)
            moved = [
                not np.allclose(r.posterior, window1[r.robot][1], atol=1e-6)
                for r in plain.end_window(t_end)
            ]
            assert any(moved)
    finally:
        stop_server(server)
