"""Baseline and trust-preserved shared autonomy, PEM detection and repair timing (SPEC §4)."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.autonomy import (
    EVOLUTIONARY,
    REVOLUTIONARY,
    BaselineSA,
    PEMDetector,
    TrustPreservedSA,
    clip,
    make_strategy,
)
from app.study.protocol import AutonomySettings

ROBOTS = ("R1", "R2")
ALL_REPAIR = frozenset({"explanation", "seek_confirmation", "show_critical_states"})
T = 10.0

levels = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)
# a condition: per trial (level0, [window levels])
trials = st.lists(
    st.tuples(levels, st.lists(levels, min_size=1, max_size=12)), min_size=1, max_size=4
)


def reference(condition, threshold=-0.01, initial=3, extension=3):
    """Per condition window: (D_k, inflection, revolutionary, repair on during it), from SPEC §4."""
    rows = []
    for t, (level0, series) in enumerate(condition):
        previous = level0
        for k, level in enumerate(series, start=1):
            d = (level - previous) / T
            previous = level
            rows.append({"d": d, "infl": d < threshold, "initial": t == 0 and k <= initial})
    out = []
    for n, row in enumerate(rows):
        recent = any(rows[j]["infl"] for j in range(max(0, n - extension), n))
        revolutionary = row["initial"] or row["infl"] or recent
        repair_on = row["initial"] or recent  # knowable before the window is played
        out.append((row["d"], row["infl"], revolutionary, repair_on))
    return out


def play(strategy, condition, robot="R1"):
    got = []
    for level0, series in condition:
        decision = strategy.begin_trial({"R1": level0, "R2": level0})[robot]
        for level in series:
            active = decision  # in force during this window
            record = strategy.after_window(robot, level, T)
            got.append((record, active))
            decision = record.decision
    return got


@settings(max_examples=300, deadline=None)
@given(trials)
def test_trust_preserved_matches_the_definition(condition):
    strategy = TrustPreservedSA(ROBOTS, repair=ALL_REPAIR)
    got = play(strategy, condition)
    want = reference(condition)
    assert len(got) == len(want)
    flat_levels = [lv for _, series in condition for lv in series]
    for (record, active), (d, infl, rev, repair_on), level in zip(
        got, want, flat_levels, strict=True
    ):
        assert record.derivative == pytest.approx(d, abs=1e-12)
        assert record.inflection == infl
        assert record.period == (REVOLUTIONARY if rev else EVOLUTIONARY)
        assert active.repair == (ALL_REPAIR if repair_on else frozenset())
        assert record.decision.autonomy == clip(level)
        assert 0.1 <= active.autonomy <= 0.9


@settings(max_examples=200, deadline=None)
@given(trials, levels, levels)
def test_baseline_never_changes_autonomy_and_never_repairs(condition, r1, r2):
    strategy = BaselineSA(ROBOTS, reported={"R1": r1, "R2": r2}, repair=ALL_REPAIR)
    fixed = {"R1": clip(r1), "R2": clip(r2)}
    for level0, series in condition:
        start = strategy.begin_trial({"R1": level0, "R2": 1 - level0})
        assert {r: d.autonomy for r, d in start.items()} == fixed
        assert all(d.repair == frozenset() for d in start.values())
        for level in series:
            for robot in ROBOTS:
                record = strategy.after_window(robot, level, T)
                assert record.decision.autonomy == fixed[robot]
                assert record.decision.repair == frozenset()


def test_a_sharp_drop_opens_a_revolutionary_period_of_three_more_windows():
    strategy = TrustPreservedSA(ROBOTS, repair=ALL_REPAIR)
    strategy.begin_trial({"R1": 0.7, "R2": 0.7})
    for _ in range(5):  # initial period, then stable
        strategy.after_window("R1", 0.7, T)
    assert strategy.decision("R1").repair == frozenset()
    drop = strategy.after_window("R1", 0.5, T)  # D = -0.02 /s
    assert drop.inflection and drop.period == REVOLUTIONARY
    assert drop.decision.repair == ALL_REPAIR
    assert drop.decision.autonomy == 0.5
    periods = [strategy.after_window("R1", 0.5, T) for _ in range(4)]
    assert [p.period for p in periods] == [REVOLUTIONARY] * 3 + [EVOLUTIONARY]
    assert [p.decision.repair for p in periods] == [ALL_REPAIR] * 2 + [frozenset()] * 2


def test_the_threshold_is_strict_and_per_second():
    det = PEMDetector(threshold=-0.01)
    det.begin_trial(0.5, first=False)
    assert det.window(0.4, 10.0)[1] is False  # D = -0.01 exactly: not below
    assert det.window(0.3, 5.0)[1] is True  # D = -0.02 over a short last window


def test_the_initial_period_is_only_in_the_first_trial_of_the_condition():
    strategy = TrustPreservedSA(ROBOTS, repair=ALL_REPAIR)
    assert strategy.begin_trial({"R1": 0.5, "R2": 0.5})["R1"].repair == ALL_REPAIR
    for _ in range(3):
        strategy.after_window("R1", 0.5, T)
    assert strategy.decision("R1").repair == frozenset()
    assert strategy.begin_trial({"R1": 0.5, "R2": 0.5})["R1"].repair == frozenset()


def test_an_extension_carries_over_into_the_next_trial():
    strategy = TrustPreservedSA(ROBOTS, repair=ALL_REPAIR)
    strategy.begin_trial({"R1": 0.8, "R2": 0.8})
    for level in (0.8, 0.8, 0.8, 0.4):
        strategy.after_window("R1", level, T)
    assert strategy.begin_trial({"R1": 0.4, "R2": 0.8})["R1"].repair == ALL_REPAIR
    assert strategy.decision("R2").repair == frozenset()


def test_autonomy_is_clipped_and_starts_from_the_level_of_the_prior():
    strategy = TrustPreservedSA(ROBOTS)
    start = strategy.begin_trial({"R1": 0.95, "R2": 0.02})
    assert start["R1"].autonomy == 0.9 and start["R2"].autonomy == 0.1
    assert strategy.after_window("R1", 0.63, T).decision.autonomy == 0.63


def test_make_strategy_reads_the_protocol_settings():
    settings_ = AutonomySettings(autonomy_min=0.2, autonomy_max=0.8)
    tp = make_strategy("trust_preserved", ROBOTS, settings_, reported={"R1": 0.5, "R2": 0.5})
    assert isinstance(tp, TrustPreservedSA)
    assert tp.repair == settings_.repair.enabled()
    assert tp.begin_trial({"R1": 1.0, "R2": 0.0})["R1"].autonomy == 0.8
    base = make_strategy("baseline", ROBOTS, settings_, reported={"R1": 1.0, "R2": 0.0})
    assert base.decisions()["R1"].autonomy == 0.8 and base.decisions()["R2"].autonomy == 0.2
    with pytest.raises(ValueError, match="unknown strategy"):
        make_strategy("random", ROBOTS, settings_, reported={})


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError):
        PEMDetector(threshold=0.01)
    with pytest.raises(RuntimeError):
        PEMDetector().window(0.5, 10.0)
    with pytest.raises(ValueError, match="missing"):
        BaselineSA(ROBOTS, reported={"R1": 0.5})


REVEALING = frozenset({"show_critical_states", "seek_confirmation"})


@settings(max_examples=200, deadline=None)
@given(trials)
def test_without_startup_reveal_only_the_start_up_windows_lose_the_revealing_repairs(condition):
    """`reveal.startup` false: a window revolutionary only as a start-up window deploys the
    enabled repairs but show critical states and seek confirmation; every other window is as
    with the paper's default (the reference of SPEC §4)."""
    full = ALL_REPAIR | {"apology"}
    strategy = TrustPreservedSA(ROBOTS, repair=full, startup_reveal=False)
    got = play(strategy, condition)
    want = reference(condition)
    rows = []
    for t, (_, series) in enumerate(condition):
        rows += [t == 0 and k <= 3 for k in range(1, len(series) + 1)]
    for n, ((record, active), (_, _, rev, repair_on), initial) in enumerate(
        zip(got, want, rows, strict=True)
    ):
        recent = any(w[1] for w in want[max(0, n - 3) : n])  # opened by a detected drop
        assert record.period == (REVOLUTIONARY if rev else EVOLUTIONARY)
        if not repair_on:
            assert active.repair == frozenset()
        elif recent:
            assert active.repair == full
        else:
            assert initial and active.repair == full - REVEALING


def test_the_protocol_says_whether_start_up_repairs_may_reveal_the_gas():
    paper = AutonomySettings()
    assert paper.reveal.startup is True  # the default protocol: SPEC §4's reading
    tp = make_strategy("trust_preserved", ROBOTS, paper, reported={"R1": 0.5, "R2": 0.5})
    assert tp.begin_trial({"R1": 0.5, "R2": 0.5})["R1"].repair == paper.repair.enabled()
    quiet = AutonomySettings.model_validate({"reveal": {"startup": False}})
    for name in ("trust_preserved", "fixed_repair"):
        s = make_strategy(name, ROBOTS, quiet, reported={"R1": 0.5, "R2": 0.5})
        start = s.begin_trial({"R1": 0.5, "R2": 0.5})["R1"].repair
        assert start == {"explanation", "convey_uncertainty", "apology"}
        for _ in range(3):
            s.after_window("R1", 0.5, T)
        assert s.after_window("R1", 0.2, T).decision.repair == quiet.repair.enabled()
