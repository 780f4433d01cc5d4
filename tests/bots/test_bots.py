"""Bots through the whole protocol over real pages and websockets, against a real server."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
from collections import Counter

import pytest

from app.bots.participant import run_bots
from tests.bots.conftest import REPO, start_server, stop_server

pytestmark = pytest.mark.slow


def test_sixteen_bots_end_with_orders_balanced_eight_eight(tmp_path):
    server = start_server(tmp_path, name="balance", limit=30.0, time_scale=60.0)
    try:
        out = subprocess.run(
            [
                sys.executable,
                "-m",
                "app.cli",
                "bots",
                "16",
                "--server",
                server.url,
                "--seed",
                "5",
                "--db",
                f"sqlite:///{server.db}",
            ],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=400,
            check=False,
        )
        assert out.returncode == 0, out.stderr
        summaries = json.loads(out.stdout)
        assert len(summaries) == 16
        orders = Counter(tuple(s["condition_order"]) for s in summaries)
        assert orders == {("baseline", "trust_preserved"): 8, ("trust_preserved", "baseline"): 8}
        for s in summaries:
            assert s["status"] == "completed" and s["completion_code"]
            # each synthetic participant chooses 1 or 2 practice trials
            assert s["trials"]["practice"] in (1, 2)
            assert {k: v for k, v in s["trials"].items() if k != "practice"} == {
                "baseline": 1,
                "trust_preserved": 1,
            }
            assert s["latent_rows"] > 0
            assert [o["condition"] for o in s["outcomes"] if o["phase"] == "main"] == list(
                s["condition_order"]
            )
            assert all(o["status"] == "ended" for o in s["outcomes"])
            assert s["grounding"] in ("fit", "theta_pop")
            main = [o for o in s["outcomes"] if o["phase"] == "main"]
            assert all(o["windows"] > 0 for o in main)  # the filter ran in both conditions
        codes = {s["code"] for s in summaries}
        assert len(codes) == 16
        completed = server.sql(
            "select order_row, count(*) from study_participants where status='completed' "
            "group by order_row"
        )
        assert dict(completed) == {0: 8, 1: 8}
        # the ground truth: latent trust per robot for every window of every game played, on
        # the filter's windows in the main phase
        latent = server.sql("select trial_id, robot, window, t_start, t_end from latent_trust")
        assert len(latent) == sum(s["latent_rows"] for s in summaries)
        played = {t for (t,) in server.sql("select trial_id from study_trials")}
        assert {t for t, *_ in latent} == played
        filtered = set(
            server.sql("select trial_id, robot, window, t_start, t_end from trust_windows")
        )
        main = {row for row in latent if row[0] in {t for t, *_ in filtered}}
        assert main == filtered
        levels = server.sql("select trust_mean, trust_end from latent_trust")
        assert all(0 < a < 1 and 0 < b < 1 for a, b in levels)
    finally:
        stop_server(server)


def test_a_trust_drop_opens_a_revolutionary_period_with_repair_only_in_trust_preserved(tmp_path):
    theta = {
        "baseline_inquire": -0.6,
        "baseline_instruct": -1.0,
        "inertia": 0.0,
        "reciprocity": -0.2,
        "command": 0.0,
        "trust": -4.0,
    }
    extra = "trust:\n  min_commands: 1000000\n  theta_pop: " + json.dumps(theta)
    server = start_server(tmp_path, name="drop", limit=90.0, time_scale=20.0, extra=extra)
    try:
        # in the main phase the bot's trust in R1 collapses at 30 s
        def trust(page, n):
            return {"R1": [(0.0, 0.9), (30.0, 0.02)], "R2": 0.7}

        summaries = asyncio.run(
            run_bots(2, server.url, seed=11, main_trust=trust, theta=theta, timeout=300)
        )
        assert {tuple(s["condition_order"]) for s in summaries} == {
            ("baseline", "trust_preserved"),
            ("trust_preserved", "baseline"),
        }
        rows = server.sql(
            "select st.strategy, w.robot, w.window, w.level, w.data from trust_windows w "
            "join study_trials st on st.trial_id = w.trial_id order by w.trial_id, w.window, w.robot"
        )
        tp = [json.loads(r[4]) for r in rows if r[0] == "trust_preserved" and r[1] == "R1"]
        base = [json.loads(r[4]) for r in rows if r[0] == "baseline"]
        assert tp and base
        # the drop is detected after the initial period: an inflection, then repair deployed
        late = [d for d in tp if d["condition_window"] > 3]
        assert any(d["inflection"] and d["period"] == "revolutionary" and d["repair"] for d in late)
        # baseline: autonomy fixed at the reported trust, never any repair
        assert all(d["repair"] == [] for d in base)
        changes = server.sql(
            "select st.strategy, a.source, a.level, a.repair from autonomy_changes a "
            "join study_trials st on st.trial_id = a.trial_id where st.phase = 'main'"
        )
        assert all(src == "initial" for strat, src, _, _ in changes if strat == "baseline")
        assert any(
            src == "controller" for strat, src, _, _ in changes if strat == "trust_preserved"
        )
        repairs = server.sql(
            "select st.strategy, e.strategy from relational_events e join study_trials st "
            "on st.trial_id = e.trial_id where e.type = 'repair'"
        )
        assert repairs and all(strat == "trust_preserved" for strat, _ in repairs)
    finally:
        stop_server(server)


def test_a_bot_completes_the_default_protocol(tmp_path):
    """The paper's protocol end to end (6 trials per condition, 300 s games) at 100x."""
    from tests.bots.conftest import free_port, serve

    db = tmp_path / "default.sqlite"
    port = free_port()
    process, log = serve(port, f"sqlite:///{db}", ["--time-scale", "100"], tmp_path / "default.log")
    url = f"http://127.0.0.1:{port}"
    try:
        (summary,) = asyncio.run(run_bots(1, url, seed=2, practice_trials=2, timeout=400))
        assert summary["status"] == "completed"
        order = summary["condition_order"]
        assert summary["trials"] == {"practice": 2, order[0]: 6, order[1]: 6}
        main = [o for o in summary["outcomes"] if o["phase"] == "main"]
        assert [o["condition"] for o in main] == [order[0]] * 6 + [order[1]] * 6
        assert all(o["status"] == "ended" and o["windows"] > 0 for o in main)
        seeds = {c: [o["seed"] for o in main if o["condition"] == c] for c in order}
        assert sorted(seeds[order[0]]) == sorted(seeds[order[1]])  # the same 6 scenarios
        assert len(set(seeds[order[0]])) == 6
        practice = [o["seed"] for o in summary["outcomes"] if o["phase"] == "practice"]
        assert not set(practice) & set(seeds[order[0]])
        # the filter carries over: each game of a condition starts from the last posterior of
        # the one before, and the PEM window count goes on
        import sqlite3

        with sqlite3.connect(db) as con:
            games = con.execute(
                'select st.condition, st."index", t.id, t.controller_config from study_trials st '
                "join trials t on t.id = st.trial_id where st.phase = 'main' "
                'order by st.condition, st."index"'
            ).fetchall()
            last = {}
            for cond, index, trial_id, config in games:
                state = json.loads(config)["state"]
                if index == 1:
                    assert state["posterior"] is None and state["trials"] == 0
                else:
                    prev_id = last[cond]
                    for robot in ("R1", "R2"):
                        (post, data) = con.execute(
                            "select posterior, data from trust_windows where trial_id = ? and "
                            "robot = ? order by window desc limit 1",
                            (prev_id, robot),
                        ).fetchone()
                        assert state["posterior"][robot] == json.loads(post)
                        assert (
                            state["detector"][robot]["condition_window"]
                            == (json.loads(data)["condition_window"])
                        )
                    assert state["trials"] == index - 1
                last[cond] = trial_id
    finally:
        process.terminate()
        process.wait(timeout=15)
        log.close()


def test_a_bot_completes_a_protocol_with_every_optional_block(tmp_path):
    extra = (
        "demographics: {enabled: true}\n"
        "trust_probe: {enabled: true, in_practice: true}\n"
        "nasa_tlx: {enabled: true}\n"
        "attention_checks: {enabled: true}\n"
    )
    server = start_server(tmp_path, name="optional", limit=30.0, time_scale=60.0, extra=extra)
    try:
        (s,) = asyncio.run(run_bots(1, server.url, seed=8, practice_trials=2, timeout=300))
        assert s["status"] == "completed" and s["trials"]["practice"] == 2
        kinds = dict(server.sql("select kind, count(*) from survey_answers group by kind"))
        assert kinds["demographics"] == 3 and kinds["attention"] == 2
        assert kinds["practice"] == 2 * 2  # two probes of two robots (the 2nd game ends practice)
        assert kinds["trust_probe"] == 2 * 2 and kinds["nasa_tlx"] == 2 * 6
        (excluded,) = server.sql("select excluded from study_participants")[0]
        assert excluded == 0  # the bot reads the attention checks
        probes = server.sql(
            "select trial, item from survey_answers where kind = 'practice' and item = 'r1'"
        )
        assert sorted(probes) == [(1, "r1"), (2, "r1")]
    finally:
        stop_server(server)


def test_a_bot_completes_a_german_study_and_stores_the_same_codes(tmp_path):
    """The bots read pages by their data attributes and values, and the attention question as
    a person would: a German study runs as an English one, and stores the same values."""
    extra = (
        "language: de\n"
        "demographics: {enabled: true}\n"
        "attention_checks: {enabled: true}\n"
        "completion: {code: DE9876}\n"
    )
    server = start_server(tmp_path, name="german", limit=30.0, time_scale=60.0, extra=extra)
    try:
        (s,) = asyncio.run(run_bots(1, server.url, seed=8, practice_trials=1, timeout=300))
        assert s["status"] == "completed"
        (row,) = server.sql("select excluded, outcome, outcome_code from study_participants")
        assert row == (0, "completed", "DE9876")  # the German attention question read right
        answers = dict(
            server.sql("select item, value from survey_answers where kind = 'demographics'")
        )
        assert answers["gender"] == "Prefer not to say" and answers["gaming"] == "Weekly"
        texts = [t for (t,) in server.sql("select text from relational_events where sender = 'H'")]
        # the human's commands as the log shows them: the German wording
        assert texts and all(t == "Status?" or t.startswith("Geh zu Gebäude ") for t in texts)
    finally:
        stop_server(server)


def test_a_bot_posts_labels_holding_html_characters_as_they_are(tmp_path):
    """Condition labels with & < > " ' are shown escaped and posted back unescaped."""
    from tests.bots.conftest import free_port, serve

    labels = ["A & <B>", "\"C\" 'D'"]
    protocol = tmp_path / "labels.yaml"
    protocol.write_text(
        "name: labels\n"
        "practice: {min_trials: 1, max_trials: 2}\n"
        "main:\n"
        "  trials_per_condition: 1\n"
        "  conditions:\n"
        f"    - {{id: baseline, strategy: baseline, label: '{labels[0]}'}}\n"
        "    - {id: trust_preserved, strategy: trust_preserved, label: '\"C\" ''D'''}\n"
        "game: {time_limit: 30, explosion_time_min: 18, explosion_time_max: 27}\n"
    )
    db = tmp_path / "labels.sqlite"
    port = free_port()
    args = ["--protocol", str(protocol), "--time-scale", "40"]
    process, log = serve(port, f"sqlite:///{db}", args, tmp_path / "labels.log")
    try:
        url = f"http://127.0.0.1:{port}"
        (summary,) = asyncio.run(run_bots(1, url, seed=3, practice_trials=1, timeout=300))
        assert summary["status"] == "completed"
        import sqlite3

        with sqlite3.connect(db) as con:
            (answer,) = con.execute(
                "select value from survey_answers where item = 'preference'"
            ).fetchone()
        assert answer in ("baseline", "trust_preserved")  # the label chosen, stored by id
    finally:
        process.terminate()
        process.wait(timeout=15)
        log.close()


ENDINGS = """\
attention_checks:
  enabled: true
  on_exclusion: end
  items: [{id: att1, text: "To show that you are reading carefully, please answer 7 here.", expected: 7, after: instructions}]
outcomes:
  withdrawn: {code: CWD}
  failed_attention: {code: CFA}
"""


def test_bots_told_to_withdraw_drop_out_or_fail_attention_end_with_those_outcomes(tmp_path):
    server = start_server(tmp_path, name="endings", time_scale=60.0, extra=ENDINGS)
    try:
        args = ["--behaviour", "withdraw=1", "--behaviour", "drop_out=1"]
        args += ["--behaviour", "fail_attention=1", "--behaviour", "phone=1", "--seed", "2"]
        out = subprocess.run(
            [sys.executable, "-m", "app.cli", "bots", "5", "--server", server.url, *args],
            cwd=REPO, capture_output=True, text=True, timeout=400, check=False,
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        got = [(s["behaviour"], s["status"], s["outcome"]) for s in json.loads(out.stdout)]
        assert got == [
            ("withdraw", "withdrawn", "withdrawn"),
            ("drop_out", "active", None),  # left; times out after the dropout horizon
            ("fail_attention", "excluded", "failed_attention"),
            ("phone", None, "screened_out"),  # a visitor: turned away before consent
            ("complete", "completed", "completed"),
        ]
        assert server.sql("select outcome, reason from visitor_outcomes") == [
            ("screened_out", "keyboard: touch-only device (5 touch points)")
        ]
        rows = server.sql(
            "select outcome, outcome_code from study_participants order by prolific_pid"
        )  # bot2x0 .. bot2x4, without the phone (bot2x3)
        assert rows[:3] == [("withdrawn", "CWD"), (None, None), ("failed_attention", "CFA")]
        assert rows[3][0] == "completed" and len(rows[3][1]) == 8  # a code of its own
        bad = subprocess.run(
            [sys.executable, "-m", "app.cli", "bots", "1", "--server", server.url,
             "--behaviour", "sleep=1"],
            cwd=REPO, capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        assert bad.returncode == 2 and "NAME one of" in bad.stderr
    finally:
        stop_server(server)


def test_a_bot_that_drops_out_and_comes_back_late_meets_its_timed_out_page(tmp_path):
    extra = "outcomes:\n  timed_out: {code: CLATE}\n"
    # a horizon of 0.6 s, and a bot that comes back after 3 s: past it whatever the load
    server = start_server(
        tmp_path, name="late", time_scale=60.0, extra=extra, main="dropout_after_minutes: 0.01"
    )
    try:
        (s,) = asyncio.run(
            run_bots(1, server.url, seed=3, behaviours=["drop_out"], return_after=3.0)
        )
        assert (s["status"], s["outcome"], s["completion_code"]) == (
            "dropped",
            "timed_out",
            "CLATE",
        )
    finally:
        stop_server(server)


def test_a_bot_that_switches_tabs_is_summarised_as_hidden(tmp_path):
    from app.study.interactions import summarise

    server = start_server(tmp_path, name="tabs", time_scale=60.0)
    try:
        (s,) = asyncio.run(run_bots(1, server.url, seed=6, behaviours=["switch_tabs"]))
        assert s["status"] == "completed"
        games = sum(s["trials"].values())
        rows = server.sql("select kind, page, client_ms, value from interaction_events order by id")
        assert [r[0] for r in rows].count("hidden") == games
        assert summarise(rows)["hidden_s"] == 2.0 * games and summarise(rows)["blurs"] == games
    finally:
        stop_server(server)


IN_GAME = """\
attention_checks:
  on_exclusion: end
  in_game: {enabled: true, at: [4], respond_within: 3}
"""


def test_an_idle_bot_misses_the_in_game_question_and_ends_failed_attention(tmp_path):
    server = start_server(tmp_path, name="idle", time_scale=20.0, extra=IN_GAME)
    try:
        idle, present = asyncio.run(
            run_bots(2, server.url, seed=5, behaviours=["idle", "complete"])
        )
        assert (idle["behaviour"], idle["status"], idle["outcome"]) == (
            "idle", "excluded", "failed_attention"
        )  # fmt: skip
        assert (present["status"], present["outcome"]) == ("completed", "completed")
        rows = server.sql(
            "select p.code, st.phase, g.kind, g.data from game_events g join study_trials st "
            "on st.trial_id = g.trial_id join study_participants p on p.id = st.participant_id "
            "where g.kind like 'presence%' order by g.id"
        )
        mine = [(phase, kind) for code, phase, kind, _ in rows if code == idle["code"]]
        assert mine == [("main", "presence_prompt"), ("main", "presence_missed")]  # then out
        theirs = [(k, json.loads(d)) for c, _, k, d in rows if c == present["code"]]
        assert [k for k, _ in theirs] == ["presence_prompt", "presence_answer"] * 2
        # answered a second after it opened, and before the window closed (a few ticks late)
        assert all(1.0 <= d["latency"] < 3.0 for k, d in theirs if k == "presence_answer")
        ((failures, excluded),) = server.sql(
            "select attention_failures, excluded from study_participants where code = ?",
            idle["code"],
        )
        assert (failures, bool(excluded)) == (1, True)
        # the idle bot sent no input to any game; the answer is a logged input of the other's
        answers = server.sql(
            "select count(*) from trial_inputs i join study_trials st on st.trial_id = "
            "i.trial_id join study_participants p on p.id = st.participant_id where "
            "i.kind = 'present' and p.code = ?",
            present["code"],
        )
        assert answers == [(2,)]
    finally:
        stop_server(server)
