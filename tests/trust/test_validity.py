"""The validity bench: its metrics on hand-made cases, its baselines, its generators, and a small
run of bench/validity.py end to end (the code path; no figure is asserted)."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import beta as beta_dist

from app.trust.design import TrialLog
from app.trust.events import RelationalEvent
from app.validity.baselines import CountRegression, beta_baseline, constant_baseline
from app.validity.estimates import Estimates, band
from app.validity.generators import (
    GENERATORS,
    commands,
    hinge,
    participant,
)
from app.validity.metrics import score
from app.validity.synthetic import SyntheticParticipant, SyntheticTrial, TruePath

ROOT = Path(__file__).resolve().parents[2]
E = RelationalEvent


def _person(truth_r1, events=(), end=40.0, reported=None, drop_at=None):
    log = TrialLog("p-1", 0.0, end, tuple(events))
    truth = TruePath(
        tuple(t for t, _ in truth_r1), tuple({"R1": g, "R2": 0.5} for _, g in truth_r1)
    )
    return SyntheticParticipant(
        "p",
        reported or {"R1": 0.8, "R2": 0.5},
        (SyntheticTrial(log, truth, {"R1": 0.2, "R2": 0.5}, drop_at),),
        None,
    )


def _estimates(levels_r1, lo=math.nan, hi=math.nan, times=(10.0, 20.0, 30.0, 40.0)):
    est = Estimates()
    for t, x in zip(times, levels_r1, strict=True):
        est.add("p-1", t, "R1", x, lo, hi)
        est.add("p-1", t, "R2", 0.5, lo, hi)
    return est


def test_score_by_hand():
    p = _person([(0.0, 0.8), (12.0, 0.2)], drop_at=12.0)  # 0.8 -> 0.2: midpoint 0.5
    row = score("g", 10, "m", [p], [_estimates([0.8, 0.6, 0.4, 0.3])])
    errors = [0.0, 0.4, 0.2, 0.1, 0, 0, 0, 0]
    assert row.rmse == pytest.approx(math.sqrt(np.mean(np.square(errors))))
    # per-trial means: R1 (0.525 vs 0.35), R2 exact
    assert row.mean_rmse == pytest.approx(math.sqrt((0.175**2) / 2))
    assert (row.n_drops, row.detected, row.delay) == (1, 1.0, 30.0 - 12.0)
    assert math.isnan(row.false_alarm) and math.isnan(row.cover80)
    quiet = _person([(0.0, 0.7)])
    alarm = score("g", 10, "m", [quiet], [_estimates([0.7, 0.45, 0.7, 0.7])])
    assert (alarm.n_quiet, alarm.false_alarm, alarm.n_drops) == (1, 1.0, 0)
    low = _person([(0.0, 0.55)])  # never at 0.6: no window can raise a false alarm
    assert score("g", 10, "m", [low], [_estimates([0.4] * 4)]).n_quiet == 0
    late = _person([(0.0, 0.8), (12.0, 0.6)], drop_at=12.0)  # midpoint 0.7
    assert score("g", 10, "m", [late], [_estimates([0.8, 0.75, 0.65, 0.6])]).delay == 18.0
    missed = score("g", 10, "m", [p], [_estimates([0.8, 0.8, 0.8, 0.8])])
    assert missed.detected == 0.0 and math.isnan(missed.delay)
    covered = score("g", 10, "m", [quiet], [_estimates([0.7] * 4, lo=0.55, hi=0.7)])
    assert covered.cover80 == 1.0  # R2's 0.5 lies within 0.55 - 0.05 (half a grid step)
    narrow = score("g", 10, "m", [quiet], [_estimates([0.7] * 4, lo=0.7, hi=0.7)])
    assert narrow.cover80 == 0.5


def test_band_of_a_grid_posterior():
    p = np.zeros(11)
    p[[2, 5, 8]] = [0.1, 0.8, 0.1]
    assert band(p) == (0.2, 0.5)  # F(0.5) = 0.9 reaches the upper quantile
    p = np.zeros(11)
    p[6] = 1.0
    assert band(p) == (0.6, 0.6)


def test_beta_and_constant_baselines():
    events = [
        E(1.0, "H", "R1", "instruct"),
        E(2.0, "R1", "H", "comply"),
        E(12.0, "R1", "H", "refuse"),
        E(13.0, "R1", "H", "refuse"),
    ]
    p = _person([(0.0, 0.8)], events, end=20.0, reported={"R1": 0.6, "R2": 0.5})
    est = beta_baseline(p)
    r1 = [i for i, r in enumerate(est.robot) if r == "R1"]
    a, b = 3.0 + 1, 2.0  # strength 5 around 0.6, one comply
    assert est.level[r1[0]] == pytest.approx(a / (a + b))
    a, b = 4.0, 4.0
    assert est.level[r1[1]] == pytest.approx(0.5)
    lo, hi = beta_dist.ppf([0.1, 0.9], a, b)
    assert (est.lo[r1[1]], est.hi[r1[1]]) == pytest.approx((lo + 0.05, hi - 0.05))
    const = constant_baseline(p)
    assert const.level == [0.6, 0.5, 0.6, 0.5]


def test_count_regression_is_least_squares():
    logs = [
        TrialLog("a", 0.0, 10.0, (E(1.0, "H", "R1", "inquire"), E(2.0, "H", "R2", "instruct"))),
        TrialLog("b", 0.0, 10.0, (E(1.0, "H", "R1", "inquire"), E(2.0, "H", "R1", "inquire"))),
        TrialLog("c", 0.0, 10.0, ()),
    ]
    reported = {
        "a": {"R1": 0.3, "R2": 0.6},
        "b": {"R1": 0.1, "R2": 0.9},
        "c": {"R1": 0.7, "R2": 0.8},
    }
    reg = CountRegression.fit(logs, reported)
    X = np.array([[1, 1, 0], [1, 0, 1], [1, 2, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0]], dtype=float)
    y = np.array([0.3, 0.6, 0.1, 0.9, 0.7, 0.8])
    np.testing.assert_allclose(reg.coef, np.linalg.lstsq(X, y, rcond=None)[0], atol=1e-12)


@pytest.mark.parametrize("generator", GENERATORS)
def test_generators_are_seeded_and_give_a_drop_inside_a_trial(generator):
    a = participant(generator, "x", np.random.default_rng(4), tempo=1.0, drop=True)
    b = participant(generator, "x", np.random.default_rng(4), tempo=1.0, drop=True)
    assert [t.log for t in a.trials] == [t.log for t in b.trials]
    trial = a.trials[a.drop_trial]
    assert trial.drop_at is not None and 30.0 <= trial.drop_at <= 120.0
    assert trial.drop_threshold() < trial.truth.at(trial.drop_at - 1e-6)["R1"]
    assert all(t.drop_at is None for i, t in enumerate(a.trials) if i != a.drop_trial)
    assert all(0.0 <= v["R1"] <= 1.0 for t in a.trials for v in t.truth.values)
    assert sum(commands(t.log) for t in a.trials) > 0
    assert all(0 <= x <= 1 and round(x * 10) == x * 10 for x in a.reported.values())


def test_threshold_shape():
    assert hinge(0.9) == hinge(0.5) == 1.0 and hinge(0.0) == 6.0 and hinge(0.25) == 3.5


# four cells of every configuration: minutes on a loaded machine (the timeout guards a hang)
@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_bench_runs_small_and_writes_table_rows_and_plot(tmp_path, capsys):
    sys.path.insert(0, str(ROOT))
    from bench import validity

    code = validity.main(
        [
            "--quick",
            "--participants",
            "4",
            "--generators",
            "brem,renewal",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    out, err = capsys.readouterr()
    assert "[1/4]" in err and "[4/4]" in err  # progress, one line per cell
    rows = json.loads((tmp_path / "rows.json").read_text())
    methods = {r["method"] for r in rows}
    assert {"li-zhang-2024", "constant", "count regression", "beta"} <= methods
    assert {r["generator"] for r in rows} == {"brem", "renewal"}
    # both generators have their exact posterior: a limit row per cell, every row's gap to it
    limits = [r for r in rows if r["method"] == "limit (exact posterior)"]
    assert len(limits) == 4 and all(r["gap"] == 0.0 for r in limits)
    assert all(math.isfinite(r["gap"]) for r in rows)
    table = (tmp_path / "table.md").read_text()
    assert out.strip() in table  # the table written is the table printed
    assert (tmp_path / "validity.png").stat().st_size > 1000


def test_docs_table_is_between_markers():
    sys.path.insert(0, str(ROOT))
    from bench import validity

    text = (ROOT / "docs" / "validity.md").read_text()
    assert validity.BEGIN in text and validity.END in text
    for begin, end, _ in validity.SECTIONS.values():
        assert text.index(begin) < text.index(end)


def test_run_headers_name_no_local_directory():
    sys.path.insert(0, str(ROOT))
    from bench import validity

    meta = "`.venv/bin/python bench/validity.py --rates 25 --out /x/y_z --jobs 1` — 12 people"
    assert validity._no_paths(meta) == (
        "`.venv/bin/python bench/validity.py --rates 25 --out DIR --jobs 1` — 12 people"
    )
    assert validity._no_paths("`a --out /x/y`") == "`a --out DIR`"
