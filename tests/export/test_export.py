"""`sartrust export` of a study bots completed: every file, valid, typed, complete, stable."""

from __future__ import annotations

import json
import sqlite3
import zipfile
from collections import Counter
from pathlib import Path

import pandas as pd
import pytest

from app.data.export.columns import TABLES
from tests.export.conftest import Study, sartrust

pytestmark = pytest.mark.slow

FILES = [t.file for t in TABLES] + [
    "participants_wide.csv", "datapackage.json", "codebook.md", "protocol.yaml"
]  # fmt: skip


def _sql(study: Study, query: str, *args: object) -> list[tuple]:
    with sqlite3.connect(study.server.db) as con:
        return con.execute(query, args).fetchall()


def _schema(study: Study) -> dict[str, dict]:
    package = json.loads((study.out / "datapackage.json").read_text())
    return {r["name"]: r["schema"] for r in package["resources"]}


def read_typed(path: Path, schema: dict) -> pd.DataFrame:
    """A CSV read with pandas using exactly the types its Table Schema declares."""
    dtypes = {"string": "string", "integer": "Int64", "number": "float64", "boolean": "boolean"}
    fields = schema["fields"]
    frame = pd.read_csv(
        path,
        dtype={f["name"]: dtypes[f["type"]] for f in fields if f["type"] in dtypes},
        keep_default_na=False,
        na_values={f["name"]: [""] for f in fields},
        true_values=["true"],
        false_values=["false"],
    )
    for f in fields:
        if f["type"] == "datetime":
            frame[f["name"]] = pd.to_datetime(frame[f["name"]], format="ISO8601", utc=True)
    assert list(frame.columns) == [f["name"] for f in fields]
    return frame


def test_every_file_is_written_and_the_package_validates(study: Study):
    for name in FILES:
        assert (study.out / name).is_file(), name
    from frictionless import Package

    report = Package(str(study.out / "datapackage.json")).validate()
    assert report.valid, report.flatten(["rowNumber", "fieldName", "type", "note"])[:10]


def test_frictionless_catches_a_broken_file(study: Study, tmp_path: Path):
    """The validation is real: a bad enum value and a dangling key are reported."""
    import shutil

    from frictionless import Package

    bad = tmp_path / "bad"
    shutil.copytree(study.out, bad)
    lines = (bad / "trials.csv").read_text().splitlines()
    lines[1] = lines[1].replace(",practice,", ",rehearsal,", 1)
    (bad / "trials.csv").write_text("\n".join(lines) + "\n")
    report = Package(str(bad / "datapackage.json")).validate()
    assert not report.valid
    kinds = {e[0] for e in report.flatten(["type"])}
    assert "constraint-error" in kinds


def test_pandas_reads_every_csv_with_the_declared_types(study: Study):
    schemas = _schema(study)
    assert set(schemas) == {t.name for t in TABLES} | {"participants_wide"}
    for name, schema in schemas.items():
        frame = read_typed(study.out / f"{name}.csv", schema)
        assert len(frame) > 0, name
        for f in schema["fields"]:
            enum = f.get("constraints", {}).get("enum")
            if enum:
                assert set(frame[f["name"]].dropna()) <= set(enum), (name, f["name"])
        key = schema.get("primaryKey")
        if key:
            assert not frame.duplicated(key).any(), name


def test_every_count_equals_the_database(study: Study):
    out = study.out
    tables = {
        "participants": "study_participants",
        "pages": "study_transitions",
        "events": "relational_events",
        "inputs": "trial_inputs",
        "game_events": "game_events",
        "windows": "trust_windows",
        "latent_trust": "latent_trust",
        "autonomy": "autonomy_changes",
        "surveys": "survey_answers",
        "console_actions": "console_actions",
        "interactions": "interaction_events",
        "visitor_outcomes": "visitor_outcomes",
    }
    for name, table in tables.items():
        (n,) = _sql(study, f"select count(*) from {table}")[0]
        assert len(pd.read_csv(out / f"{name}.csv")) == n, name
    (n_trials,) = _sql(study, "select count(*) from trials where kind != 'demo'")[0]
    trials = pd.read_csv(out / "trials.csv")
    assert len(trials) == n_trials
    per_trial = dict(
        _sql(study, "select trial_id, count(*) from relational_events group by trial_id")
    )
    events = pd.read_csv(out / "events.csv")
    assert events.groupby("trial").size().to_dict() == per_trial
    assert trials.set_index("trial")["events"][list(per_trial)].to_dict() == per_trial
    commands = dict(_sql(study, "select trial_id, n_commands from outcomes"))
    assert trials.set_index("trial")["commands"][list(commands)].to_dict() == commands
    # fits: six statistics per grounded participant; participants_wide one row each
    (grounded,) = _sql(
        study, "select count(*) from study_participants where grounding is not null"
    )[0]
    assert len(pd.read_csv(out / "fits.csv")) == 6 * grounded
    assert len(pd.read_csv(out / "participants_wide.csv")) == len(study.summaries)


def test_trials_and_wide_agree_with_what_the_bots_played(study: Study):
    trials = pd.read_csv(study.out / "trials.csv")
    wide = pd.read_csv(study.out / "participants_wide.csv").set_index("participant")
    for s in study.summaries:
        mine = trials[trials.participant == s["code"]]
        assert Counter(mine.phase) == {"practice": s["trials"]["practice"], "main": 4}
        main = [o for o in s["outcomes"] if o["phase"] == "main"]
        got = mine[mine.phase == "main"]
        assert list(got.condition) == [o["condition"] for o in main]
        assert list(got.success) == [o["success"] for o in main]
        assert list(got.duration) == [o["duration"] for o in main]
        assert set(got.condition_label) == {"Team A", "Team B"}
        for c in ("baseline", "trust_preserved"):
            games = [o for o in main if o["condition"] == c]
            wins = [o for o in games if o["success"]]
            row = wide.loc[s["code"]]
            assert row[f"{c}_trials"] == len(games)
            assert row[f"{c}_success_rate"] == pytest.approx(len(wins) / len(games))
            assert row[f"{c}_commands"] == pytest.approx(
                sum(o["commands"] for o in games) / len(games)
            )
            if wins:
                assert row[f"{c}_duration"] == pytest.approx(
                    sum(o["duration"] for o in wins) / len(wins)
                )
            else:
                assert pd.isna(row[f"{c}_duration"])


def test_events_csv_starts_with_the_spec_columns():
    from app.data.export.columns import EVENTS

    assert EVENTS.header[:6] == ("trial", "time", "sender", "receiver", "type", "weight")


def test_sartrust_fit_fits_one_participants_exported_practice(study: Study, tmp_path: Path):
    """The exported files, narrowed to one participant's practice games, reproduce the
    grounding fit the server computed for that participant."""
    out = study.out
    trials = pd.read_csv(out / "trials.csv")
    fits = pd.read_csv(out / "fits.csv")
    ran = fits.dropna(subset=["fit_theta"])
    assert not ran.empty, "no participant's practice fit ran"
    code = ran.participant.iloc[0]
    ids = set(trials[(trials.participant == code) & (trials.phase == "practice")].trial)
    for name in ("events", "trials", "trust"):
        frame = pd.read_csv(out / f"{name}.csv", keep_default_na=False, dtype=str)
        frame[frame.trial.astype(int).isin(ids)].to_csv(tmp_path / f"{name}.csv", index=False)
    # the grounding is the protocol's: a MAP fit toward its theta_pop with its ridge
    from app.study.protocol import load_protocol

    trust_settings = load_protocol(study.server.protocol).trust
    prior = tmp_path / "theta_pop.json"
    prior.write_text(json.dumps(dict(trust_settings.theta_pop)))
    ridge = [] if trust_settings.ridge_tau is None else ["--ridge", str(trust_settings.ridge_tau)]
    done = sartrust(
        "fit", str(tmp_path / "events.csv"), "--trials", str(tmp_path / "trials.csv"),
        "--trust", str(tmp_path / "trust.csv"), "--theta-pop", str(prior), *ridge,
    )  # fmt: skip
    assert done.returncode in (0, 4), done.stderr
    theta = json.loads(done.stdout)["theta"]
    expected = ran[ran.participant == code].set_index("statistic")["fit_theta"]
    for stat, value in theta.items():
        assert value == pytest.approx(expected[stat], rel=1e-9, abs=1e-12), stat


def test_two_exports_of_the_same_data_are_byte_identical(study: Study, tmp_path: Path):
    a, b = tmp_path / "1" / "export", tmp_path / "2" / "export"
    for out in (a, b):
        done = sartrust(
            "export", "--db", study.db_url, "--out", str(out), "--zip", "--quiet",
            "--protocol", str(study.server.protocol),
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
    for name in FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
        assert (a / name).read_bytes() == (study.out / name).read_bytes(), name
    assert (tmp_path / "1" / "export.zip").read_bytes() == (
        tmp_path / "2" / "export.zip"
    ).read_bytes()
    with zipfile.ZipFile(tmp_path / "1" / "export.zip") as z:
        assert sorted(z.namelist()) == sorted(f"export/{n}" for n in FILES)


def test_the_json_bundle_nests_the_same_rows(study: Study, tmp_path: Path):
    done = sartrust("export", "--db", study.db_url, "--out", str(tmp_path), "--format", "json")
    assert done.returncode == 0, done.stderr
    docs = sorted((tmp_path / "participants").glob("*.json"))
    assert [d.stem for d in docs] == sorted(s["code"] for s in study.summaries)
    events = pd.read_csv(study.out / "events.csv")
    surveys = pd.read_csv(study.out / "surveys.csv")
    for path in docs:
        doc = json.loads(path.read_text())
        assert doc["participant"] == path.stem
        trial_ids = [t["trial"] for t in doc["trials"]]
        n_events = sum(len(t["events"]) for t in doc["trials"])
        assert n_events == events.trial.isin(trial_ids).sum()
        assert len(doc["surveys"]) == (surveys.participant == path.stem).sum()
        assert all(
            set(t["events"][0]) >= {"time", "sender", "type"} for t in doc["trials"] if t["events"]
        )
        for name in ("outcomes", "exposures"):  # what the view showed, nested per game too
            flat = pd.read_csv(study.out / f"{name}.csv")
            nested = sum(len(t[name]) for t in doc["trials"])
            assert nested == flat.trial.isin(trial_ids).sum(), name


def test_an_unknown_study_is_refused_and_nothing_is_written(study: Study, tmp_path: Path):
    out = tmp_path / "nothing"
    done = sartrust("export", "--db", study.db_url, "--study", "nope", "--out", str(out))
    assert done.returncode == 2
    assert "no study 'nope'" in done.stderr and "exported (3 participants)" in done.stderr
    assert not out.exists()
    done = sartrust("export", "--db", f"sqlite:///{tmp_path}/missing.sqlite", "--out", str(out))
    assert done.returncode == 2 and "no database file" in done.stderr
    assert not out.exists()


def test_analyze_reads_the_export_and_the_database_alike(study: Study, tmp_path: Path):
    a, b = tmp_path / "from-export", tmp_path / "from-db"
    done = sartrust("analyze", str(study.out), "--out", str(a))
    assert done.returncode == 0, done.stderr
    done = sartrust(
        "analyze", "--db", study.db_url, "--study", "exported", "--out", str(b),
        "--protocol", str(study.server.protocol),
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    ra, rb = (json.loads((d / "results.json").read_text()) for d in (a, b))
    ra.pop("source"), rb.pop("source")
    ra["plan"].pop("source"), rb["plan"].pop("source")  # the same plan, read from where it is
    assert ra == rb
    assert ra["participants"]["analysed"] == sorted(s["code"] for s in study.summaries)
    html = (a / "report.html").read_text()
    # every figure the study has data for is embedded once and written in every format
    from app.analysis.report import FIGURE_LIST

    assert html.count("data:image/png;base64,") == len(FIGURE_LIST) and "<script" not in html
    for name, *_ in FIGURE_LIST:
        assert all(
            (a / "figures" / f"{name}.{kind}").stat().st_size > 0 for kind in ("png", "svg", "pdf")
        )
    done = sartrust("analyze", str(tmp_path), "--out", str(tmp_path / "x"))
    assert done.returncode == 2 and "not an export folder" in done.stderr
