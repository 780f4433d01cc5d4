"""Live = offline: every window the live loop stored in a simulated study is the posterior the
offline filter gives on the same stored log — for the paper's filter and for the trust-dynamics
model (a condition's trials as one filter run, carried over; the outcomes the view showed from
the stored game events; the probe read as a report between trials)."""

from __future__ import annotations

import json
import sqlite3
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from app.constants import ROBOTS
from app.data.db import make_engine, session_factory
from app.simulation.study import simulate_study
from app.study.practice import trial_outcomes
from app.study.protocol import load_protocol
from app.trust.design import TrialLog
from app.trust.dynamics import DynamicsFilter, DynamicsParams
from app.trust.dynamics_fit import run_trial
from app.trust.events import RelationalEvent
from app.trust.offline import run_filter

from .test_simulate import SHORT

TOL = 1e-12


def _rows(db: Path, query: str, *args) -> list[tuple]:
    with sqlite3.connect(db) as con:
        return con.execute(query, args).fetchall()


def _log(db: Path, url: str, trial_id: int, name: str) -> TrialLog:
    events = tuple(
        RelationalEvent(t, a, b, k, w)
        for t, a, b, k, w in _rows(
            db,
            "select time, sender, receiver, type, weight from relational_events"
            " where trial_id = ? order by tick, position",
            trial_id,
        )
    )
    ((end,),) = _rows(db, "select time from outcomes where trial_id = ?", trial_id)
    engine = make_engine(url)
    try:
        with session_factory(engine)() as s:
            outcomes = tuple(trial_outcomes(s, trial_id))
    finally:
        engine.dispose()
    return TrialLog(name, 0.0, float(end), events, outcomes)


def _time(db: Path, column: str, trial_id: int) -> datetime:
    """A trial record's timestamp (UTC)."""
    ((value,),) = _rows(db, f"select {column} from trials where id = ?", trial_id)
    t = datetime.fromisoformat(str(value))
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def _practice_end(db: Path, participant_id: int) -> datetime:
    """When the report after practice was given: the end of the last practice trial."""
    rows = _rows(
        db,
        "select trial_id from study_trials where participant_id = ? and phase = 'practice'"
        ' order by "index"',
        participant_id,
    )
    return _time(db, "ended_at", rows[-1][0])


def _stored(db: Path, trial_id: int) -> list[tuple]:
    return _rows(
        db,
        "select window, t_end, robot, posterior, level, data from trust_windows"
        " where trial_id = ? order by window, robot",
        trial_id,
    )


def _conditions(db: Path) -> list[tuple[int, str, list[int], dict, dict]]:
    """Per participant and condition: its main trials in order, reported trust, grounding."""
    out = []
    for pid, reported, grounding in _rows(
        db, "select id, reported_trust, grounding from study_participants"
    ):
        by: dict[str, list[tuple[int, int]]] = {}
        for cond, index, tid in _rows(
            db,
            'select condition, "index", trial_id from study_trials'
            " where participant_id = ? and phase = 'main'",
            pid,
        ):
            by.setdefault(cond, []).append((index, tid))
        for cond, trials in by.items():
            tids = [t for _, t in sorted(trials)]
            out.append((pid, cond, tids, json.loads(reported), json.loads(grounding)))
    return out


def _probe(db: Path, pid: int, cond: str, index: int) -> dict[str, float]:
    answers = dict(
        _rows(
            db,
            "select item, numeric from survey_answers where participant_id = ? and"
            " kind = 'trust_probe' and condition = ? and trial = ?",
            pid,
            cond,
            index,
        )
    )
    return {r: answers[r.lower()] / 10 for r in ROBOTS if r.lower() in answers}


def _simulate(tmp_path: Path, extra: str, n: int = 3, seed: int = 4):
    path = tmp_path / "p.yaml"
    path.write_text(SHORT + extra)
    protocol = load_protocol(path)
    db = tmp_path / "study.sqlite"
    url = f"sqlite:///{db}"
    simulate_study(protocol, url, n, seed=seed)
    return protocol, db, url


DYNAMICS_CASES = {
    "carry-over": "trust: {model: trust-dynamics}\n",
    "carry-over, probe": (
        "trust: {model: trust-dynamics, probe_observation: true}\ntrust_probe: {enabled: true}\n"
    ),
    "no carry-over": "trust: {model: trust-dynamics, carry_over: false}\n",
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(DYNAMICS_CASES))
def test_live_trust_dynamics_windows_equal_the_offline_filter(tmp_path, case):
    protocol, db, url = _simulate(tmp_path, DYNAMICS_CASES[case])
    ts = protocol.trust
    compared = states = gaps = 0
    for pid, cond, tids, reported, grounding in _conditions(db):
        assert grounding["model"] == "trust-dynamics"
        params = DynamicsParams.from_dict(grounding["dynamics"])
        filt = DynamicsFilter(params, ROBOTS, memory=ts.memory, carry_over=ts.carry_over)
        reported_at = _practice_end(db, pid)
        for k, tid in enumerate(tids):
            log = _log(db, url, tid, f"{cond}{k + 1}")
            got: list = []
            first = k == 0 or not ts.carry_over
            # the real time since the filter's last information, from the trial records: the
            # previous trial's end, or (a fresh start) the report after practice
            since = reported_at if first else _time(db, "ended_at", tids[k - 1])
            gap = (_time(db, "created_at", tid) - since).total_seconds()
            assert gap > 0
            gaps += 1
            filt.start_trial(log.trial, 0.0, reported if first else None, gap)
            run_trial(filt, log, ts.window, lambda t, res, got=got: got.extend((t, r) for r in res))
            stored = _stored(db, tid)
            assert len(stored) == len(got) > 0
            for (window, t_end, robot, post, level, data), (t_k, r) in zip(
                stored, sorted(got, key=lambda x: (x[1].window, x[1].robot)), strict=True
            ):
                data = json.loads(data)
                assert (window, robot) == (r.window, r.robot)
                assert t_end == pytest.approx(t_k, abs=1e-9)
                assert np.max(np.abs(np.array(data["posterior21"]) - r.posterior)) <= TOL
                assert np.max(np.abs(np.array(json.loads(post)) - r.posterior11)) <= TOL
                assert abs(level - r.trust_level) <= TOL
                compared += 1
            last = [json.loads(d) for w, *_, d in stored if w == max(s[0] for s in stored)]
            states += sum("dynamics_state" in d for d in last)
            if ts.probe_observation and ts.carry_over:
                probe = _probe(db, pid, cond, k + 1)
                if probe:
                    filt.observe_report(probe)
    assert compared > 50
    assert states > 0
    assert gaps >= 6


def test_live_paper_filter_windows_equal_the_offline_filter(tmp_path):
    protocol, db, url = _simulate(tmp_path, "", n=2, seed=6)
    ts = protocol.trust
    compared = 0
    for _pid, cond, tids, reported, grounding in _conditions(db):
        logs = [_log(db, url, tid, f"{cond}{k + 1}") for k, tid in enumerate(tids)]
        results = list(
            run_filter(
                logs,
                grounding["theta"],
                robots=ROBOTS,
                window=ts.window,
                g0={log.trial: reported for log in logs},
                memory=ts.memory,
                drift=ts.drift,
                prior=ts.prior,
                prior_sd=ts.prior_sd,
                risk=ts.risk,
                carry_over=ts.carry_over,
            )
        )
        stored = [row for tid in tids for row in _stored(db, tid)]
        assert len(stored) == len(results) > 0
        offline = {}
        for r in results:
            offline[(r.trial, r.window, r.robot)] = r
        for tid_k, tid in enumerate(tids):
            for window, _t_end, robot, post, level, _data in _stored(db, tid):
                r = offline[(f"{cond}{tid_k + 1}", window, robot)]
                assert np.max(np.abs(np.array(json.loads(post)) - r.posterior)) <= 1e-10
                assert abs(level - r.trust_level) <= 1e-10
                compared += 1
    assert compared > 50


@pytest.mark.slow
def test_with_the_latent_source_the_model_does_not_change_the_study(tmp_path):
    """`app.simulation.sources` runs the latent and constant sources with the paper's model
    only: the strategy does not read the filter, so the games are the same under either."""
    games = {}
    for model in ("li-zhang-2024", "trust-dynamics"):
        path = tmp_path / f"{model}.yaml"
        path.write_text(SHORT + f"trust: {{model: {model}}}\n")
        db = tmp_path / f"{model}.sqlite"
        simulate_study(load_protocol(path), f"sqlite:///{db}", 2, seed=8, trust_source="latent")
        games[model] = (
            _rows(db, "select trial_id, success, reason, time, n_commands from outcomes"),
            _rows(db, "select trial_id, tick, robot, level, repair from autonomy_changes"),
            _rows(db, "select trial_id, tick, sender, receiver, type from relational_events"),
        )
        assert games[model][1]
    assert games["li-zhang-2024"] == games["trust-dynamics"]


@pytest.mark.slow
def test_live_idle_drain_moves_the_stored_windows(tmp_path):
    """With a population drain above 0 the study controller watches the views for idle robots
    and hands the filter their exposures: the same study stores every window (the filter never
    stopped) and their levels move. Live = offline with the drain, from the export's replayed
    exposures: tests/simulation/test_exposures.py."""
    base = "trust: {model: trust-dynamics}\n"
    drained = "trust: {model: trust-dynamics, dynamics: {drain: 0.2}}\n"
    levels = []
    for k, extra in enumerate((base, drained)):
        folder = tmp_path / str(k)
        folder.mkdir()
        _, db, _ = _simulate(folder, extra, n=1)
        grounding = [g for *_, g in _conditions(db)]
        assert all(
            DynamicsParams.from_dict(g["dynamics"]).drain == (0.2 if k else 0.0) for g in grounding
        )
        query = "select level from trust_windows order by trial_id, window, robot"
        levels.append([r[0] for r in _rows(db, query)])
    plain, drain = levels
    assert len(plain) == len(drain) > 20
    assert max(np.abs(np.subtract(plain, drain))) > 0.02
