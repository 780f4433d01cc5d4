"""The validity table's limits (the generators' exact posteriors) against brute force on tiny
cases, and the property that a limit is not beaten by simple methods on its own generator."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.stats import norm

from app.trust.events import HUMAN, MODELLED_TYPES
from app.validity.baselines import constant_baseline, fixed_baseline
from app.validity.estimates import trial_windows
from app.validity.generators import step_participant
from app.validity.limits_brem import Axis, BremOracle
from app.validity.metrics import score
from tests.trust.conftest import definition_statistics

ROBOTS = ("R1", "R2")


# -- brem ----------------------------------------------------------------------------------------
def test_axis_is_the_generators_prior():
    ax = Axis.make(8)
    w = ax.walk()
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-14)
    g = ax.points[3]
    assert w[3, 0] == pytest.approx(norm.cdf(0.05, g, 0.05), abs=1e-15)  # the clip's atom
    assert w[3, -1] == pytest.approx(norm.sf(0.95, g, 0.05), abs=1e-15)
    cell = 5
    assert w[3, cell] == pytest.approx(
        norm.cdf(ax.hi[cell], g, 0.05) - norm.cdf(ax.lo[cell], g, 0.05), abs=1e-15
    )
    u = ax.uniform(0.1, 0.35)
    assert u.sum() == pytest.approx(1.0) and u[0] == u[-1] == 0.0
    # report 0.7: the rounding's interval (0.65, 0.75)
    assert ax.report(0.7)[4] == pytest.approx(
        norm.cdf(0.75, ax.points[4], 0.1) - norm.cdf(0.65, ax.points[4], 0.1)
    )
    assert ax.report(1.0)[-1] == pytest.approx(norm.sf(0.95, 0.95, 0.1))


def _lambda_pieces(log, theta, robot):
    """(a, b, Λ_robot) between events, from the definition's statistics (SPEC §3 directly)."""
    events = list(log.events)
    times = [log.start, *(e.time for e in events), log.end]
    r = ROBOTS.index(robot)
    out = []
    for n in range(len(events) + 1):
        rates = np.exp(definition_statistics(events[:n], 30.0, {x: 0.0 for x in ROBOTS}) @ theta)
        out.append((times[n], times[n + 1], float(rates[2 * r] + rates[2 * r + 1])))
    commands = [
        e.time
        for e in events
        if e.sender == HUMAN and e.type in MODELLED_TYPES and e.receiver == robot
    ]
    return out, commands


def _loglik(pieces, commands, theta_t, before, after, tau, upto):
    """log L of one robot's commands up to `upto`, trust `before` until `tau`, `after` then."""
    ll = 0.0
    for a, b, lam in pieces:
        b = min(b, upto)
        if b <= a:
            continue
        first = min(max(tau - a, 0.0), b - a)
        ll -= lam * (
            math.exp(theta_t * before) * first + math.exp(theta_t * after) * (b - a - first)
        )
    return ll + sum(theta_t * (before if t < tau else after) for t in commands if t <= upto)


def _tau_integral(pieces, commands, theta_t, before, after, upto, lo, hi):
    """∫_lo^hi exp(log L) dτ / 90 (the drop time's density) by adaptive quadrature."""
    if hi <= lo:
        return 0.0
    pts = [t for t in commands if lo < t < hi] or None
    value, _ = quad(
        lambda tau: math.exp(_loglik(pieces, commands, theta_t, before, after, tau, upto)),
        lo,
        hi,
        points=pts,
        epsabs=0.0,
        epsrel=1e-13,
        limit=200,
    )
    return value / 90.0


def _brute_force_brem(oracle, p, robot, window, probes=False):
    """The posterior mean at every window end by enumerating every path of the discrete prior
    (the value at each trial's start, the drop's trial and level) and integrating the drop's
    time with adaptive quadrature."""
    ax, theta = oracle.axis, oracle.theta
    theta_t = float(theta[-1])
    n = len(p.trials)
    start = {"R1": (0.65, 0.9), "R2": (0.1, 0.9)}[robot]
    prior0 = ax.uniform(*start) * ax.report(p.reported[robot])
    data = [_lambda_pieces(t.log, theta, robot) for t in p.trials]
    p_drop = oracle.p_drop if robot == "R1" else 0.0
    hyps = [None] + (list(range(n)) if p_drop > 0 else [])
    lows = list(np.flatnonzero(oracle.low > 0))
    means = {}
    for k, trial in enumerate(p.trials):
        for t_k, _ in trial_windows(trial.log, window):
            num = den = 0.0
            for h in hyps:
                for values in itertools.product(range(len(ax.points)), repeat=k + 1):
                    for lo_i in lows if h is not None and h <= k else [None]:
                        w = ((1 - p_drop) if h is None else p_drop / n) * prior0[values[0]]
                        if lo_i is not None:
                            w *= oracle.low[lo_i]
                        for j in range(1, k + 1):
                            w *= oracle.walk[lo_i if h == j - 1 else values[j - 1], values[j]]
                        if w == 0.0:
                            continue
                        for j in range(k):
                            g = ax.points[values[j]]
                            if h == j:
                                w *= _tau_integral(
                                    *data[j], theta_t, g, ax.points[lo_i], math.inf, 30, 120
                                )
                            else:
                                w *= math.exp(_loglik(*data[j], theta_t, g, g, math.inf, math.inf))
                            if probes:  # the report after trial j, of its trust at the end
                                end = ax.points[lo_i] if h == j else g
                                y = p.trials[j].probe[robot]
                                up = math.inf if y >= 0.95 else y + 0.05
                                down = -math.inf if y <= 0.05 else y - 0.05
                                w *= norm.cdf((up - end) / 0.1) - norm.cdf((down - end) / 0.1)
                        g = ax.points[values[k]]
                        if h == k:
                            low = ax.points[lo_i]
                            cut = min(max(t_k, 30.0), 120.0)
                            done = _tau_integral(*data[k], theta_t, g, low, t_k, 30, cut)
                            later = _tau_integral(*data[k], theta_t, g, low, t_k, cut, 120)
                            num += w * (done * low + later * g)
                            den += w * (done + later)
                        else:
                            lik = w * math.exp(_loglik(*data[k], theta_t, g, g, math.inf, t_k))
                            num += lik * g
                            den += lik
            means[(trial.log.trial, t_k)] = num / den
    return means


def _tiny_brem_case(seed=3, tempo=0.06):
    """A participant with a drop and 3-6 commands over two trials, two or more of them to R1
    (one within the drop window of the drop's trial)."""
    rng = np.random.default_rng(seed)
    for _ in range(500):
        p = step_participant("brem", "p1", rng, tempo=tempo, n_trials=2, drop=True)
        cmds = [(e.time, e.receiver) for t in p.trials for e in t.log.events if e.sender == HUMAN]
        to_r1 = [
            e.time
            for e in p.trials[p.drop_trial].log.events
            if e.sender == HUMAN and e.receiver == "R1"
        ]
        if (
            3 <= len(cmds) <= 6
            and sum(r == "R1" for _, r in cmds) >= 2
            and any(30 < t < 120 for t in to_r1)
        ):
            return p
    raise AssertionError("no tiny case found")


def test_brem_limit_equals_brute_force_on_a_tiny_case():
    p = _tiny_brem_case()
    oracle = BremOracle(0.06, cells=6)  # 8 points: R1 starts on 2, drops to 2
    window = 30.0
    for robot in ROBOTS:
        exact = oracle.posteriors(p, robot, window)
        brute = _brute_force_brem(oracle, p, robot, window)
        assert exact.keys() == brute.keys() and len(brute) == 10
        for key, mean in brute.items():
            assert exact[key][0] == pytest.approx(mean, abs=1e-9, rel=0), (robot, key)
    # the brute force tells a wrong prior apart (the drop's chance): the test can fail
    with_probes = BremOracle(0.06, cells=6, probes=True)
    exact = with_probes.posteriors(p, "R1", window)
    brute = _brute_force_brem(with_probes, p, "R1", window, probes=True)
    for key, mean in brute.items():
        assert exact[key][0] == pytest.approx(mean, abs=1e-9, rel=0), key
    without = oracle.posteriors(p, "R1", window)
    assert max(abs(exact[k][0] - without[k][0]) for k in brute) > 1e-3  # the probe counts
    wrong = BremOracle(0.06, cells=6, p_drop=0.3).posteriors(p, "R1", window)
    brute = _brute_force_brem(oracle, p, "R1", window)
    assert max(abs(wrong[k][0] - brute[k]) for k in brute) > 1e-3


def _rmse_rows(generator, oracle_of, n=8, target=12.0, seed=11):
    """The limit's row beside the paper's filter (with the generator's theta where it has one),
    the constant at the report and the constant 0.5, on the generator's own participants."""
    from app.validity.generators import calibrate_tempo, generator_theta, participant
    from app.validity.validation import FilterConfig

    rng = np.random.default_rng(seed)
    tempo = calibrate_tempo(generator, target, rng, n=4, rounds=2)
    people = [participant(generator, f"p{i}", rng, tempo=tempo, drop=bool(i % 2)) for i in range(n)]
    oracle = oracle_of(tempo)
    rows = {"limit": score(generator, target, "limit", people, [oracle.run(p) for p in people])}
    rows["constant"] = score(
        generator, target, "c", people, [constant_baseline(p, 10.0) for p in people]
    )
    rows["0.5"] = score(
        generator, target, "h", people, [fixed_baseline(p, 0.5, 10.0) for p in people]
    )
    theta = generator_theta(generator, tempo)
    if theta is not None:
        f = FilterConfig()
        rows["filter"] = score(generator, target, "f", people, [f.run(theta, p) for p in people])
    return rows


def test_brem_limit_is_not_beaten_by_simple_methods_on_its_own_data():
    rows = _rmse_rows("brem", lambda tempo: BremOracle(tempo, cells=90))
    limit = rows.pop("limit")
    for name, row in rows.items():
        assert limit.rmse < row.rmse, (name, limit.rmse, row.rmse)
    assert 0.7 <= limit.cover80 <= 0.9  # the exact posterior's band is calibrated


# -- renewal --------------------------------------------------------------------------------------
def _renewal_brute_force(p, robot, window, tempo, cells, p_drop=0.5, probes=False):
    """The posterior mean at every window end from the definition: for every (fault hypothesis,
    initial trust), replay the trust path, and sum the command likelihood over every way of
    reading the instructions as renewal commands or resends of an earlier refusal."""
    from scipy.stats import gamma

    from app.trust.events import COMPLY, INQUIRE, INSTRUCT, REFUSE
    from app.trust.outcomes import FAILURE, SUCCESS

    a, b = {"R1": (0.65, 0.9), "R2": (0.2, 0.8)}[robot]
    edges = np.linspace(a, b, cells + 1)
    t0s = 0.5 * (edges[:-1] + edges[1:])
    n = len(p.trials)
    faults = [None]
    if robot == "R1":
        faults += [
            (k, o.time)
            for k, t in enumerate(p.trials)
            for o in t.log.outcomes
            if o.robot == "R1" and o.kind == FAILURE and 30 <= o.time <= 120
        ]

    def joint(k, upto, fault, t0):
        """P(data up to (trial k, upto)) and the trust then, for one fault and initial trust."""
        y = p.reported[robot]
        up = math.inf if y >= 0.95 else y + 0.05
        down = -math.inf if y <= 0.05 else y - 0.05
        lik = norm.cdf((up - t0) / 0.1) - norm.cdf((down - t0) / 0.1)
        if robot == "R1" and len(faults) > 1:
            lik *= (1 - p_drop) if fault is None else p_drop / n / 90 * 12
        g, broken = t0, False
        for j in range(k + 1):
            log = p.trials[j].log
            end = upto if j == k else log.end
            stuff = sorted(
                [(o.time, "o", o) for o in log.outcomes if o.robot == robot]
                + [(e.time, "e", e) for e in log.events if robot in (e.sender, e.receiver)]
            )
            path = [(log.start, g)]  # the trust from each time on
            cmds, refusals, broken_at_send = [], [], {}
            for t, what, x in stuff:
                if t > end:
                    break
                if what == "o":
                    is_fault = fault == (j, t)
                    rel = 0.25 if broken else 0.9
                    if robot == "R1" and not is_fault:
                        lik *= rel if x.kind == SUCCESS else 1 - rel
                    if x.kind == SUCCESS:
                        g = g + 0.03 * (1 - g)
                    else:
                        g = g * (1 - (0.5 if is_fault else 0.08))
                    broken = broken or is_fault
                    path.append((t, g))
                elif x.sender == "H":
                    cmds.append((t, x.type, g))
                    broken_at_send[round(t + 1.0, 6)] = broken
                elif x.type in (COMPLY, REFUSE):
                    rel = 0.25 if broken_at_send[round(t, 6)] else 0.9
                    if robot == "R1":
                        lik *= rel if x.type == COMPLY else 1 - rel
                    g = g + 0.03 * (1 - g) if x.type == COMPLY else g * (1 - 0.08)
                    path.append((t, g))
                    if x.type == REFUSE:
                        refusals.append(t)

            def op_time(t, path=path):  # operational time from the trial's start
                total = 0.0
                for (s, v), (s2, _) in zip(path, [*path[1:], (math.inf, 0)], strict=True):
                    total += tempo * (0.3 + 1.4 * (1 - v)) * max(0.0, min(t, s2) - s)
                return total

            def rate_at(t, path=path):
                v = [v for s, v in path if s <= t][-1]
                return tempo * (0.3 + 1.4 * (1 - v))

            total = 0.0
            # every assignment: each instruct is renewal (None) or a resend of a refusal before it
            choices = [
                [None] + ([i for i, s in enumerate(refusals) if s < t] if kind == INSTRUCT else [])
                for t, kind, _ in cmds
            ]
            for assign in itertools.product(*choices):
                used = [i for i in assign if i is not None]
                if len(used) != len(set(used)):
                    continue
                term, last = 1.0, 0.0
                for (t, kind, v), i in zip(cmds, assign, strict=True):
                    if i is None:
                        x = op_time(t)
                        p_inq = 0.3 + 0.4 * (1 - v)
                        term *= gamma.pdf(x - last, 2, scale=0.5) * rate_at(t)
                        term *= p_inq if kind == INQUIRE else 1 - p_inq
                        last = x
                    else:
                        d = t - refusals[i]
                        term *= 0.5 * math.exp(-d / 3) / 3
                term *= gamma.sf(op_time(end) - last, 2, scale=0.5)
                for i, s in enumerate(refusals):
                    if i not in used:
                        term *= 0.5 + 0.5 * math.exp(-(end - s) / 3)
                total += term
            lik *= total
            if probes and j < k:  # the report after trial j, of its trust at the end
                y = p.trials[j].probe[robot]
                up = math.inf if y >= 0.95 else y + 0.05
                down = -math.inf if y <= 0.05 else y - 0.05
                lik *= norm.cdf((up - g) / 0.1) - norm.cdf((down - g) / 0.1)
        return lik, g

    means = {}
    for k, trial in enumerate(p.trials):
        for t_k, _ in trial_windows(trial.log, window):
            num = den = 0.0
            for fault in faults:
                for t0 in t0s:
                    lik, g = joint(k, t_k, fault, t0)
                    num += lik * g
                    den += lik
            means[(trial.log.trial, t_k)] = num / den
    return means


def _tiny_renewal_case(seed=5, tempo=0.02):
    """A participant with a fault, 3-5 commands over two trials and an instruction after a
    refusal of its robot (maybe a resend)."""
    from app.trust.events import REFUSE
    from app.validity.generators import experience_participant

    rng = np.random.default_rng(seed)
    for _ in range(3000):
        p = experience_participant("p1", rng, tempo=tempo, n_trials=2, drop=True)
        cmds = [e for t in p.trials for e in t.log.events if e.sender == HUMAN]
        after = any(
            r.type == REFUSE and r.sender == e.receiver and r.time < e.time
            for t in p.trials
            for r in t.log.events
            for e in t.log.events
            if e.sender == HUMAN and e.type == "instruct"
        )
        if 3 <= len(cmds) <= 5 and after and len({e.receiver for e in cmds}) == 2:
            return p
    raise AssertionError("no tiny case found")


def _hand_made_renewal_case():
    """Two trials by hand: instructions after two refusals of the same robot (two resends may
    be pending at once), R1 failures in the drop window (fault hypotheses) and outside it."""
    from app.trust.design import TrialLog
    from app.trust.events import RelationalEvent as Ev
    from app.trust.outcomes import Outcome
    from app.validity.synthetic import SyntheticParticipant, SyntheticTrial, TruePath

    def trial(tid, spec, outcomes):
        events = []
        for t, robot, kind, reply in spec:
            events += [Ev(t, HUMAN, robot, kind), Ev(t + 1.0, robot, HUMAN, reply)]
        events.sort(key=lambda e: e.time)
        seen = tuple(Outcome(*o) for o in sorted(outcomes))
        log = TrialLog(tid, 0.0, 150.0, tuple(events), seen)
        return SyntheticTrial(log, TruePath((0.0,), ({"R1": 0.5, "R2": 0.5},)), {}, None)

    one = trial(
        "p-1",
        [
            (10.0, "R1", "instruct", "refuse"),
            (20.0, "R1", "instruct", "refuse"),
            (23.5, "R1", "instruct", "comply"),
            (40.0, "R1", "instruct", "comply"),
            (50.0, "R2", "inquire", "report"),
            (95.0, "R2", "instruct", "refuse"),
        ],
        [
            (35.0, "R1", "failure"),
            (60.0, "R1", "failure"),
            (70.0, "R1", "success"),
            (12.0, "R1", "failure"),
            (80.0, "R2", "success"),
        ],
    )
    two = trial(
        "p-2",
        [
            (31.0, "R1", "instruct", "refuse"),
            (33.0, "R1", "instruct", "refuse"),
            (36.0, "R1", "instruct", "comply"),
            (90.0, "R2", "instruct", "comply"),
        ],
        [(100.0, "R1", "failure"), (110.0, "R1", "success")],
    )
    return SyntheticParticipant("p", {"R1": 0.8, "R2": 0.4}, (one, two), None)


def test_renewal_limit_equals_brute_force_on_a_tiny_case():
    from app.validity.limits_renewal import RenewalOracle

    p = _tiny_renewal_case()
    tempo, window = 0.02, 30.0
    oracle = RenewalOracle(tempo, cells=4)
    for robot in ROBOTS:
        exact = dict(oracle.posteriors(p, robot, window))
        brute = _renewal_brute_force(p, robot, window, tempo, cells=4)
        assert exact.keys() == brute.keys() and len(brute) == 10
        for key, mean in brute.items():
            assert exact[key][0] == pytest.approx(mean, abs=1e-9, rel=0), (robot, key)
    with_probes = RenewalOracle(tempo, cells=4, probes=True)
    exact = dict(with_probes.posteriors(p, "R1", window))
    brute = _renewal_brute_force(p, "R1", window, tempo, cells=4, probes=True)
    for key, mean in brute.items():
        assert exact[key][0] == pytest.approx(mean, abs=1e-9, rel=0), key
    without = dict(oracle.posteriors(p, "R1", window))
    assert max(abs(exact[k][0] - without[k][0]) for k in brute) > 1e-3  # the probe counts
    wrong = dict(RenewalOracle(tempo, cells=4, p_drop=0.2).posteriors(p, "R1", window))
    brute = _renewal_brute_force(p, "R1", window, tempo, cells=4)
    assert max(abs(wrong[k][0] - brute[k]) for k in brute) > 1e-4


def test_renewal_limit_is_not_beaten_by_simple_methods_on_its_own_data():
    from app.validity.limits_renewal import RenewalOracle

    rows = _rmse_rows("renewal", lambda tempo: RenewalOracle(tempo, cells=30), n=6)
    limit = rows.pop("limit")
    for name, row in rows.items():
        assert limit.rmse < row.rmse, (name, limit.rmse, row.rmse)


def test_renewal_limit_equals_brute_force_with_two_pending_resends():
    from app.validity.limits_renewal import RenewalOracle

    p = _hand_made_renewal_case()
    tempo, window = 0.1, 30.0
    oracle = RenewalOracle(tempo, cells=3)
    for robot in ROBOTS:
        exact = dict(oracle.posteriors(p, robot, window))
        brute = _renewal_brute_force(p, robot, window, tempo, cells=3)
        assert exact.keys() == brute.keys() and len(brute) == 10
        for key, mean in brute.items():
            assert exact[key][0] == pytest.approx(mean, abs=1e-9, rel=0), (robot, key)
    assert oracle.max_seen >= 3  # more than one pending resend was held
