"""What the view shows a robot do between outcomes: the idle exposures (app.autonomy.seen), and
the live loop's feed of them into the trust-dynamics filter (= the offline run)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.autonomy.dynamics_live import LiveDynamics, feed
from app.autonomy.seen import IdleWatch
from app.participants import trust as participant_trust
from app.trust.dynamics import DynamicsFilter, DynamicsParams
from app.trust.dynamics_fit import run_trial
from app.trust.offline import window_bounds
from app.validity.participants import participants_practice


@pytest.fixture(scope="module")
def played(request):
    """Three practice games of synthetic participants, with the seconds each robot looked
    pointless to the participant itself (its own judgement, app.participants.beliefs)."""
    own: dict[str, float] = {}
    relax = participant_trust.LatentTrust.relax

    def counted(self, dt, pointless=()):
        pointless = list(pointless)
        for r in pointless:
            own[r] = own.get(r, 0.0) + dt
        return relax(self, dt, pointless)

    mp = pytest.MonkeyPatch()
    mp.setattr(participant_trust.LatentTrust, "relax", counted)
    try:
        logs, reported = participants_practice(3, np.random.default_rng(1), tempo=1.0)
    finally:
        mp.undo()
    return logs, reported, own


def test_idle_seconds_are_what_the_participant_saw(played):
    logs, _, own = played
    total: dict[str, float] = {}
    for log in logs:
        for x in log.exposures:
            total[x.robot] = total.get(x.robot, 0.0) + x.seconds
            assert log.start <= x.time <= log.end
            assert 0 < x.seconds <= 1.0 + 1e-9  # one chunk of at most 1 s
        times = [x.time for x in log.exposures]
        assert times == sorted(times)
    assert set(total) == set(own) and min(total.values()) > 5.0
    for r, s in own.items():
        assert total[r] == pytest.approx(s, abs=1e-6)


def test_take_per_window_gives_the_same_stretches():
    """A watch read window by window (live) gives the stretches of one read at the end."""
    robots = ("R1", "R2")
    building = {"id": 0, "x": 0.0, "y": 0.0, "fire": False, "searched": True, "victims": []}

    def view(t: float, x: float) -> dict:
        return {
            "time": t,
            "buildings": [building],
            "positions": {"R1": {"x": x, "y": 0.0}, "R2": {"x": 5.0, "y": 5.0}},
            "gas": None,
        }

    whole, live = IdleWatch(robots), IdleWatch(robots)
    got = []
    for tick in range(1, 251):
        t = tick / 10
        v = view(t, max(0.0, 3.0 - 0.1 * tick))  # R1 heads for building 0, then stands at it
        whole.see(v)
        live.see(v)
        if tick % 100 == 0:
            got += live.take(t)
    got += live.take(25.0)
    want = whole.exposures
    assert got == want and want and {x.robot for x in want} == {"R1"}
    # idle from the 2nd view on, but for the view it arrives in (neither heading nor standing)
    assert sum(x.seconds for x in want) == pytest.approx(24.8, abs=1e-9)
    assert all(math.ceil(x.time - 1e-9) - x.time < 1 for x in want)


def test_live_feed_equals_the_offline_filter(played):
    logs, reported, _ = played
    params = DynamicsParams(drain=0.05)
    log = next(lg for lg in logs if lg.exposures and lg.outcomes)
    offline = DynamicsFilter(params)
    offline.start_trial(log.trial, log.start, reported[log.trial])
    want: list = []
    run_trial(offline, log, 10.0, lambda t, res: want.extend(res))
    live = LiveDynamics(params, ("R1", "R2"))
    live.start_trial(log.trial, log.start, reported[log.trial])
    got = []
    lo = log.start
    bounds = window_bounds(log.start, log.end, 10.0)
    for k, t_k in enumerate(bounds):
        first = k == 0
        feed(
            live,
            [e for e in log.events if (lo <= e.time if first else lo < e.time) and e.time <= t_k],
            [o for o in log.outcomes if (lo <= o.time if first else lo < o.time) and o.time <= t_k],
            [
                x
                for x in log.exposures
                if (lo <= x.time if first else lo < x.time) and x.time <= t_k
            ],
        )
        got += live.end_trial(t_k) if k == len(bounds) - 1 else live.end_window(t_k)
        lo = t_k
    assert len(got) == len(want) > 4
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g.posterior21, w.posterior, atol=1e-13)
    # and the drain matters: without the exposures the posteriors differ
    plain = DynamicsFilter(params)
    plain.start_trial(log.trial, log.start, reported[log.trial])
    other: list = []
    run_trial(
        plain,
        log.__class__(log.trial, log.start, log.end, log.events, log.outcomes),
        10.0,
        lambda t, res: other.extend(res),
    )
    assert max(abs(a.trust_mean - b.trust_mean) for a, b in zip(other, want, strict=True)) > 0.02
