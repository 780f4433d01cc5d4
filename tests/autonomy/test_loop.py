"""The per-window loop: a simulated trust drop opens a revolutionary period with repair."""

import json

import numpy as np
import pytest

from app.autonomy.loop import AutonomyLoop, LoopState
from app.autonomy.strategies import clip
from app.study.protocol import AutonomySettings, TrustModelSettings
from app.trust.filter import TrustFilter
from app.trust.simulate import simulate_trial

# lower trust -> many more commands (the trust coefficient is strongly negative)
THETA = {
    "baseline_inquire": -0.8,
    "baseline_instruct": -1.2,
    "inertia": 0.0,
    "reciprocity": 0.0,
    "command": 0.0,
    "trust": -4.0,
}
TS = TrustModelSettings(theta_pop=THETA)
AS = AutonomySettings()


def drop_at(t_drop):
    return lambda t: {"R1": 0.9 if t < t_drop else 0.1, "R2": 0.8}


def run(loop, trial, end=300.0, window=10.0):
    windows = []
    events = list(trial.events)
    i = 0
    t = window
    while True:
        last = t >= end - 1e-9
        t_k = end if last else t
        batch = []
        while i < len(events) and events[i].time <= t_k:
            batch.append(events[i])
            i += 1
        loop.add(batch)
        windows.append(loop.close_window(t_k, last=last))
        if last:
            return windows
        t += window


def simulated(seed, t_drop=150.0):
    rng = np.random.default_rng(seed)
    return simulate_trial(
        np.array(list(THETA.values())), drop_at(t_drop), rng, trust_breaks=(t_drop,), end=300.0
    )


def make(strategy, state=None, reported=None):
    return AutonomyLoop(
        strategy=strategy,
        theta=THETA,
        reported=reported or {"R1": 0.9, "R2": 0.8},
        trust_settings=TS,
        autonomy_settings=AS,
        state=state,
    )


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_trust_drop_triggers_a_revolutionary_period_and_repair(seed):
    loop = make("trust_preserved")
    assert all(d.repair for d in loop.start.values())  # initial period of the first trial
    windows = run(loop, simulated(seed))
    r1 = [next(o for o in w if o.result.robot == "R1") for w in windows]
    inflections = [k for k, o in enumerate(r1, start=1) if o.record.inflection]
    assert inflections, [round(o.record.trust_level, 2) for o in r1]
    first = inflections[0]
    assert 15 < first <= 20  # the drop happens in window 16
    assert r1[first - 1].record.period == "revolutionary"
    assert r1[first - 1].decision.repair == AS.repair.enabled()
    # autonomy follows the trust level down
    assert r1[-1].decision.autonomy < 0.4 < r1[10].decision.autonomy


def test_baseline_runs_the_filter_but_acts_on_nothing():
    loop = make("baseline", reported={"R1": 0.95, "R2": 0.3})
    windows = run(loop, simulated(1))
    outcomes = [o for w in windows for o in w]
    assert {o.decision.autonomy for o in outcomes if o.result.robot == "R1"} == {0.9}
    assert {o.decision.autonomy for o in outcomes if o.result.robot == "R2"} == {0.3}
    assert all(o.decision.repair == frozenset() for o in outcomes)
    assert any(o.record.inflection for o in outcomes)  # recorded for comparison
    levels = [o.result.trust_level for o in outcomes if o.result.robot == "R1"]
    assert levels[-1] < 0.5 < levels[10]


def test_carry_over_continues_the_posterior_and_the_condition():
    first = make("trust_preserved")
    run(first, simulated(4, t_drop=1000.0))
    state = LoopState.from_dict(json.loads(json.dumps(first.state().to_dict())))
    assert state.trials == 1
    second = make("trust_preserved", state=state)
    for r in ("R1", "R2"):
        assert second.window0[r].posterior == pytest.approx(np.array(state.posterior[r]))
        assert second.start[r].repair == frozenset()  # no initial period in trial 2
        assert second.start[r].autonomy == pytest.approx(min(max(first.level(r), 0.1), 0.9))
    windows = run(second, simulated(5, t_drop=1000.0))
    assert windows[0][0].record.condition_window == 31


def test_the_loop_equals_the_trust_filter_run_directly():
    trial = simulated(6)
    loop = make("baseline")
    got = [o.result for w in run(loop, trial) for o in w]
    filt = TrustFilter(THETA, ("R1", "R2"), prior="reported")
    filt.start_trial("1", 0.0, {"R1": 0.9, "R2": 0.8})
    want = []
    events = list(trial.events)
    i = 0
    for k in range(1, 31):
        while i < len(events) and events[i].time <= 10.0 * k:
            filt.add(events[i])
            i += 1
        want += filt.end_trial(300.0) if k == 30 else filt.end_window(10.0 * k)
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert a.posterior == pytest.approx(b.posterior, abs=1e-12)


def test_a_level_source_drives_the_strategy_while_the_filter_still_runs():
    """A source replaces the filter's level for the strategy only: autonomy follows the source,
    PEM reads the source's series, and the filter's posteriors are the filter's own."""
    trial = simulated(7)
    seen = []

    def latent(robot, t):
        seen.append((robot, t))
        return drop_at(150.0)(t)[robot] if t > 0 else 0.9

    loop = AutonomyLoop(
        strategy="trust_preserved",
        theta=THETA,
        reported={"R1": 0.9, "R2": 0.8},
        trust_settings=TS,
        autonomy_settings=AS,
        level_source=latent,
    )
    assert {r: d.autonomy for r, d in loop.start.items()} == {"R1": 0.9, "R2": 0.9}
    got = [o for w in run(loop, trial) for o in w]
    plain = [o for w in run(make("trust_preserved"), trial) for o in w]
    for a, b in zip(got, plain, strict=True):
        assert a.result.posterior == pytest.approx(b.result.posterior, abs=0)
        want = clip(drop_at(150.0)(a.result.end)[a.result.robot])
        assert a.decision.autonomy == want
        assert a.data()["strategy_level"] == drop_at(150.0)(a.result.end)[a.result.robot]
        assert "strategy_level" not in b.data()
    r1 = [o for o in got if o.result.robot == "R1"]
    # the source's one drop (0.9 -> 0.1 in window 15, D = -0.08/s) is the only inflection
    assert [k for k, o in enumerate(r1, start=1) if o.record.inflection] == [15]
    assert (("R1", 0.0) in seen) and (("R2", 300.0) in seen)
