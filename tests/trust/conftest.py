"""Shared fixtures and definition-level (brute force) references for the trust tests."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from app.trust.events import MODELLED_TYPES
from app.trust.simulate import simulate_trials
from app.trust.statistics import dyads_for

ROBOTS = ("R1", "R2")
#: A stable (not self-exciting) theta: trust lowers the command rate.
THETA = np.array([-2.0, -2.5, 0.05, -0.1, 0.05, -1.5])


def definition_statistics(history, memory, trust, robots=ROBOTS, human="H"):
    """Statistics (n_dyads, 6) after the last event of `history`, from SPEC §3 directly."""
    t_n = history[-1].time if history else 0.0

    def mu(match):
        return sum(e.weight for e in history if t_n - memory < e.time <= t_n and match(e))

    rows = []
    for i, j, k in dyads_for(robots, human):
        rows.append(
            [
                float(k == "inquire"),
                float(k == "instruct"),
                mu(lambda e, d=(i, j, k): (e.sender, e.receiver, e.type) == d),
                mu(lambda e, pair=(j, i): (e.sender, e.receiver) == pair),
                mu(lambda e, i=i: e.sender == i and e.type == "instruct"),
                trust[j],
            ]
        )
    return np.array(rows)


def dyad_of(event, robots=ROBOTS, human="H"):
    if event.sender != human or event.type not in MODELLED_TYPES:
        return None
    return dyads_for(robots, human).index((event.sender, event.receiver, event.type))


def definition_loglik(theta, trial, trust, memory=30.0, robots=ROBOTS):
    """log L of one trial straight from the definition: loop over intervals and events."""
    ll, prev = 0.0, trial.start
    events = list(trial.events)
    for n, e in enumerate(events):
        s = definition_statistics(events[:n], memory, trust, robots)
        ll -= (e.time - prev) * np.exp(s @ theta).sum()
        d = dyad_of(e, robots)
        if d is not None:
            ll += s[d] @ theta
        prev = e.time
    s = definition_statistics(events, memory, trust, robots)
    ll -= (trial.end - prev) * np.exp(s @ theta).sum()
    return ll


def write_events(path, trials, *, weight=False):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", "time", "sender", "receiver", "type", *(["weight"] if weight else [])])
        for t in trials:
            for e in t.events:
                w.writerow(
                    [t.trial, repr(e.time), e.sender, e.receiver, e.type]
                    + ([repr(e.weight)] if weight else [])
                )


def write_trials(path, trials):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", "start", "end"])
        for t in trials:
            w.writerow([t.trial, repr(t.start), repr(t.end)])


def write_trust(path, trust, per_trial=True):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        if per_trial:
            w.writerow(["trial", "receiver", "trust"])
            for t, g in trust.items():
                for r, v in g.items():
                    w.writerow([t, r, v])
        else:
            w.writerow(["receiver", "trust"])
            for r, v in trust.items():
                w.writerow([r, v])


def practice_trust(n_trials):
    """Alternating reported trusts, so that trust is identifiable."""
    return {
        str(i + 1): ({"R1": 0.9, "R2": 0.2} if i % 2 == 0 else {"R1": 0.1, "R2": 0.7})
        for i in range(n_trials)
    }


@pytest.fixture(scope="session")
def practice():
    """Eight simulated practice trials of 300 s (no ties: continuous times)."""
    trust = practice_trust(8)
    trials = simulate_trials(THETA, trust, np.random.default_rng(20261213))
    return trials, trust


@pytest.fixture(scope="session")
def long_log():
    """A long simulated log (60 trials) for recovery of theta within 3 standard errors."""
    trust = practice_trust(60)
    trials = simulate_trials(THETA, trust, np.random.default_rng(7))
    return trials, trust


def finite(x):
    return all(math.isfinite(v) for v in np.ravel(x))
