"""`sartrust analyze` on a fixed data set written out here: every number equals scipy's."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from app.analysis import stats as analysis_stats
from app.cli import main
from app.data.export.columns import TABLES
from app.data.export.writers import datapackage, write_csv, write_json

BY_NAME = {t.name: t for t in TABLES}

# (participant, condition) -> games as (success, duration, commands); fluency (easy, trust)
GAMES = {
    "p1": {"baseline": [(1, 200.0, 12), (0, 300.0, 20), (1, 180.0, 9)],
           "trust_preserved": [(1, 150.0, 8), (1, 170.0, 7), (1, 160.0, 10)]},
    "p2": {"baseline": [(0, 300.0, 25), (0, 300.0, 22), (1, 250.0, 18)],
           "trust_preserved": [(1, 210.0, 14), (0, 300.0, 19), (1, 190.0, 11)]},
    "p3": {"baseline": [(1, 220.0, 15), (1, 240.0, 13), (1, 230.0, 16)],
           "trust_preserved": [(1, 200.0, 12), (1, 205.0, 9), (0, 300.0, 17)]},
    "p4": {"baseline": [(0, 300.0, 30), (0, 300.0, 28), (0, 300.0, 26)],
           "trust_preserved": [(1, 260.0, 21), (0, 300.0, 24), (1, 240.0, 20)]},
    "p5": {"baseline": [(1, 190.0, 10), (0, 300.0, 14), (1, 210.0, 12)],
           "trust_preserved": [(1, 180.0, 9), (1, 175.0, 8), (1, 185.0, 10)]},
    "p6": {"baseline": [(1, 260.0, 17), (1, 270.0, 19), (0, 300.0, 23)],
           "trust_preserved": [(1, 230.0, 15), (1, 220.0, 13), (1, 240.0, 16)]},
}  # fmt: skip
FLUENCY = {  # participant -> condition -> (easy, trust)
    "p1": {"baseline": (5, 4), "trust_preserved": (7, 8)},
    "p2": {"baseline": (6, 5), "trust_preserved": (6, 7)},
    "p3": {"baseline": (4, 6), "trust_preserved": (8, 6)},
    "p4": {"baseline": (3, 2), "trust_preserved": (6, 5)},
    "p5": {"baseline": (7, 6), "trust_preserved": (9, 9)},
    "p6": {"baseline": (5, 5), "trust_preserved": (7, 8)},
}
PREFERENCE = {"p1": "trust_preserved", "p2": "trust_preserved", "p3": "baseline",
              "p4": "trust_preserved", "p5": "trust_preserved", "p6": "trust_preserved"}  # fmt: skip
LEFT_OUT = {"x1": "excluded", "x2": "active"}  # never analysed, always listed
FIRST = {"p1": "baseline", "p2": "trust_preserved", "p3": "baseline", "p4": "trust_preserved",
         "p5": "baseline", "p6": "trust_preserved"}  # fmt: skip  # counterbalanced orders
CONDITIONS = ("baseline", "trust_preserved")


def row(table: str, **values) -> tuple:
    header = BY_NAME[table].header
    unknown = set(values) - set(header)
    assert not unknown, unknown
    return tuple(values.get(c) for c in header)


def write_study(folder: Path, games=GAMES, fluency=FLUENCY, preference=PREFERENCE) -> None:
    """An export folder of the fixed data set (the export's own writers and schema)."""
    folder.mkdir(parents=True, exist_ok=True)
    tables: dict[str, list[tuple]] = {
        n: [] for n in ("participants", "trials", "surveys", "windows", "trust")
    }
    codes = sorted({*games, *LEFT_OUT})
    for code in codes:
        status = LEFT_OUT.get(code, "completed")
        tables["participants"].append(
            row("participants", participant=code, study="fixed", status=status,
                excluded=status == "excluded", withdrawn=False)
        )  # fmt: skip
    trial = 0
    answer = 0
    for code in codes:
        for c in CONDITIONS:
            for i, (ok, duration, commands) in enumerate(games.get(code, {}).get(c, []), start=1):
                trial += 1
                tables["trials"].append(
                    row("trials", trial=trial, start=0.0, end=duration, participant=code,
                        phase="main", condition=c, condition_label=f"Team {'AB'[CONDITIONS.index(c)]}",
                        index=i, block=0 if FIRST.get(code, "baseline") == c else 1,
                        status="ended", success=bool(ok), duration=duration,
                        commands=commands, replaced=False, invalid=False)
                )  # fmt: skip
                for k in (1, 2, 3):
                    tables["windows"].append(
                        row("windows", trial=trial, robot="R1", window=k, t_start=10.0 * (k - 1),
                            t_end=10.0 * k, mean=0.5 + 0.05 * k, autonomy=0.5, condition_window=3 * (i - 1) + k)
                    )  # fmt: skip
            for item, value in zip(
                ("easy", "trust"), fluency.get(code, {}).get(c, ()), strict=False
            ):
                answer += 1
                tables["surveys"].append(
                    row("surveys", participant=code, answer=answer, instrument="fluency",
                        condition=c, item=item, value=str(value), numeric=float(value))
                )  # fmt: skip
        if code in preference:
            answer += 1
            tables["surveys"].append(
                row("surveys", participant=code, answer=answer, instrument="preference",
                    item="preference", value=preference[code])
            )  # fmt: skip
    chosen = [BY_NAME[n] for n in tables]
    for t in chosen:
        write_csv(folder / t.file, t, tables[t.name])
    write_json(folder / "datapackage.json", datapackage(chosen, name="fixed", title="fixed"))


def analyze(tmp_path: Path, **kw) -> dict:
    data, out = tmp_path / "data", tmp_path / "report"
    write_study(data, **kw)
    assert main(["analyze", str(data), "--out", str(out)]) == 0
    text = (out / "results.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert (out / "report.html").stat().st_size > 10_000 and (out / "results.csv").is_file()
    for name in ("results.json", "results.csv", "report.html"):
        # where nothing can be computed, a line says why: no number prints as nan or inf
        written = (out / name).read_text().replace(str(data), "DATA")
        assert not re.search(r"\b(nan|inf|infinity)\b", written, re.IGNORECASE), name
    return json.loads(text)


def find(results: dict, measure: str, test: str) -> dict:
    (t,) = [t for t in results["tests"] if t["measure"] == measure and t["test"] == test]
    return t


def per_participant(measure: str, condition: str, codes=None) -> list[float | None]:
    codes = sorted(GAMES) if codes is None else codes
    out = []
    for code in codes:
        games = GAMES[code][condition]
        wins = [g for g in games if g[0]]
        if measure == "success_rate":
            out.append(len(wins) / len(games))
        elif measure == "commands":
            out.append(float(np.mean([g[2] for g in games])))
        else:
            out.append(float(np.mean([g[1] for g in wins])) if wins else None)
    return out


@pytest.fixture(scope="module")
def fixed_results(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The report of the fixed data set, made once for the module's tests that only read it."""
    return analyze(tmp_path_factory.mktemp("fixed"))


@pytest.mark.slow
def test_every_number_equals_scipys(fixed_results: dict):
    results = fixed_results
    assert results["participants"]["analysed"] == sorted(GAMES)
    assert {x["participant"]: x["status"] for x in results["participants"]["left_out"]} == LEFT_OUT
    for measure in ("success_rate", "commands"):
        a = np.array(per_participant(measure, "baseline"))
        b = np.array(per_participant(measure, "trust_preserved"))
        paired = stats.ttest_rel(a, b)
        got = find(results, measure, "paired t")
        assert got["n"] == 6 and got["df"] == 5
        assert got["statistic"] == pytest.approx(paired.statistic, rel=1e-12)
        assert got["p"] == pytest.approx(paired.pvalue, rel=1e-12)
        d = a - b
        assert got["effect"] == pytest.approx(d.mean() / d.std(ddof=1), rel=1e-12)
        # the CI's defining property: t sits at the 97.5% / 2.5% points of nct(df, sqrt(N) bound)
        root = math.sqrt(6)
        assert stats.nct.cdf(paired.statistic, 5, got["ci_low"] * root) == pytest.approx(
            0.975, abs=1e-9
        )
        assert stats.nct.cdf(paired.statistic, 5, got["ci_high"] * root) == pytest.approx(
            0.025, abs=1e-9
        )
        two = stats.ttest_ind(a, b)
        got = find(results, measure, "two-sample t")
        assert got["df"] == 2 * 6 - 2
        assert got["statistic"] == pytest.approx(two.statistic, rel=1e-12)
        assert got["p"] == pytest.approx(two.pvalue, rel=1e-12)
        desc = {(x["measure"], x["condition"]): x for x in results["descriptives"]}
        assert desc[(measure, "baseline")]["mean"] == pytest.approx(a.mean(), rel=1e-12)
        assert desc[(measure, "baseline")]["sd"] == pytest.approx(a.std(ddof=1), rel=1e-12)
    for k, item in enumerate(("easy", "trust")):
        x = np.array([FLUENCY[p]["baseline"][k] for p in sorted(GAMES)], dtype=float)
        y = np.array([FLUENCY[p]["trust_preserved"][k] for p in sorted(GAMES)], dtype=float)
        w = stats.wilcoxon(x, y)
        got = find(results, item, "wilcoxon")
        assert got["statistic"] == pytest.approx(w.statistic) and got["p"] == pytest.approx(
            w.pvalue, rel=1e-12
        )
        assert find(results, item, "paired t")["statistic"] == pytest.approx(
            stats.ttest_rel(x, y).statistic
        )
    pref = results["preference"]
    assert pref["counts"] == {"baseline": 1, "trust_preserved": 5}
    assert pref["test"]["p"] == pytest.approx(stats.binomtest(1, 6, 0.5).pvalue, rel=1e-12)


def test_a_participant_without_a_successful_game_is_listed_and_left_out_of_duration(
    fixed_results: dict,
):
    results = fixed_results
    assert results["participants"]["no_successful_game"] == {"baseline": ["p4"]}
    got = find(results, "duration", "paired t")
    assert got["n"] == 5 and got["dropped"] == ["p4"]
    codes = [c for c in sorted(GAMES) if c != "p4"]
    a = per_participant("duration", "baseline", codes)
    b = per_participant("duration", "trust_preserved", codes)
    assert got["statistic"] == pytest.approx(stats.ttest_rel(a, b).statistic, rel=1e-12)
    assert any("p4" in n and "duration" in n for n in results["notes"])


@pytest.mark.slow
def test_a_missing_condition_gives_a_clear_line_not_a_crash(tmp_path: Path):
    games = {k: dict(v) for k, v in GAMES.items()}
    games["p2"] = {"baseline": GAMES["p2"]["baseline"]}  # p2 never played trust_preserved
    results = analyze(tmp_path, games=games)
    assert any("p2" in n and "no finished game in trust_preserved" in n for n in results["notes"])
    assert find(results, "success_rate", "paired t")["n"] == 5


@pytest.mark.slow
def test_only_one_condition_and_no_variance_give_lines(tmp_path: Path):
    same = {
        code: {"baseline": [(1, 200.0, 10)] * 3, "trust_preserved": [(1, 200.0, 10)] * 3}
        for code in GAMES
    }
    results = analyze(tmp_path, games=same)
    assert find(results, "success_rate", "paired t")["p"] is None
    assert any("no variance" in n for n in results["notes"])
    only = {code: {"baseline": v["baseline"]} for code, v in GAMES.items()}
    results = analyze(tmp_path / "one", games=only, preference={})
    assert results["tests"] == []
    assert any("Only 1 condition" in n for n in results["notes"])


def test_the_significance_marks():
    assert [analysis_stats.stars(p) for p in (0.0005, 0.005, 0.03, 0.2, None)] == [
        "***",
        "**",
        "*",
        "n.s.",
        "",
    ]


def test_analyze_of_an_export_loads_neither_the_database_models_nor_the_game_engine(
    tmp_path: Path,
):
    """The report of an export folder (with the study's protocol, as a one-study export has it)
    reads files only: SQLAlchemy, the ORM models and the game engine stay unloaded."""
    import subprocess
    import sys

    from app.study.protocol import protocol_path

    data = tmp_path / "data"
    write_study(data)
    (data / "protocol.yaml").write_text(protocol_path(None).read_text(encoding="utf-8"))
    probe = (
        "import sys; from app.cli import main; "
        f"assert main(['analyze', {str(data)!r}, '--out', {str(tmp_path / 'out')!r}]) == 0; "
        "heavy = ('sqlalchemy', 'app.data.models', 'app.data.study_models', 'app.game.engine'); "
        "print('loaded:', sorted(m for m in heavy if m in sys.modules))"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run(
        [sys.executable, "-c", probe], cwd=root, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip().splitlines()[-1] == "loaded: []"
    plan = json.loads((tmp_path / "out" / "results.json").read_text())
    assert plan["plan"]["source"].startswith("the analysis plan of protocol.yaml")
