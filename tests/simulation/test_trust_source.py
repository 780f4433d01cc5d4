"""`--trust-source`: trust-preserved SA driven by the filter, the latent trust or a constant."""

from __future__ import annotations

import asyncio
import json
import sqlite3
from pathlib import Path

import pytest

from app.autonomy.strategies import clip
from app.data.db import upgrade
from app.participants import SyntheticParticipant
from app.simulation.study import (
    SyntheticPerson,
    headless_manager,
    parse_trust_source,
    simulate_study,
    take_part,
)
from app.study.protocol import load_protocol
from app.study.service import StudyService

from .test_simulate import SHORT, rows, sartrust


@pytest.fixture
def short(tmp_path: Path) -> Path:
    path = tmp_path / "short.yaml"
    path.write_text(SHORT)
    return path


class Logged(SyntheticPerson):
    """Remembers the latent trust each main game started with."""

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.starts: list[tuple[str | None, dict[str, float]]] = []

    async def play(self, manager, token, condition) -> None:
        await super().play(manager, token, condition)
        self.starts.append((condition, dict(self._start)))


def one(protocol, url: str, source: dict | None, seed: int = 77) -> Logged:
    person = Logged(SyntheticParticipant(seed, protocol.participants), 10.0, 30.0)

    async def go() -> None:
        manager = headless_manager(protocol, url)
        await manager.start()
        try:
            service = StudyService(protocol, manager)
            service.trials.trust_source = source
            await take_part(service, person, {}, seed=5)
        finally:
            await manager.stop()

    upgrade(url)
    asyncio.run(go())
    return person


def windows(db: Path, strategy: str) -> list[tuple]:
    return rows(
        db,
        "select w.trial_id, w.robot, w.window, w.level, w.data, l.trust_end from trust_windows w "
        "join study_trials st on st.trial_id = w.trial_id "
        "left join latent_trust l on l.trial_id = w.trial_id and l.robot = w.robot "
        f"and l.window = w.window where st.strategy = '{strategy}' order by w.id",
    )


def starts(db: Path) -> list[tuple]:
    return rows(
        db,
        "select st.condition, a.robot, a.level, a.repair from autonomy_changes a join study_trials st"
        " on st.trial_id = a.trial_id where a.source = 'initial' and st.phase = 'main' order by a.id",
    )


def test_the_latent_source_drives_trust_preserved_sa_from_the_participants_own_trust(
    tmp_path, short
):
    protocol = load_protocol(short)
    db = tmp_path / "latent.sqlite"
    person = one(protocol, f"sqlite:///{db}", {"kind": "latent"})
    tp = windows(db, "trust_preserved")
    assert tp
    for _, _, _, level, data, latent_end in tp:
        data = json.loads(data)
        # the strategy acted on the latent trust at the window's end, the filter still ran
        assert data["strategy_level"] == latent_end
        assert data["autonomy"] == clip(latent_end)
        assert level != data["strategy_level"]
    # each trust-preserved game starts at the latent trust it starts with
    main = [(c, s) for c, s in person.starts if c == "trust_preserved"]
    initial = [(r, lv) for c, r, lv, _ in starts(db) if c == "trust_preserved"]
    assert len(initial) == 2 * len(main)
    for (_, start), pair in zip(main, zip(initial[::2], initial[1::2], strict=True), strict=True):
        assert dict(pair) == {r: clip(g) for r, g in start.items()}
    for _, _, _, _, data, _ in windows(db, "baseline"):  # baseline games are untouched
        assert "strategy_level" not in json.loads(data)
    assert rows(db, "select count(*) from trust_windows")[0][0] > 0


def test_the_constant_source_keeps_the_reported_trust_and_repairs_only_at_start_up(tmp_path, short):
    protocol = load_protocol(short)
    db = tmp_path / "constant.sqlite"
    one(protocol, f"sqlite:///{db}", parse_trust_source("constant"))
    (reported,) = rows(db, "select reported_trust from study_participants")
    reported = json.loads(reported[0])
    tp = windows(db, "trust_preserved")
    assert tp
    for _, robot, _, _, data, _ in tp:
        data = json.loads(data)
        assert data["strategy_level"] == reported[robot]
        assert data["autonomy"] == clip(reported[robot])
        assert data["inflection"] is False and data["derivative"] == 0.0
        # revolutionary only in the start-up windows of the condition's first game
        assert (data["period"] == "revolutionary") == (data["condition_window"] <= 3)
    for _, robot, level, _ in starts(db):
        assert level == clip(reported[robot])
    db2 = tmp_path / "half.sqlite"
    one(protocol, f"sqlite:///{db2}", parse_trust_source("constant:0.5"))
    assert {json.loads(d)["autonomy"] for *_, d, _ in windows(db2, "trust_preserved")} == {0.5}


@pytest.mark.slow
def test_a_trust_source_is_parsed_and_a_bad_one_refused(tmp_path, short):
    assert parse_trust_source("filter") is None
    assert parse_trust_source("latent") == {"kind": "latent"}
    assert parse_trust_source("constant") == {"kind": "constant", "value": None}
    assert parse_trust_source("constant:0.25") == {"kind": "constant", "value": 0.25}
    for bad in ("oracle", "constant:2", "constant:x", "latent:1", "filter:0"):
        with pytest.raises(ValueError, match="trust source"):
            parse_trust_source(bad)
    db = tmp_path / "bad.sqlite"
    out = tmp_path / "p"
    for args in (
        ("simulate", "--db", f"sqlite:///{db}", "--quiet"),
        ("power", "--studies", "1", "--out", str(out)),
    ):
        done = sartrust(
            *args, "--participants", "2", "--protocol", str(short), "--trust-source", "oracle"
        )
        assert done.returncode == 2 and "--trust-source" in done.stderr, done.stderr
    assert not db.exists() and not out.exists()
    with pytest.raises(ValueError, match="trust source"):
        simulate_study(load_protocol(short), f"sqlite:///{db}", 1, trust_source="oracle")
    assert not db.exists()


@pytest.mark.slow
def test_the_same_seed_and_source_give_the_same_study(tmp_path, short):
    protocol = load_protocol(short)
    got = []
    for run in ("a", "b"):
        db = tmp_path / f"{run}.sqlite"
        simulate_study(protocol, f"sqlite:///{db}", 2, seed=3, trust_source="latent")
        got.append(rows(db, "select trial_id, robot, window, level, data from trust_windows"))
    assert got[0] == got[1]
    with sqlite3.connect(tmp_path / "a.sqlite") as con:
        assert con.execute("select count(*) from latent_trust").fetchone()[0] > 0
