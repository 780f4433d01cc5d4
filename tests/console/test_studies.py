"""Studies as records: created from a protocol (errors as file:line: reason, nothing stored),
their own link and counterbalancing, paused/closed/target refusals, the default study reused;
exclusion (flagged, slot released, logged); the monitor's snapshot against the database."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.console.monitor import MonitorHub
from app.console.trial_details import credible_band
from tests.admission import AGREE

from .conftest import session_csrf

SMALL = (
    "name: {name}\nmain: {{trials_per_condition: 1}}\npractice: {{min_trials: 1, max_trials: 2}}\n"
)


def _create(client, text: str, filename: str = "p.yaml", **form):
    data = {"csrf_token": session_csrf(client), **form}
    files = {"protocol_file": (filename, text.encode(), "text/yaml")}
    return client.post("/console/studies", data=data, files=files, follow_redirects=False)


def _enter(client, link: str, pid: str | None = None):
    """A visitor of `link` who agrees on the consent page (a participant from then on)."""
    params = {"PROLIFIC_PID": pid, "STUDY_ID": "s", "SESSION_ID": "x"} if pid else {}
    return client.post(link, params=params, data=AGREE, follow_redirects=False)


def test_a_bad_protocol_is_refused_with_file_line_reason(logged_in, query):
    bad = _create(logged_in, "name: x\nmain:\n  trials_per_condition: 0\n", "pilot.yaml")
    assert bad.status_code == 422
    assert "pilot.yaml:3: main.trials_per_condition" in bad.text
    dup = _create(logged_in, "name: a\nname: b\n", "dup.yaml")
    assert dup.status_code == 422 and "dup.yaml:2: duplicate key" in dup.text
    assert query("select count(*) from studies") == [(1,)]  # only the default study


def test_a_bad_protocol_shows_every_problem(logged_in, query):
    bad = _create(logged_in, "name: x\nmain:\n  trials_per_condition: 0\nbribery: 1\n", "two.yaml")
    assert bad.status_code == 422
    assert "2 problems:" in bad.text
    assert "<li>two.yaml:3: main.trials_per_condition" in bad.text
    assert "<li>two.yaml:4: bribery: unknown setting &#39;bribery&#39;</li>" in bad.text
    assert query("select count(*) from studies") == [(1,)]


@pytest.mark.slow
def test_a_study_is_created_with_its_own_link_and_stored_protocol(logged_in, query):
    made = _create(logged_in, SMALL.format(name="pilot-a"), target_completers="3")
    assert made.status_code == 303
    study_id = int(made.headers["location"].rsplit("/", 1)[1])
    page = logged_in.get(f"/console/studies/{study_id}")
    assert "/study/pilot-a?PROLIFIC_PID=" in page.text
    rows = query("select name, slug, status, target_completers, protocol_text from studies")
    assert ("pilot-a", "pilot-a", "open", 3, SMALL.format(name="pilot-a")) in rows
    # same name again: refused, counterbalancing is per name
    again = _create(logged_in, SMALL.format(name="pilot-a"))
    assert again.status_code == 422 and "exists already" in again.text
    # its link creates participants of this study, counterbalanced on their own
    for i in range(3):
        assert _enter(logged_in, "/study/pilot-a", f"pa{i}").status_code == 303
    assert _enter(logged_in, "/study", "default0").status_code == 303
    by_study = query("select study, order_row from study_participants order by id")
    assert by_study[:3] == [("pilot-a", 0), ("pilot-a", 1), ("pilot-a", 0)]
    assert by_study[3][0] != "pilot-a" and by_study[3][1] == 0  # the default study's own rows
    actions = query("select experimenter, action, target from console_actions")
    assert actions == [("lead@lab.example", "study created", "pilot-a")]
    assert logged_in.get("/study/no-such-study").status_code == 404


def test_a_study_from_study_protocols(logged_in, query):
    response = logged_in.post(
        "/console/studies",
        data={"csrf_token": session_csrf(logged_in), "shipped": "../pyproject.toml"},
    )
    assert response.status_code == 422
    assert query("select count(*) from studies") == [(1,)]


def _set_status(client, study_id: int, status: str, reason: str = "testing"):
    return client.post(
        f"/console/studies/{study_id}/status",
        data={"csrf_token": session_csrf(client), "status": status, "reason": reason},
        follow_redirects=False,
    )


def test_paused_and_closed_studies_refuse_newcomers_only(logged_in, query):
    study_id = int(_create(logged_in, SMALL.format(name="pilot-b")).headers["location"][-1])
    first = _enter(logged_in, "/study/pilot-b", "inside")
    assert first.status_code == 303
    assert _set_status(logged_in, study_id, "paused", reason="").status_code == 422  # say why
    assert _set_status(logged_in, study_id, "paused").status_code == 303
    refused = _enter(logged_in, "/study/pilot-b", "newcomer")
    assert refused.status_code == 503 and "not recruiting" in refused.text
    seen = logged_in.get("/study/pilot-b", params={"PROLIFIC_PID": "newcomer"})
    assert seen.status_code == 503 and "not recruiting" in seen.text
    back = logged_in.get(  # a returning participant goes on
        "/study/pilot-b", params={"PROLIFIC_PID": "inside"}, follow_redirects=False
    )
    assert back.status_code == 303 and back.headers["location"] == first.headers["location"]
    assert logged_in.get(first.headers["location"]).status_code == 200  # those inside go on
    assert _set_status(logged_in, study_id, "open").status_code == 303
    assert _enter(logged_in, "/study/pilot-b", "newcomer").status_code == 303
    assert _set_status(logged_in, study_id, "closed").status_code == 303
    closed = _enter(logged_in, "/study/pilot-b", "late")
    assert closed.status_code == 410 and "closed" in closed.text
    reopen = _set_status(logged_in, study_id, "open")  # closed for good: refused, and
    assert reopen.status_code == 409 and "closed -&gt; open is not allowed" in reopen.text
    assert "closed is final" in reopen.text
    assert query("select status from studies where id = :i", i=study_id) == [("closed",)]
    assert query("select count(*) from study_participants where study = 'pilot-b'") == [(2,)]
    logged = query("select action, reason from console_actions where target = 'pilot-b'")
    assert ("study paused", "testing") in logged and ("study closed", "testing") in logged
    assert logged.count(("study open", "testing")) == 1  # the refused reopening logged nothing


def test_posting_the_consent_of_a_paused_or_closed_study_is_refused_and_stores_nothing(
    logged_in, query
):
    """``POST /study`` (the default study's link) and ``POST /study/{slug}`` meet the same
    refusal as the GET, whatever the form says, with or without a crowdsourcing id."""
    study_id = int(_create(logged_in, SMALL.format(name="pilot-p")).headers["location"][-1])
    default_id = query("select id from studies where is_default")[0][0]
    before = query("select count(*) from study_participants")
    for link, sid in (("/study", default_id), ("/study/pilot-p", study_id)):
        assert _set_status(logged_in, sid, "paused").status_code == 303
        for params, form in (
            ({"PROLIFIC_PID": "late1", "STUDY_ID": "s", "SESSION_ID": "x"}, AGREE),
            ({}, AGREE),
            ({}, {}),  # no consent given: still "not recruiting", not the consent page again
        ):
            refused = logged_in.post(link, params=params, data=form, follow_redirects=False)
            assert refused.status_code == 503, (link, params, form, refused.status_code)
            assert "not recruiting" in refused.text
        assert _set_status(logged_in, sid, "closed").status_code == 303
        closed = logged_in.post(link, data=AGREE, follow_redirects=False)
        assert closed.status_code == 410 and "closed" in closed.text
    assert query("select count(*) from study_participants") == before


def test_a_reached_target_closes_entry(logged_in, query):
    _create(logged_in, SMALL.format(name="pilot-c"), target_completers="1")
    assert _enter(logged_in, "/study/pilot-c", "c0").status_code == 303
    query("update study_participants set status = 'completed' where study = 'pilot-c'")
    full = _enter(logged_in, "/study/pilot-c", "c1")
    assert full.status_code == 410 and "all the participants it needs" in full.text


def test_status_change_without_csrf_changes_nothing(logged_in, query):
    response = logged_in.post("/console/studies/1/status", data={"status": "closed", "reason": "x"})
    assert response.status_code == 403
    assert query("select status from studies where id = 1") == [("open",)]


def test_the_default_study_is_reused_with_its_stored_protocol(make_client, db_url, tmp_path, query):
    from .conftest import add_account

    add_account(db_url)
    protocol = tmp_path / "mine.yaml"
    protocol.write_text(SMALL.format(name="mine"))
    client = make_client(protocol=protocol)
    assert _enter(client, "/study", "m0").status_code == 303
    client.__exit__(None, None, None)
    protocol.write_text(
        SMALL.format(name="mine").replace("trials_per_condition: 1", "trials_per_condition: 4")
    )
    make_client(protocol=protocol)
    rows = query("select name, is_default, protocol_text from studies where name = 'mine'")
    assert rows == [("mine", 1, SMALL.format(name="mine"))]  # reused, as first stored
    assert query("select count(*) from studies where is_default") == [(1,)]


def test_exclude_flags_releases_the_slot_and_is_logged(logged_in, query):
    _create(logged_in, SMALL.format(name="pilot-d"))
    assert _enter(logged_in, "/study/pilot-d", "d0").status_code == 303
    ((code,),) = query("select code from study_participants where study = 'pilot-d'")
    no_csrf = logged_in.post(f"/console/participants/{code}/exclude", data={"reason": "x"})
    assert no_csrf.status_code == 403
    assert query(f"select status from study_participants where code = '{code}'") == [("active",)]
    done = logged_in.post(
        f"/console/participants/{code}/exclude",
        data={"csrf_token": session_csrf(logged_in), "reason": "did not follow instructions"},
        follow_redirects=False,
    )
    assert done.status_code == 303
    assert query(f"select status, excluded from study_participants where code = '{code}'") == [
        ("excluded", 1)
    ]
    # the released slot (row 0) goes to the next newcomer
    assert _enter(logged_in, "/study/pilot-d", "d1").status_code == 303
    assert query("select order_row from study_participants where prolific_pid = 'd1'") == [(0,)]
    assert query(
        "select experimenter, action, reason from console_actions where target = :c", c=code
    ) == [("lead@lab.example", "participant excluded", "did not follow instructions")]
    page = logged_in.get(f"/console/participants/{code}")
    assert "did not follow instructions" in page.text and "flagged excluded" in page.text


def test_snapshot_counts_match_the_database(logged_in, query):
    made = _create(logged_in, SMALL.format(name="pilot-e"))
    study_id = int(made.headers["location"].rsplit("/", 1)[1])
    for i in range(5):
        _enter(logged_in, "/study/pilot-e", f"e{i}")
    query("update study_participants set status = 'completed' where prolific_pid in ('e0', 'e1')")
    query("update study_participants set status = 'withdrawn' where prolific_pid = 'e2'")
    snap = logged_in.get(f"/console/api/studies/{study_id}/snapshot").json()
    assert snap["counts"] == {
        "active": 2,
        "completed": 2,
        "dropped": 0,
        "excluded": 0,
        "withdrawn": 1,
    }
    assert snap["total"] == 5
    expected = {}
    for row, status in query(
        "select order_row, status from study_participants where study = 'pilot-e'"
    ):
        expected.setdefault(row, {"completed": 0, "active": 0})
        if status in ("completed", "active"):
            expected[row][status] += 1
    assert {
        o["row"]: {"completed": o["completed"], "active": o["active"]} for o in snap["orders"]
    } == expected
    by_code = {p["code"]: p for p in snap["participants"]}
    for code, pid in query(
        "select code, prolific_pid from study_participants where study = 'pilot-e'"
    ):
        assert by_code[code]["prolific_pid"] == pid
        assert by_code[code]["page"] == "instructions" and by_code[code]["trials_played"] == 0


def test_the_hub_reads_once_per_period_for_any_number_of_watchers():
    calls = []

    async def produce(key):
        calls.append(key)
        return {"n": len(calls)}

    async def main():
        hub = MonitorHub(produce, period=0.2)

        async def watcher(seen):
            async for value in hub.watch("s"):
                seen.append(value["n"])
                if len(seen) == 3:
                    return

        seen = [[] for _ in range(5)]
        await asyncio.wait_for(asyncio.gather(*(watcher(s) for s in seen)), 5)
        await hub.stop()
        return seen

    seen = asyncio.run(main())
    assert len(calls) <= 4  # three updates (and at most one more) for five watchers
    assert all(s == [1, 2, 3] for s in seen)


@given(
    st.lists(st.floats(0, 1, allow_nan=False), min_size=11, max_size=11).filter(
        lambda p: sum(p) > 1e-6
    )
)
def test_credible_band_brackets_the_mass(posterior):
    lo, hi = credible_band(posterior)
    p = np.asarray(posterior) / sum(posterior)
    grid = np.linspace(0, 1, 11)
    assert 0.0 <= lo <= hi <= 1.0
    # the 5% and 95% quantiles: less than 5% of the mass below lo, at most 5% above hi,
    # and lo, hi are the smallest grid points with that property
    assert p[grid < lo - 1e-9].sum() < 0.05 + 1e-9
    assert p[grid > hi + 1e-9].sum() <= 0.05 + 1e-9
    assert p[grid <= lo + 1e-9].sum() >= 0.05 - 1e-9
    assert p[grid <= hi + 1e-9].sum() >= 0.95 - 1e-9


def test_credible_band_of_a_point_mass_is_that_point():
    posterior = [0.0] * 11
    posterior[7] = 1.0
    assert credible_band(posterior) == (0.7, 0.7)
