"""The idle exposures of an export: `exposures.csv`, every game replayed from its seed and inputs
with the view judged as the study's server judges it live (app.autonomy.seen.IdleWatch).

One simulated study with a population idle drain (the live controller watched the views and
fed the filter), exported as an analyst gets it. The file equals a recomputation from the raw
database rows (the game rebuilt and stepped here, its stored events checked tick by tick), and
`sartrust fit --model trust-dynamics --exposures` (and `--outcomes outcomes.csv`) reads it as
it is; the server's practice grounding read the same practice exposures; live = offline: every
stored posterior is the offline filter's on the exported events, outcomes and exposures."""

from __future__ import annotations

import csv
import json
import sqlite3
from collections import defaultdict
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.autonomy.seen import IdleWatch, seen_outcomes
from app.constants import ROBOTS
from app.game.engine import Game
from app.game.inputs import restore_input
from app.game.scenario import generate_scenario
from app.game.settings import GameSettings
from app.simulation.study import simulate_study
from app.study.protocol import load_protocol
from app.trust.design import TrialLog
from app.trust.dynamics import DynamicsFilter, DynamicsParams
from app.trust.dynamics_fit import run_trial
from app.trust.events import RelationalEvent
from app.trust.outcomes import Exposure, Outcome

from .test_simulate import SHORT, sartrust

pytestmark = pytest.mark.slow

DRAIN = 0.2
#: the population drain on, and fitted to each participant's practice besides the defaults
PROTOCOL = SHORT + (
    f"trust: {{model: trust-dynamics, min_commands: 1, dynamics: {{drain: {DRAIN}}},\n"
    "        dynamics_free: [baseline_inquire, baseline_instruct, trust, drain]}\n"
)
TOL = 1e-12


@dataclass
class Drained:
    db: Path
    out: Path  # `sartrust export` of the study
    window: float
    memory: float
    carry_over: bool


def read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def sql(db: Path, query: str, *args: object) -> list[tuple]:
    with sqlite3.connect(db) as con:
        return con.execute(query, args).fetchall()


def _study(folder: Path, text: str) -> Drained:
    path = folder / "p.yaml"
    path.write_text(text)
    protocol = load_protocol(path)
    db = folder / "study.sqlite"
    # seed 5: both participants' practice fits identify coefficients (seed 4's identified none,
    # so their groundings were the population values whatever the practice showed)
    simulate_study(protocol, f"sqlite:///{db}", 2, seed=5)
    out = folder / "export"
    done = sartrust("export", "--db", f"sqlite:///{db}", "--out", str(out), "--protocol", str(path))
    assert done.returncode == 0, done.stderr
    ts = protocol.trust
    return Drained(db, out, ts.window, ts.memory, ts.carry_over)


@pytest.fixture(scope="module")
def drained(tmp_path_factory: pytest.TempPathFactory) -> Drained:
    return _study(tmp_path_factory.mktemp("drained"), PROTOCOL)


@pytest.fixture(scope="module")
def drained_split(tmp_path_factory: pytest.TempPathFactory) -> Drained:
    """The same study with 1.5 s windows: window ends inside a second of game time, where the
    live controller splits that second's idle stretch."""
    text = PROTOCOL.replace("min_commands: 1,", "min_commands: 1, window: 1.5,")
    assert "window: 1.5" in text
    return _study(tmp_path_factory.mktemp("split"), text)


@pytest.fixture(scope="module")
def drained_fresh(tmp_path_factory: pytest.TempPathFactory) -> Drained:
    """The same study with ``carry_over: false``: each main game starts fresh from the report
    after practice, relaxed over the time since it (app.study.trials.carry_over's report_gap)."""
    text = PROTOCOL.replace("min_commands: 1,", "min_commands: 1, carry_over: false,")
    assert "carry_over: false" in text
    return _study(tmp_path_factory.mktemp("fresh"), text)


def replayed_here(db: Path, trial_id: int) -> list[tuple[str, float, str, float]]:
    """The trial's idle stretches from its raw rows: its game built and stepped here with the
    inputs the server applied, the watch fed the view after every tick before the outcome (as
    the study controller is live); every tick's relational events must be the stored ones."""
    ((seed, settings, autonomy, repair, last),) = sql(
        db, "select seed, settings, autonomy, repair, tick from trials where id = ?", trial_id
    )
    gs = GameSettings.model_validate(json.loads(settings))
    game = Game(generate_scenario(seed, gs), gs, json.loads(autonomy), seed)
    for robot, strategies in json.loads(repair or "{}").items():
        if strategies:
            game.set_repair(robot, strategies)
    inputs: dict[int, list] = defaultdict(list)
    for tick, reason, payload in sql(
        db,
        "select tick, reason, payload from trial_inputs where trial_id = ?"
        " order by tick, position, id",
        trial_id,
    ):
        if not (reason or "").startswith("not applied"):
            inputs[tick].append(restore_input(json.loads(payload)))
    stored: dict[int, list] = defaultdict(list)
    for tick, sender, receiver, kind in sql(
        db,
        "select tick, sender, receiver, type from relational_events where trial_id = ?"
        " order by tick, position",
        trial_id,
    ):
        stored[tick].append((sender, receiver, kind))
    watch = IdleWatch(ROBOTS)
    while game.outcome is None and game.tick < last:
        result = game.step(inputs.get(game.tick + 1, []))
        got = [(m.event.sender, m.event.receiver, m.event.type) for m in result.messages]
        assert got == stored.get(result.tick, []), (trial_id, result.tick)
        if game.outcome is None:
            watch.see(game.human_view())
    ((outcome_tick,),) = sql(db, "select tick from outcomes where trial_id = ?", trial_id)
    assert game.outcome is not None and game.outcome.tick == outcome_tick
    return [(str(trial_id), x.time, x.robot, x.seconds) for x in watch.exposures]


def test_the_export_writes_each_games_idle_exposures_as_a_replay_finds_them(drained):
    rows = read(drained.out / "exposures.csv")
    assert list(rows[0]) == ["trial", "time", "robot", "seconds", "participant"]
    trials = read(drained.out / "trials.csv")
    want = [x for t in trials for x in replayed_here(drained.db, int(t["trial"]))]
    got = [(r["trial"], float(r["time"]), r["robot"], float(r["seconds"])) for r in rows]
    assert got == want  # exactly: the file's floats read back to the same doubles
    owner = {t["trial"]: t["participant"] for t in trials}
    assert all(r["participant"] == owner[r["trial"]] for r in rows)
    # the drain had something to read: robots seen idle, in practice and main games
    phase = {t["trial"]: t["phase"] for t in trials}
    assert {phase[r["trial"]] for r in rows} == {"practice", "main"}
    seconds = defaultdict(float)
    for r in rows:
        seconds[r["trial"]] += float(r["seconds"])
    end = {t["trial"]: float(t["end"]) for t in trials}
    assert all(0 < s <= 2 * end[t] for t, s in seconds.items())  # two robots at most
    assert sum(seconds.values()) > 10
    # the codebook and the package describe the file
    package = json.loads((drained.out / "datapackage.json").read_text())
    (resource,) = [r for r in package["resources"] if r["name"] == "exposures"]
    assert [f["name"] for f in resource["schema"]["fields"]] == list(rows[0])
    assert "### `exposures.csv`" in (drained.out / "codebook.md").read_text()


def test_a_game_that_cannot_be_replayed_as_logged_gets_no_rows_and_a_note(drained, tmp_path):
    db = tmp_path / "study.sqlite"
    db.write_bytes(drained.db.read_bytes())
    (trial,), (other,) = sql(db, "select trial_id from outcomes order by trial_id limit 2")
    with sqlite3.connect(db) as con:
        con.execute("update outcomes set tick = tick - 1 where trial_id = ?", (trial,))
        con.execute(  # a game setting this version does not know
            "update trials set settings = json_set(settings, '$.future', 1) where id = ?", (other,)
        )
    out = tmp_path / "export"
    done = sartrust("export", "--db", f"sqlite:///{db}", "--out", str(out), "--quiet")
    assert done.returncode == 0, done.stderr
    notes = [
        f"exposures.csv has no rows of trial {trial}: its replay ended with an outcome at tick",
        f"exposures.csv has no rows of trial {other}: it cannot be replayed (",
    ]
    summary = json.loads(done.stdout)["notes"]
    codebook = (out / "codebook.md").read_text()
    for note, said in zip(notes, summary, strict=True):
        assert note in done.stderr and note in said and note in codebook
    rows = read(out / "exposures.csv")
    assert {str(trial), str(other)}.isdisjoint(r["trial"] for r in rows)
    kept = [
        r for r in read(drained.out / "exposures.csv") if r["trial"] not in (str(trial), str(other))
    ]
    assert rows == kept


def test_sartrust_fit_reads_the_exported_exposures_and_outcomes_as_they_are(drained):
    out = drained.out
    files = [str(out / "events.csv"), "--trials", str(out / "trials.csv")]
    files += ["--trust", str(out / "trust.csv"), "--model", "trust-dynamics"]
    plain = sartrust("fit", *files)
    drained_fit = sartrust("fit", *files, "--exposures", str(out / "exposures.csv"))
    for done in (plain, drained_fit):
        assert done.returncode == 0, done.stderr
        assert "left out" in done.stderr  # the main games without a probe
    without, with_ = json.loads(plain.stdout), json.loads(drained_fit.stdout)
    # the idle drain is a parameter of the fit only with the exposures
    assert "drain" not in without["identified"]
    assert "drain" in with_["identified"]
    assert with_["trials_left_out"] == without["trials_left_out"]
    assert with_["loglik"] != without["loglik"]
    # and with the exported outcomes: the fit reads what the map showed too
    seen = sartrust("fit", *files, "--exposures", str(out / "exposures.csv"),
                    "--outcomes", str(out / "outcomes.csv"))  # fmt: skip
    assert seen.returncode == 0, seen.stderr
    fitted = json.loads(seen.stdout)
    assert "drain" in fitted["identified"]
    assert fitted["loglik"] != with_["loglik"]


def _practice_grounding(drained: Drained, idle: bool, uncut: bool = False) -> dict[str, dict]:
    """Each participant's grounding fitted again here on their practice logs as the server
    reads them, with (`idle`) the practice games' exposures of the export, or without; with
    `uncut` the practice games' exposures replayed here without a cut at the window ends."""
    from dataclasses import replace

    from app.data.db import make_engine, session_factory
    from app.study.grounding import ground
    from app.study.practice import practice_logs

    protocol = load_protocol(drained.out / "protocol.yaml")
    exposures: dict[str, list[Exposure]] = defaultdict(list)
    for x in read(drained.out / "exposures.csv"):
        exposures[x["trial"]].append(Exposure(float(x["time"]), x["robot"], float(x["seconds"])))
    name = {  # the export's practice game -> the practice log's trial name
        (t["participant"], f"practice{t['index']}"): t["trial"]
        for t in read(drained.out / "trials.csv")
        if t["phase"] == "practice"
    }
    if uncut:
        for trial in name.values():
            exposures[trial] = [
                Exposure(t, r, x) for _, t, r, x in replayed_here(drained.db, int(trial))
            ]
    engine = make_engine(f"sqlite:///{drained.db}")
    out = {}
    try:
        with session_factory(engine)() as s:
            for pid, code, reported in sql(
                drained.db, "select id, code, reported_trust from study_participants"
            ):
                logs = practice_logs(s, pid)
                if idle:
                    logs = [
                        replace(g, exposures=tuple(exposures[name[(code, g.trial)]])) for g in logs
                    ]
                out[code] = ground(logs, json.loads(reported), protocol.trust).to_dict()
    finally:
        engine.dispose()
    return out


@pytest.mark.parametrize("study", ["drained", "drained_split"])
def test_the_practice_grounding_fits_the_drain_on_the_practice_games_idle_time(request, study):
    """The server's grounding replayed each practice game for its idle time: its stored fit is
    the one on the practice logs with the export's exposures, not the one without them — with
    10 s windows and with 1.5 s windows, where the replay cuts each stretch at the fit's window
    ends as the live controller cuts a main game's (and the export the practice game's, at the
    grounding's `idle_window`); uncut, the 1.5 s fit is visibly another."""
    drained = request.getfixturevalue(study)
    stored = {
        code: json.loads(g)
        for code, g in sql(drained.db, "select code, grounding from study_participants")
    }
    assert all(g["idle_window"] == drained.window for g in stored.values())
    with_idle, without = _practice_grounding(drained, True), _practice_grounding(drained, False)
    assert set(stored) == set(with_idle) and len(stored) == 2
    for code, g in stored.items():
        fit, want, other = g["fit"], with_idle[code]["fit"], without[code]["fit"]
        assert fit is not None and want is not None and other is not None, g["reason"]
        # the drain is a parameter of the practice fit only with the idle time
        assert "drain" in fit["estimate"] and "drain" not in other["estimate"]
        assert set(fit["estimate"]) == set(want["estimate"])
        for k, v in want["estimate"].items():
            assert fit["estimate"][k] == pytest.approx(v, abs=1e-9), (code, k)
        assert fit["log_posterior"] == pytest.approx(want["log_posterior"], abs=1e-9)
        assert g["dynamics"] == with_idle[code]["dynamics"]
        assert g["dynamics"]["drain"] > 0
    # the cut: uncut exposures give the same fit with 10 s windows (their ends are whole
    # seconds), another with 1.5 s ones (measured: log posterior 0.010 apart for one of the
    # two participants; the other's practice had no stretch across a window end)
    uncut = _practice_grounding(drained, True, uncut=True)
    apart = max(
        abs(g["fit"]["log_posterior"] - uncut[code]["fit"]["log_posterior"])
        for code, g in stored.items()
    )
    if drained.window == 10.0:
        assert apart <= 1e-9
    else:
        assert apart > 1e-3, apart


def _exported_logs(out: Path) -> dict[str, TrialLog]:
    """Every game of the export as the offline filter reads it: its relational events, the
    outcomes its game events show, and its idle exposures."""
    events, outcomes, exposures = defaultdict(list), defaultdict(list), defaultdict(list)
    for e in read(out / "events.csv"):
        events[e["trial"]].append(
            RelationalEvent(
                float(e["time"]), e["sender"], e["receiver"], e["type"], float(e["weight"])
            )
        )
    game_events = defaultdict(list)
    for g in read(out / "game_events.csv"):
        game_events[g["trial"]].append(
            (float(g["time"]), g["kind"], g["actor"] or None, json.loads(g["data"]))
        )
    for o in read(out / "outcomes.csv"):
        outcomes[o["trial"]].append(Outcome(float(o["time"]), o["robot"], o["kind"]))
    # outcomes.csv is what the exported game events show
    assert {t: seen_outcomes(e, ROBOTS) for t, e in game_events.items()} == {
        t: outcomes.get(t, []) for t in game_events
    }
    assert sum(map(len, outcomes.values())) > 20
    for x in read(out / "exposures.csv"):
        exposures[x["trial"]].append(Exposure(float(x["time"]), x["robot"], float(x["seconds"])))
    return {
        t["trial"]: TrialLog(
            t["trial"],
            float(t["start"]),
            float(t["end"]),
            tuple(events[t["trial"]]),
            tuple(outcomes[t["trial"]]),
            tuple(exposures[t["trial"]]),
        )
        for t in read(out / "trials.csv")
    }


def _offline(drained: Drained, logs: dict[str, TrialLog]) -> dict[tuple[str, int, str], Any]:
    """The offline filter over each participant's condition, its trials in order (carried
    over), from the participant's grounding and the trust reported after practice."""
    grounding = {
        code: (json.loads(g), json.loads(r))
        for code, g, r in sql(
            drained.db, "select code, grounding, reported_trust from study_participants"
        )
    }
    by: dict[tuple[str, str], list[tuple[int, str]]] = defaultdict(list)
    for t in read(drained.out / "trials.csv"):
        if t["phase"] == "main":
            by[(t["participant"], t["condition"])].append((int(t["index"]), t["trial"]))
    # the real time between trials (the live controller's gap) from the exported timestamps:
    # a trial's created_at minus the previous trial's ended_at, or the last practice's
    rows = {t["trial"]: t for t in read(drained.out / "trials.csv")}
    practice_end: dict[str, datetime] = {}
    for t in sorted(rows.values(), key=lambda t: int(t["index"] or 0)):
        if t["phase"] == "practice" and t["ended_at"]:
            practice_end[t["participant"]] = datetime.fromisoformat(t["ended_at"])
    results: dict[tuple[str, int, str], Any] = {}
    for (code, _), trials in by.items():
        g, reported = grounding[code]
        params = DynamicsParams.from_dict(g["dynamics"])
        assert params.drain > 0  # the live controller watched the views
        filt = DynamicsFilter(params, ROBOTS, memory=drained.memory, carry_over=drained.carry_over)
        for k, (_, trial) in enumerate(sorted(trials)):
            log = logs[trial]
            first = k == 0 or not drained.carry_over
            since = (
                practice_end[code]
                if first
                else datetime.fromisoformat(rows[sorted(trials)[k - 1][1]]["ended_at"])
            )
            gap = (datetime.fromisoformat(rows[trial]["created_at"]) - since).total_seconds()
            assert gap > 0
            filt.start_trial(trial, log.start, reported if first else None, gap)

            def keep(_t, res, trial=trial):
                results.update({(trial, r.window, r.robot): r for r in res})

            run_trial(filt, log, drained.window, keep)
    return results


@pytest.mark.parametrize("study", ["drained", "drained_split"])
def test_live_windows_equal_the_offline_filter_on_the_export_with_its_exposures(request, study):
    """Live = offline with the idle drain: every window the live filter stored (its view fed to
    the watch tick by tick) is the offline filter's on the exported events, the outcomes of the
    exported game events and the exported exposures, to 1e-12 — with 10 s windows, and with
    1.5 s windows, whose ends split a second's stretch (0.23 apart before the export cut them)."""
    drained = request.getfixturevalue(study)
    logs = _exported_logs(drained.out)
    offline = _offline(drained, logs)
    windows = read(drained.out / "windows.csv")
    assert len(windows) == len(offline) > 20
    worst = 0.0
    for w in windows:
        r = offline[(w["trial"], int(w["window"]), w["robot"])]
        post = np.array([float(w[f"p{i}"]) for i in range(11)])
        worst = max(worst, float(np.max(np.abs(post - r.posterior11))))
        worst = max(worst, abs(float(w["level"]) - r.trust_level))
        assert float(w["t_end"]) == pytest.approx(r.end, abs=1e-9)
    assert worst <= TOL
    # the exposures carry the drain: without them the offline posteriors are not the live ones
    bare = {t: TrialLog(x.trial, x.start, x.end, x.events, x.outcomes) for t, x in logs.items()}
    other = _offline(drained, bare)
    moved = max(
        abs(float(w["level"]) - other[(w["trial"], int(w["window"]), w["robot"])].trust_level)
        for w in windows
    )
    assert moved > 1e-3


def _narrow(out: Path, trials: set[str], folder: Path) -> None:
    """The export's per-trial files narrowed to `trials`, every column kept, as an analyst
    does with pandas (docs/data.md, "Loading the export")."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("events", "trials", "outcomes", "exposures"):
        with open(out / f"{name}.csv", newline="") as f:
            reader = csv.DictReader(f)
            rows = [r for r in reader if r["trial"] in trials]
            header = reader.fieldnames
        assert header is not None
        with open(folder / f"{name}.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, header, lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)


def _fitted_params(out: Path, code: str) -> DynamicsParams:
    """A participant's trust-dynamics parameters from the export's fits.csv (its `theta`)."""
    rows = [r for r in read(out / "fits.csv") if r["participant"] == code]
    assert rows and all(r["model"] == "trust-dynamics" for r in rows)
    return DynamicsParams.from_flat(
        {r["statistic"]: float(r["theta"]) if r["theta"] else None for r in rows}
    )


def _infer_on_the_export(
    drained: Drained, folder: Path, gaps: bool, options: tuple[str, ...] = ()
) -> dict[tuple[str, str], list]:
    """`sartrust infer --model trust-dynamics` run as an analyst runs it on the export: per
    participant and condition, the condition's main games narrowed out of the export's files
    (trials.csv with its created_at/ended_at; with `gaps` False those two columns dropped),
    the report after practice from trust.csv, given at the last practice game's ended_at
    (--reported-at), and the participant's grounded parameters from fits.csv; `options` added
    to the command line. ``{(trial, robot): rows}``."""
    trials = read(drained.out / "trials.csv")
    trust = read(drained.out / "trust.csv")
    stored = {
        code: (json.loads(g), json.loads(r))
        for code, g, r in sql(
            drained.db, "select code, grounding, reported_trust from study_participants"
        )
    }
    got: dict[tuple[str, str], list] = defaultdict(list)
    for code, (grounding, reported) in stored.items():
        practice = sorted(
            (t for t in trials if t["participant"] == code and t["phase"] == "practice"),
            key=lambda t: int(t["index"]),
        )
        last = practice[-1]
        report = {r["receiver"]: float(r["trust"]) for r in trust if r["trial"] == last["trial"]}
        assert report == reported  # the report the live filter started from
        for condition in sorted(
            {t["condition"] for t in trials if t["participant"] == code} - {""}
        ):
            main = sorted(
                (t for t in trials if t["participant"] == code and t["condition"] == condition),
                key=lambda t: int(t["index"]),
            )
            here = folder / f"{code}-{condition}"
            _narrow(drained.out, {t["trial"] for t in main}, here)
            if not gaps:  # an older export, or a user's own trials file
                rows = read(here / "trials.csv")
                with open(here / "trials.csv", "w", newline="") as f:
                    writer = csv.writer(f, lineterminator="\n")
                    writer.writerow(["trial", "start", "end"])
                    writer.writerows([r["trial"], r["start"], r["end"]] for r in rows)
            (here / "reported.csv").write_text(
                "receiver,trust\n" + "".join(f"{k},{v!r}\n" for k, v in sorted(report.items()))
            )
            # the participant's grounded parameters, as fits.csv gives them
            params = _fitted_params(drained.out, code)
            assert params.to_dict() == DynamicsParams.from_dict(grounding["dynamics"]).to_dict()
            (here / "params.json").write_text(json.dumps({"params": params.to_dict()}))
            reported_at = ["--reported-at", last["ended_at"]] if gaps else []
            done = sartrust(
                "infer", str(here / "events.csv"), "--trials", str(here / "trials.csv"),
                "--theta", str(here / "params.json"), "--model", "trust-dynamics",
                "--trust", str(here / "reported.csv"), *reported_at,
                "--outcomes", str(here / "outcomes.csv"),
                "--exposures", str(here / "exposures.csv"),
                "--window", repr(drained.window), "--memory", repr(drained.memory), *options,
            )  # fmt: skip
            assert done.returncode == 0, done.stderr
            with open(here / "out.csv", "w") as f:
                f.write(done.stdout)
            for r in read(here / "out.csv"):
                got[(r["trial"], r["robot"])].append(r)
    return got


@pytest.mark.parametrize("study", ["drained", "drained_split"])
def test_sartrust_infer_on_the_export_reproduces_the_stored_posteriors(request, tmp_path, study):
    """The analyst's path: `sartrust infer` on the export's files, a condition at a time, gives
    every posterior the live study stored (its trust_windows rows) to 1e-12 — the time between
    trials read from trials.csv's created_at/ended_at, as the live controller took it (in a
    simulated study a fraction of a second to a few seconds). Without those columns (gap 0)
    the posteriors are visibly not the live ones."""
    drained = request.getfixturevalue(study)
    assert drained.carry_over  # the condition's trials are one filter run, as infer runs them
    stored = _stored_windows(drained)
    timed = _infer_on_the_export(drained, tmp_path / "timed", gaps=True)
    assert _worst(stored, timed) <= TOL
    untimed = _infer_on_the_export(drained, tmp_path / "untimed", gaps=False)
    moved = max(
        float(np.max(np.abs(np.array([float(r[f"p{i}"]) for i in range(11)]) - np.array(w[2]))))
        for key, windows in stored.items()
        for w, r in zip(windows, untimed[key], strict=True)
    )
    assert moved > 1e-3, moved  # measured: 0.0054 (10 s windows), 0.012 (1.5 s windows)


def _stored_windows(drained: Drained) -> dict[tuple[str, str], list]:
    stored: dict[tuple[str, str], list] = defaultdict(list)
    for trial, window, t_end, robot, post, level in sql(
        drained.db,
        "select trial_id, window, t_end, robot, posterior, level from trust_windows"
        " order by trial_id, window, robot",
    ):
        stored[(str(trial), robot)].append((window, t_end, json.loads(post), level))
    return stored


def _worst(
    stored: dict[tuple[str, str], list], got: dict[tuple[str, str], list], least: int = 8
) -> float:
    """The largest difference of a posterior mass or level between `got` and the stored rows."""
    assert set(got) == set(stored) and len(stored) >= least
    worst = 0.0
    for key, windows in stored.items():
        rows = got[key]
        assert len(rows) == len(windows) > 0, key
        for (_, t_end, post, level), r in zip(windows, rows, strict=True):
            assert float(r["time"]) == pytest.approx(t_end, abs=1e-9)
            p = np.array([float(r[f"p{i}"]) for i in range(11)])
            worst = max(worst, float(np.max(np.abs(p - np.array(post)))))
            worst = max(worst, abs(float(r["trust_level"]) - level))
    return worst


def test_sartrust_infer_no_carry_over_reproduces_a_fresh_start_study(drained_fresh, tmp_path):
    """A protocol with ``carry_over: false`` starts each main game fresh from the report after
    practice, relaxed over the time since it: `sartrust infer --model trust-dynamics
    --no-carry-over` on the export gives every stored posterior to 1e-12; the default
    (carry-over, the condition's games one filter run) visibly does not."""
    drained = drained_fresh
    assert not drained.carry_over
    stored = _stored_windows(drained)
    fresh = _infer_on_the_export(drained, tmp_path / "fresh", True, ("--no-carry-over",))
    assert _worst(stored, fresh) <= TOL
    carried = _infer_on_the_export(drained, tmp_path / "carried", True)
    moved = _worst(stored, carried)
    assert moved > 1e-3, moved  # measured: 0.198 (fresh: 0.0 exactly)


@pytest.mark.parametrize("study", ["drained", "drained_fresh"])
def test_the_docs_pandas_cut_of_a_condition_reproduces_its_stored_posteriors(
    request, tmp_path, monkeypatch, study
):
    """docs/data.md's pandas snippet, run on the export as it is, writes one participant's
    condition as `sartrust infer` reads it; infer on those files (the command in the
    snippet's comment, --no-carry-over for a carry_over: false study) gives every posterior
    the live study stored for those games to 1e-12."""
    import re

    drained = request.getfixturevalue(study)
    doc = (Path(__file__).parents[2] / "docs" / "data.md").read_text()
    (code,) = [b for b in re.findall(r"```python\n(.*?)```", doc, flags=re.S) if "def load" in b]
    code = code.replace('Path("pilot-export")', f"Path({str(drained.out)!r})")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(code, "docs/data.md", "exec"), scope)
    options = () if drained.carry_over else ("--no-carry-over",)

    def here(name: str) -> str:
        return str(tmp_path / f"condition-{name}")

    done = sartrust(
        "infer", here("events.csv"), "--trials", here("trials.csv"),
        "--model", "trust-dynamics", "--theta", here("params.json"),
        "--trust", here("report.csv"), "--reported-at", scope["reported_at"],
        "--outcomes", here("outcomes.csv"), "--exposures", here("exposures.csv"),
        "--window", repr(drained.window), "--memory", repr(drained.memory), *options,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    got: dict[tuple[str, str], list] = defaultdict(list)
    for r in csv.DictReader(done.stdout.splitlines()):
        got[(r["trial"], r["robot"])].append(r)
    games = {str(t) for t in scope["games"]}
    stored = {k: v for k, v in _stored_windows(drained).items() if k[0] in games}
    assert len(stored) >= 4
    assert _worst(stored, got, least=4) <= TOL


def test_fits_csv_holds_the_trust_dynamics_grounding_as_the_study_stored_it(drained):
    """fits.csv of a trust-dynamics study: one row per parameter of the model per participant,
    the value the filter used (the grounding's `dynamics`), and the practice fit's estimate,
    standard error, identified and source, exactly as the stored grounding has them."""
    from app.trust.dynamics import PARAMETER_NAMES

    rows = read(drained.out / "fits.csv")
    assert list(rows[0])[-4:] == ["model", "identified", "fit_source", "not_identified"]
    stored = {
        code: json.loads(g)
        for code, g in sql(drained.db, "select code, grounding from study_participants")
    }
    number = lambda x: float(x) if x != "" else None  # noqa: E731
    flag = {"true": True, "false": False, "": None}
    fitted = identified = 0
    for code, g in stored.items():
        mine = [r for r in rows if r["participant"] == code]
        assert [r["statistic"] for r in mine] == list(PARAMETER_NAMES)
        used = DynamicsParams.from_dict(g["dynamics"]).flat()
        fit = g["fit"]
        assert fit is not None, g["reason"]
        for r in mine:
            name = r["statistic"]
            assert (r["model"], r["source"], r["reason"]) == (
                "trust-dynamics",
                g["source"],
                g["reason"],
            )
            assert number(r["theta"]) == used[name], (code, name)
            assert number(r["fit_theta"]) == fit["estimate"].get(name), (code, name)
            assert number(r["fit_se"]) == fit["se"].get(name), (code, name)
            assert flag[r["identified"]] == fit["identified"].get(name), (code, name)
            assert (r["fit_source"] or None) == fit["source"].get(name), (code, name)
            assert (r["not_identified"] or None) == fit["not_identified"].get(name), (code, name)
            assert number(r["loglik"]) == fit["loglik"]
            assert flag[r["converged"]] == fit["converged"]
            fitted += r["fit_source"] == "fit"
            identified += r["identified"] == "true"
        # the parameters the filter used come back from the file
        assert (
            DynamicsParams.from_flat({r["statistic"]: number(r["theta"]) for r in mine}).to_dict()
            == DynamicsParams.from_dict(g["dynamics"]).to_dict()
        )
    # the protocol fits the baselines, trust and drain: some from the fit, with an SE
    assert fitted >= 2 and identified >= 1
    assert any(r["fit_se"] for r in rows)
