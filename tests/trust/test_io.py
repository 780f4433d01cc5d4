"""The SPEC §6 readers: weights, header matching, per-trial trust, theta files."""

import json

import pytest

from app.trust.errors import DataError
from app.trust.io import (
    assemble_trials,
    read_events,
    read_theta,
    read_trials,
    read_trust,
    trust_table,
)


def test_events_with_weights_and_loose_headers(tmp_path):
    path = tmp_path / "e.csv"
    path.write_text(
        " Trial ,TIME,sender,receiver,type,weight,extra\n"
        "2,0.0,H,R1,inquire,,x\n2,1.0,R1,H,report,0.5,x\n1,3.0,H,R2,Instruct,2,x\n\n"
    )
    events = read_events(path)
    assert list(events) == ["2", "1"]
    assert [e.weight for _, e in events["2"]] == [1.0, 0.5]
    assert events["1"][0][1].type == "instruct" and events["1"][0][0] == 4
    trials = assemble_trials(events, None)
    assert [(t.trial, t.start, t.end) for t in trials] == [("2", 0.0, 1.0), ("1", 3.0, 3.0)]


def test_negative_weight_and_short_rows(tmp_path):
    path = tmp_path / "e.csv"
    path.write_text("trial,time,sender,receiver,type,weight\n1,0.0,H,R1,inquire,-1\n")
    with pytest.raises(DataError, match="line 2: weight -1 is negative"):
        read_events(path)
    path.write_text("trial,time,sender,receiver,type\n1,0.0,H\n")
    with pytest.raises(DataError, match="line 2: 3 fields"):
        read_events(path)


def test_trust_per_trial_and_missing(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("trial,receiver,trust\n1,R1,0.2\n1,R2,0.9\n2,R1,0.5\n")
    overall, per_trial = read_trust(path)
    assert overall == {} and per_trial["1"] == {"R1": 0.2, "R2": 0.9}
    assert trust_table(overall, per_trial, ["1"], ["R1", "R2"]) == {"1": {"R1": 0.2, "R2": 0.9}}
    with pytest.raises(DataError, match="no trust for trial 2 for robot"):
        trust_table(overall, per_trial, ["1", "2"], ["R1", "R2"], trust_file="t.csv")
    path.write_text("receiver,trust\nR1,0.2\nR1,0.3\n")
    with pytest.raises(DataError, match="line 3: trust for R1 given twice"):
        read_trust(path)


def test_trials_file_duplicates(tmp_path):
    path = tmp_path / "tr.csv"
    path.write_text("trial,start,end\n1,0,10\n1,0,20\n")
    with pytest.raises(DataError, match="line 3: trial 1 appears twice"):
        read_trials(path)


def test_theta_files(tmp_path):
    names = ["baseline_inquire", "baseline_instruct", "inertia", "reciprocity", "command", "trust"]
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(dict.fromkeys(names, 0.5)))
    assert read_theta(bare)["trust"] == 0.5
    wrapped = tmp_path / "fit.json"
    wrapped.write_text(json.dumps({"theta": dict.fromkeys(names, 1), "se": {}}))
    assert read_theta(wrapped)["inertia"] == 1.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"trust": 1}))
    with pytest.raises(DataError, match="missing baseline_inquire"):
        read_theta(bad)
    bad.write_text("{not json")
    with pytest.raises(DataError, match="not valid JSON"):
        read_theta(bad)
    with pytest.raises(DataError, match="cannot read"):
        read_theta(tmp_path / "absent.json")


def test_written_files_read_back_exactly(tmp_path):
    """write_logs then the readers give the same trials, events and trust, value for value."""
    from app.trust.design import TrialLog
    from app.trust.events import RelationalEvent
    from app.trust.io import assemble_trials, read_events, read_trials, read_trust, write_logs

    logs = [
        TrialLog(
            "a",
            0.0,
            12.5,
            (
                RelationalEvent(0.1, "H", "R1", "inquire"),
                RelationalEvent(1.1, "R1", "H", "report"),
                RelationalEvent(1.1, "H", "R2", "instruct", 0.5),
                RelationalEvent(7.0 + 1.0 / 3.0, "R2", "H", "refuse"),
            ),
        ),
        TrialLog("b", 2.0, 9.0, (RelationalEvent(2.0, "H", "R2", "instruct"),)),
    ]
    trust = {"a": {"R1": 0.3, "R2": 0.7}, "b": {"R1": 0.1, "R2": 1.0 / 3.0}}
    write_logs(tmp_path, logs, trust)
    back = assemble_trials(
        read_events(tmp_path / "events.csv"), read_trials(tmp_path / "trials.csv")
    )
    assert back == logs
    _, per_trial = read_trust(tmp_path / "trust.csv")
    assert per_trial == trust


def test_written_trial_times_read_back_exactly(tmp_path):
    """write_trials keeps the logs' started_at/ended_at (created_at,ended_at), value for
    value, an unknown one as an empty cell; logs without times give the file of before."""
    from app.trust.design import TrialLog
    from app.trust.events import RelationalEvent
    from app.trust.io import (
        assemble_trials,
        read_events,
        read_trial_times,
        read_trials,
        with_times,
        write_events,
        write_trials,
    )

    logs = [
        TrialLog(
            "a",
            0.0,
            12.5,
            (RelationalEvent(0.1, "H", "R1", "inquire"),),
            started_at=3.0 + 1.0 / 3.0,
            ended_at=160.123456789,
        ),
        TrialLog("b", 2.0, 9.0, (RelationalEvent(2.0, "H", "R2", "instruct"),)),
        TrialLog("c", 0.0, 5.0, started_at=400.1, ended_at=None),
    ]
    write_events(tmp_path / "events.csv", logs)
    write_trials(tmp_path / "trials.csv", logs)
    header = (tmp_path / "trials.csv").read_text().splitlines()[0]
    assert header == "trial,start,end,created_at,ended_at"
    times, reported_at = read_trial_times(tmp_path / "trials.csv")
    assert times == {"a": (3.0 + 1.0 / 3.0, 160.123456789), "b": (None, None), "c": (400.1, None)}
    assert reported_at is None
    back = with_times(
        assemble_trials(read_events(tmp_path / "events.csv"), read_trials(tmp_path / "trials.csv")),
        times,
    )
    assert back == logs

    plain = [TrialLog(t.trial, t.start, t.end, t.events) for t in logs]
    write_trials(tmp_path / "plain.csv", plain)
    assert (tmp_path / "plain.csv").read_text() == (
        "trial,start,end\na,0.0,12.5\nb,2.0,9.0\nc,0.0,5.0\n"
    )
    assert read_trial_times(tmp_path / "plain.csv") == ({}, None)
