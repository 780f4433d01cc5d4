"""The trust-dynamics model (app.trust.dynamics, dynamics_fit) against definition-level brute
force: the marginal likelihood and the posteriors over the full joint state (person x both
robots' trust, no factorisation), and the fit against scipy's optimum of that brute force."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.polynomial.hermite_e import hermegauss
from scipy.optimize import minimize
from scipy.special import ndtr

from app.trust.design import TrialLog
from app.trust.dynamics import (
    BASE_NODES,
    GRID,
    RATE_NODES,
    DynamicsFilter,
    DynamicsParams,
    TapeBatch,
    continuous_quantile,
)
from app.trust.dynamics_fit import PersonData, fit_dynamics, person_tape, run_trial
from app.trust.events import RelationalEvent
from app.trust.offline import window_bounds
from app.trust.outcomes import Exposure, Outcome
from tests.trust.conftest import ROBOTS, definition_statistics, dyad_of

E = RelationalEvent
PARAMS = DynamicsParams(
    theta={
        "baseline_inquire": -1.8,
        "baseline_instruct": -1.5,
        "inertia": 0.1,
        "reciprocity": -0.2,
        "command": 0.05,
        "trust": -2.5,
    },
    gains={"success": 0.1, "failure": -0.3, "comply": 0.04, "refuse": -0.15, "report": 0.02},
    relax_time=40.0,
    diffusion=0.02,
    change_rate=0.004,
    initial_sd=0.2,
    report_sd=0.1,
    rate_sd=0.4,
    baseline_mean=0.6,
    baseline_sd=0.15,
)


def _trial(tid: str, shift: float = 0.0) -> TrialLog:
    ev = [
        E(0.0, "H", "R1", "inquire"),
        E(1.0, "R1", "H", "report"),
        E(3.5 + shift, "H", "R2", "instruct"),
        E(4.5 + shift, "R2", "H", "refuse"),
        E(4.5 + shift, "H", "R2", "instruct"),  # a tie, after the refusal in log order
        E(10.0, "H", "R1", "instruct"),  # on a window boundary
        E(11.0, "R1", "H", "comply"),
        E(17.0, "H", "R2", "inquire"),
        E(18.0, "R2", "H", "report"),
        E(24.0, "H", "R1", "instruct"),
    ]
    outcomes = (Outcome(6.0, "R1", "success"), Outcome(19.0, "R2", "failure"))
    # seen idle: R2 within a stretch, R1 up to its success (a tie: the drain first), R1 across
    # a window end (10), R2 on it
    exposures = (
        Exposure(2.0 + shift, "R2", 1.5),
        Exposure(6.0, "R1", 2.0),
        Exposure(9.5, "R1", 0.5),
        Exposure(10.0, "R2", 3.0),
        Exposure(13.0, "R1", 7.5),
    )
    return TrialLog(tid, 0.0, 27.0, tuple(ev), outcomes, exposures)


# -- the definition, on the full joint state ---------------------------------------------------
def _interp(mapped):
    n = len(GRID)
    m = np.zeros((n, n))
    for j, x in enumerate(mapped):
        x = min(max(x, 0.0), 1.0)
        pos = x * (n - 1)
        lo = min(math.floor(pos), n - 2)
        w = pos - lo
        m[lo, j] += 1 - w
        m[lo + 1, j] += w
    return m


def _smooth(sd):
    n = len(GRID)
    if sd < 1e-9:
        return np.eye(n)
    k = np.array([[math.exp(-((a - b) ** 2) / (2 * sd * sd)) for b in GRID] for a in GRID])
    return k / k.sum(axis=0)


def _jump(a):
    return _interp([g + a * (1 - g) if a >= 0 else g + a * g for g in GRID])


def _relax(p, b, dt):
    keep = math.exp(-dt / p.relax_time)
    k = _smooth(p.diffusion * math.sqrt(dt)) @ _interp([b + (g - b) * keep for g in GRID])
    c = 1 - math.exp(-p.change_rate * dt)
    return (1 - c) * k + c / len(GRID)


def _report(y, sd):
    hi = math.inf if y + 0.05 >= 1 else y + 0.05
    lo = -math.inf if y - 0.05 <= 0 else y - 0.05
    return np.maximum(ndtr((hi - GRID) / sd) - ndtr((lo - GRID) / sd), 1e-300)


def _eta(history, theta, u):
    """theta . S_d + u for every dyad d, person offset u and trust pair (g1, g2), with the
    statistics of the definition (trust enters through its column, S_d's last)."""
    s0 = definition_statistics(history, 30.0, {"R1": 0.0, "R2": 0.0})
    out = np.zeros((4, len(u), len(GRID), len(GRID)))
    for d in range(4):
        g = GRID[:, None] if d < 2 else GRID[None, :]  # dyads 0, 1: R1; 2, 3: R2
        out[d] = (s0[d] @ theta) + theta[-1] * g[None] + u[:, None, None]
    return out


def _experience(p: DynamicsParams, seen: int) -> float:
    """1 / (1 + kappa n), n = sum of rho^i over the `seen` earlier outcomes (the definition)."""
    n = sum(p.experience_memory**i for i in range(seen))
    return 1.0 / (1.0 + p.experience * n)


def _stretch_factor(p: DynamicsParams, n_cmd: int, log_rates, hazard):
    """A stretch of one robot's commands: its N commands' summed log intensities and its
    integrated hazard over the state; Poisson, or the gamma burst factor integrated out; to the
    power of the command weight (the tempered likelihood)."""
    if p.dispersion is None:
        return np.exp(log_rates - hazard) ** p.command_weight
    phi = p.dispersion
    log_w = (
        math.lgamma(n_cmd + phi)
        - math.lgamma(phi)
        + phi * math.log(phi)
        - (n_cmd + phi) * np.log(phi + hazard)
    )
    return np.exp(log_rates + log_w) ** p.command_weight


def brute_force(
    p: DynamicsParams, trials, g0=None, reports=None, window=10.0, initial_at=None, trace=None
):
    """log p(data) and every window-end marginal, over state[u, b, g1, g2] from the definition.

    A robot's commands are taken in stretches (from one of its outcomes, or a window end, to
    the next), each stretch's likelihood over the state applied when it closes. The first
    trial's trust starts around ``b + initial_offset``; before each trial whose real start
    (``started_at``) is known, the state relaxes over the seconds since the previous trial's
    ``ended_at`` (the first: since `initial_at`, when `g0` was reported). With a list
    `trace`, the log evidence of the data up to each window end is appended to it."""
    xu, wu = hermegauss(RATE_NODES)
    xb, wb = hermegauss(BASE_NODES)
    u = p.rate_sd * xu
    b = np.clip(p.baseline_mean + p.baseline_sd * xb, 0, 1)
    theta = np.array([p.theta[n] for n in PARAMS.theta])
    state = np.zeros((RATE_NODES, BASE_NODES, len(GRID), len(GRID)))
    priors = []  # each baseline node's prior over the grid, and its sum
    for ib in range(BASE_NODES):
        centre = b[ib] + p.initial_offset
        prior = [math.exp(-((GRID[k] - centre) ** 2) / (2 * p.initial_sd**2)) for k in range(21)]
        priors.append((prior, sum(prior)))
    for iu, ib, i, j in itertools.product(*(range(s) for s in state.shape)):
        prior, z = priors[ib]
        state[iu, ib, i, j] = wu[iu] / wu.sum() * wb[ib] / wb.sum() * prior[i] * prior[j] / z**2
    log_z = 0.0
    marginals = []
    seen = [0, 0]  # outcomes of each robot seen so far (the person's, across trials)
    shape = (RATE_NODES, len(GRID), len(GRID))

    def observe(factor):  # factor over (u, b, g1, g2)
        nonlocal state, log_z
        state = state * factor
        total = state.sum()
        log_z += math.log(total)
        state = state / total

    def jump(r, kind):
        nonlocal state
        k = _jump(p.gain(kind) * _experience(p, seen[r]))
        seen[r] += 1
        state = (
            np.einsum("ik,ubkl->ubil", k, state) if r == 0 else np.einsum("jl,ubkl->ubkj", k, state)
        )

    # per robot, its open stretch (a window end closes each): its commands, their summed log
    # intensities and the integrated hazard, and the seconds it was seen idle
    n_cmd = [0, 0]
    idle = [0.0, 0.0]
    log_rates = [np.zeros(shape), np.zeros(shape)]
    hazard = [np.zeros(shape), np.zeros(shape)]

    def close(r):
        if n_cmd[r] or hazard[r].any():
            observe(_stretch_factor(p, n_cmd[r], log_rates[r], hazard[r])[:, None])
        n_cmd[r] = 0
        log_rates[r] = np.zeros(shape)
        hazard[r] = np.zeros(shape)
        if idle[r] > 0:  # the drain of the stretch: g -> g exp(-drain x), after its commands
            nonlocal state
            k = _interp([g * math.exp(-p.drain * idle[r]) for g in GRID])
            state = (
                np.einsum("ik,ubkl->ubil", k, state)
                if r == 0
                else np.einsum("jl,ubkl->ubkj", k, state)
            )
            idle[r] = 0.0

    if g0:
        observe(_report(g0["R1"], p.report_sd)[None, None, :, None])
        observe(_report(g0["R2"], p.report_sd)[None, None, None, :])

    def relax(dt):
        nonlocal state
        new = np.zeros_like(state)
        for ib in range(BASE_NODES):
            k = _relax(p, b[ib], dt)
            new[:, ib] = np.einsum("ik,jl,ukl->uij", k, k, state[:, ib])
        state = new

    previous_end = initial_at if g0 else None
    for n_trial, trial in enumerate(trials):
        if trial.started_at is not None and previous_end is not None:
            relax(trial.started_at - previous_end)  # the time between: nothing seen
        previous_end = trial.ended_at
        events = list(trial.events)
        bounds = window_bounds(trial.start, trial.end, window)
        # the pieces: (time, kind, payload) in the filter's order
        marks = sorted(
            [(e.time, 0, n) for n, e in enumerate(events)]
            + [(o.time, 1, o) for o in trial.outcomes]
            + [(x.time, -1, x) for x in trial.exposures]
            + [(t, 2, None) for t in bounds],
            key=lambda x: (x[0], x[1]),
        )
        last = trial.start
        win_start = trial.start
        for t, kind, item in marks:
            # exposure over (last, t] with the statistics after the events up to `last`
            if t > last:
                eta = _eta([e for e in events if e.time <= last], theta, u)  # (4, U, G, G)
                for r in (0, 1):
                    hazard[r] = hazard[r] + (t - last) * np.exp(eta[2 * r : 2 * r + 2]).sum(axis=0)
                last = t
            if kind == -1:
                idle[ROBOTS.index(item.robot)] += item.seconds
            elif kind == 0:
                e = events[item]
                d = dyad_of(e)
                if d is not None:
                    n_cmd[d // 2] += 1
                    log_rates[d // 2] = log_rates[d // 2] + _eta(events[:item], theta, u)[d]
                if e.receiver == "H" and e.type in ("comply", "refuse", "report", "repair"):
                    r = ROBOTS.index(e.sender)
                    close(r)
                    jump(r, e.type)
            elif kind == 1:
                r = ROBOTS.index(item.robot)
                close(r)
                jump(r, item.kind)
            else:
                if t <= win_start:
                    continue
                close(0)
                close(1)
                relax(t - win_start)
                win_start = t
                tot = state.sum()
                marginals.append((state.sum(axis=(0, 1, 3)) / tot, state.sum(axis=(0, 1, 2)) / tot))
                if trace is not None:
                    trace.append(log_z + math.log(tot))
        if reports and reports[n_trial]:
            y = reports[n_trial]
            observe(_report(y["R1"], p.report_sd)[None, None, :, None])
            observe(_report(y["R2"], p.report_sd)[None, None, None, :])
    return log_z, marginals


@pytest.fixture(scope="module")
def two_trials():
    return [_trial("a"), _trial("b", shift=0.5)]


def _run(p, trials, g0=None, reports=None):
    filt = DynamicsFilter(p, ROBOTS, record=True)
    marg = []
    for k, trial in enumerate(trials):
        filt.start_trial(trial.trial, trial.start, g0 if k == 0 else None)
        run_trial(filt, trial, 10.0, lambda t, res: marg.append(tuple(r.posterior for r in res)))
        if reports and reports[k]:
            filt.observe_report(reports[k])
    return filt, marg


#: the extensions: bursts of commands (a gamma factor per stretch) and gains that shrink with
#: experience
EXTENDED = PARAMS.replace(dispersion=1.7, experience=0.4, experience_memory=0.8)
#: the command likelihood tempered (each stretch's factor to a power below 1), and switched off
TEMPERED = EXTENDED.replace(command_weight=0.35)
OUTCOMES_ONLY = PARAMS.replace(command_weight=0.0)
#: trust drained while a robot is seen idle
IDLE = EXTENDED.replace(drain=0.04)
IDLE_ONLY = OUTCOMES_ONLY.replace(drain=0.02)
CASES = [PARAMS, EXTENDED, TEMPERED, OUTCOMES_ONLY, IDLE, IDLE_ONLY]
CASE_IDS = [
    "poisson",
    "bursts+experience",
    "tempered",
    "outcomes-only",
    "idle-drain",
    "idle-drain-outcomes-only",
]


@pytest.mark.parametrize("params", CASES, ids=CASE_IDS)
def test_filter_equals_the_joint_brute_force(two_trials, params):
    g0 = {"R1": 0.7, "R2": 0.3}
    reports = [{"R1": 0.8, "R2": 0.2}, None]
    log_z, want = brute_force(params, two_trials, g0, reports)
    filt, got = _run(params, two_trials, g0, reports)
    assert filt.log_evidence == pytest.approx(log_z, abs=1e-9)
    assert len(got) == len(want) == 6
    for (g1, g2), (w1, w2) in zip(got, want, strict=True):
        np.testing.assert_allclose(g1, w1, atol=1e-10)
        np.testing.assert_allclose(g2, w2, atol=1e-10)
    # the batch the fit uses gives the same evidence
    tape = filt.tape
    assert TapeBatch([tape], 2).log_evidence(params) == pytest.approx(log_z, abs=1e-9)


@pytest.mark.parametrize("params", CASES, ids=CASE_IDS)
def test_batch_equals_each_persons_filter(two_trials, params):
    people = [
        PersonData("x", two_trials, [{"R1": 0.8, "R2": 0.2}, {"R1": 0.6, "R2": 0.1}]),
        PersonData("y", two_trials[:1], [None], initial={"R1": 0.4, "R2": 0.9}),
    ]
    tapes = [person_tape(params, p) for p in people]
    each = [_run(params, p.trials, p.initial, p.reports)[0].log_evidence for p in people]
    batch = TapeBatch(tapes, 2).log_evidence(params, per_person=True)
    np.testing.assert_allclose(batch, each, atol=1e-9)


def test_outcomes_only_ignores_the_commands(two_trials):
    """command_weight 0: the posterior is the same whatever the commands were."""
    g0 = {"R1": 0.7, "R2": 0.3}
    quiet = [
        TrialLog(
            t.trial,
            t.start,
            t.end,
            tuple(e for e in t.events if e.sender != "H"),  # the robots' messages only
            t.outcomes,
        )
        for t in two_trials
    ]
    _, with_commands = _run(OUTCOMES_ONLY, two_trials, g0)
    _, without = _run(OUTCOMES_ONLY, quiet, g0)
    for a, b in zip(with_commands, without, strict=True):
        np.testing.assert_allclose(a[0], b[0], atol=1e-14)
        np.testing.assert_allclose(a[1], b[1], atol=1e-14)
    _, weighted = _run(PARAMS, two_trials, g0)
    assert not np.allclose(weighted[-1][0], with_commands[-1][0])


def test_report_predictive_is_the_evidence_ratio(two_trials):
    """log p(reports | the rest) = log p(all) - log p(all but the reports), by brute force."""
    from app.trust.dynamics_fit import report_log_predictive

    reports = [{"R1": 0.8, "R2": 0.2}, {"R1": 0.5, "R2": 0.4}]
    g0 = {"R1": 0.7, "R2": 0.3}
    person = PersonData("x", two_trials, reports, initial=g0)
    for params in (PARAMS, TEMPERED):
        got = report_log_predictive(params, [person])
        full, _ = brute_force(params, two_trials, g0, reports)
        rest, _ = brute_force(params, two_trials, g0, None)
        assert got[0] == pytest.approx(full - rest, abs=1e-9)
        assert got[0] < 0


@pytest.mark.parametrize("refit", [False, True], ids=["filtered", "refitted"])
def test_command_weight_is_chosen_by_held_out_reports(two_trials, refit):
    """Each weight's score is the brute-force log predictive of the held-out person's reports
    under the fit of the other person (at that weight, or at 1 and filtered at it); the best
    weight wins and the result is everyone's fit at it."""
    from app.trust.dynamics_fit import choose_command_weight

    people = [
        PersonData("x", two_trials[:1], [{"R1": 0.8, "R2": 0.3}]),
        PersonData("y", two_trials[1:], [{"R1": 0.3, "R2": 0.6}]),
    ]
    names = ["trust", "report_sd"]
    kw = {"population": PARAMS, "free_names": names, "standard_errors": False}
    choice = choose_command_weight(
        people,
        weights=(0.0, 0.5, 1.0),
        folds=2,
        refit=refit,
        free_names=names,
        max_iter=50,
        population=PARAMS,
    )
    # the fold logic by hand, the predictive by brute force
    assert choice.folds == 2 and set(choice.scores) == {0.0, 0.5, 1.0}
    for w, got in choice.scores.items():
        want = 0.0
        for k in (0, 1):
            train, test = people[1 - k], people[k]
            if refit:
                params = fit_dynamics([train], command_weight=w, max_iter=50, **kw).params
            else:
                params = fit_dynamics([train], max_iter=50, **kw).params
                params = params.replace(command_weight=w)
            full, _ = brute_force(params, test.trials, None, test.reports)
            rest, _ = brute_force(params, test.trials, None, None)
            want += full - rest
        assert got == pytest.approx(want, abs=1e-6), w
    assert choice.weight == max(choice.scores, key=lambda w: (choice.scores[w], w))
    assert choice.fit.params.command_weight == choice.weight
    assert choice.to_dict()["command_weight"] == choice.weight


def test_band_is_the_quantile_of_the_cell_spread_law():
    post = np.zeros(21)
    post[10] = 1.0  # all mass at 0.5: uniform on [0.475, 0.525]
    assert continuous_quantile(post, 0.1) == pytest.approx(0.48)
    assert continuous_quantile(post, 0.9) == pytest.approx(0.52)


# -- the fit -----------------------------------------------------------------------------------
@pytest.mark.slow
def test_fit_equals_scipys_optimum_of_the_brute_force(two_trials):
    from app.trust.dynamics_fit import free_parameters, kinds_seen, params_from

    people = [
        PersonData("x", two_trials[:1], [{"R1": 0.8, "R2": 0.3}]),
        PersonData("y", two_trials[1:], [{"R1": 0.6, "R2": 0.5}]),
    ]
    names = ["trust", "gain_failure", "report_sd"]
    fit = fit_dynamics(people, population=PARAMS, free_names=names, standard_errors=True)
    # the reference optimises what the fit kept free: the parameters it found identified
    # (those it did not are held at their population value in both)
    free = [
        f
        for f in free_parameters(PARAMS, kinds_seen(people))
        if f.name in names and fit.identified[f.name]
    ]
    assert free, fit.reason

    def objective(z):
        values = {f.name: f.from_z(zi) for f, zi in zip(free, z, strict=True)}
        prior = sum(
            0.5 * ((zi - f.to_z(f.centre)) / f.prior_sd) ** 2 for f, zi in zip(free, z, strict=True)
        )
        params = params_from(PARAMS, free, values)
        return -sum(brute_force(params, p.trials, None, p.reports)[0] for p in people) + prior

    z0 = np.array([f.to_z(f.centre) for f in free])
    ref = minimize(objective, z0, method="Nelder-Mead", options={"xatol": 1e-7, "fatol": 1e-10})
    for f, z in zip(free, ref.x, strict=True):
        assert fit.estimate[f.name] == pytest.approx(f.from_z(z), abs=2e-4), f.name
    assert -fit.log_posterior == pytest.approx(ref.fun, abs=1e-6)
    for name in names:
        if not fit.identified[name]:
            assert fit.estimate[name] == next(
                f.centre for f in free_parameters(PARAMS, kinds_seen(people)) if f.name == name
            )
    # every parameter not named is held at the population value, and says so
    assert fit.source["relax_time"] == "population" and not fit.identified["relax_time"]
    assert fit.source["gain_repair"] == "population"
    assert "no such outcome" in fit.reason["gain_repair"]
    d = fit.to_dict()
    assert "gain_repair" in d["not_identified"] and set(d["person_estimates"]) == {"x", "y"}


def test_drain_fit_equals_the_brute_force_optimum(two_trials):
    """The idle drain alone fitted (MAP, log scale, its prior) against a bounded scalar
    optimum of the brute-force marginal likelihood; and it is a parameter only when some
    trial shows a robot idle."""
    from scipy.optimize import minimize_scalar

    from app.trust.dynamics_fit import DRAIN_CENTRE, DRAIN_PRIOR_SD, free_parameters, kinds_seen

    people = [
        PersonData("x", two_trials[:1], [{"R1": 0.3, "R2": 0.4}]),
        PersonData("y", two_trials[1:], [{"R1": 0.2, "R2": 0.6}]),
    ]
    fit = fit_dynamics(people, population=PARAMS, free_names=["drain"], standard_errors=False)

    def objective(z):
        p = PARAMS.replace(drain=math.exp(z))
        prior = 0.5 * ((z - math.log(DRAIN_CENTRE)) / DRAIN_PRIOR_SD) ** 2
        return -sum(brute_force(p, q.trials, None, q.reports)[0] for q in people) + prior

    ref = minimize_scalar(objective, bounds=(-12, 1), method="bounded", options={"xatol": 1e-9})
    assert fit.estimate["drain"] > 0.02  # the reports fell: the data want a drain
    assert math.log(fit.estimate["drain"]) == pytest.approx(ref.x, abs=1e-3)
    assert -fit.log_posterior == pytest.approx(ref.fun, abs=1e-7)
    assert fit.params.drain == fit.estimate["drain"]
    plain = [
        PersonData(p.pid, [replace(t, exposures=()) for t in p.trials], p.reports) for p in people
    ]
    assert "drain" not in {f.name for f in free_parameters(PARAMS, kinds_seen(plain))}
    assert "drain" not in fit_dynamics(plain, population=PARAMS, standard_errors=False).estimate


def test_a_coefficient_the_data_cannot_tell_is_the_population_value(two_trials):
    people = [PersonData("x", two_trials[:1], [{"R1": 0.8, "R2": 0.3}])]
    # one person, ten commands: the rate spread between people cannot be learned from one person
    fit = fit_dynamics(people, population=PARAMS, free_names=["trust", "rate_sd"])
    assert not fit.identified["rate_sd"]
    assert fit.estimate["rate_sd"] == PARAMS.rate_sd
    assert "did not halve" in fit.reason["rate_sd"] or "flat" in fit.reason["rate_sd"]
    assert "population" in fit.summary()


# -- the command line --------------------------------------------------------------------------
@pytest.mark.slow
def test_fit_and_infer_on_files(two_trials, tmp_path, capsys):
    import csv
    import json

    from app.cli import main
    from app.trust.io import write_exposures, write_outcomes

    trials = [two_trials[0], _trial("c", shift=1.0)]
    with open(tmp_path / "events.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", "time", "sender", "receiver", "type"])
        for t in trials:
            for e in t.events:
                w.writerow([t.trial, e.time, e.sender, e.receiver, e.type])
    (tmp_path / "trials.csv").write_text("trial,start,end\na,0,27\nc,0,27\n")
    (tmp_path / "trust.csv").write_text(
        "trial,receiver,trust\na,R1,0.8\na,R2,0.3\nc,R1,0.6\nc,R2,0.5\n"
    )
    write_outcomes(tmp_path / "outcomes.csv", trials)
    write_exposures(tmp_path / "exposures.csv", trials)
    files = [
        str(tmp_path / "events.csv"),
        "--trials",
        str(tmp_path / "trials.csv"),
        "--trust",
        str(tmp_path / "trust.csv"),
        "--outcomes",
        str(tmp_path / "outcomes.csv"),
        "--exposures",
        str(tmp_path / "exposures.csv"),
    ]
    assert main(["fit", *files, "--model", "trust-dynamics"]) == 0
    out, err = capsys.readouterr()
    fit = json.loads(out)
    assert fit["model"] == "trust-dynamics" and "gain_repair" in fit["not_identified"]
    assert "drain" in fit["estimate"]  # the exposures make the idle drain a parameter
    assert "population" in err  # the summary names what the data could not tell
    (tmp_path / "params.json").write_text(out)
    (tmp_path / "g0.csv").write_text("receiver,trust\nR1,0.8\nR2,0.3\n")
    files[4] = str(tmp_path / "g0.csv")
    code = main(
        ["infer", *files, "--theta", str(tmp_path / "params.json"), "--model", "recommended"]
    )
    assert code == 0
    rows = list(csv.DictReader(capsys.readouterr().out.splitlines()))
    # the API on the same data gives the same means (the file's trials are one person)
    from app.trust.dynamics_cli import read_params

    params = read_params(str(tmp_path / "params.json"))
    _, marg = _run(params, trials, {"R1": 0.8, "R2": 0.3})
    means = [float(m @ GRID) for pair in marg for m in pair]
    assert [float(r["trust_mean"]) for r in rows] == pytest.approx(means, abs=1e-12)
    assert main(["fit", *files[:5], "--outcomes", str(tmp_path / "outcomes.csv")]) == 2
    assert "needs --model trust-dynamics" in capsys.readouterr().err
    assert main(["fit", *files[:5], "--exposures", str(tmp_path / "exposures.csv")]) == 2
    assert "--exposures needs --model trust-dynamics" in capsys.readouterr().err


# -- where trust starts, and the time between trials -------------------------------------------
#: the two trials with their real times: 30 s after the report before them, 60 s apart
TIMED = [
    replace(_trial("a"), started_at=100.0, ended_at=127.0),
    replace(_trial("b", shift=0.5), started_at=187.0, ended_at=214.0),
]


@pytest.mark.parametrize(
    "params",
    [PARAMS.replace(initial_offset=-0.2), IDLE.replace(initial_offset=0.15)],
    ids=["poisson", "idle-drain+extensions"],
)
def test_initial_offset_and_the_time_between_trials_equal_the_joint_brute_force(params):
    from app.trust.dynamics_fit import trial_gaps

    g0 = {"R1": 0.7, "R2": 0.3}
    reports = [{"R1": 0.8, "R2": 0.2}, None]
    log_z, want = brute_force(params, TIMED, g0, reports, initial_at=70.0)
    gaps = trial_gaps(TIMED, 70.0)
    assert gaps == [30.0, 60.0]
    filt = DynamicsFilter(params, ROBOTS, record=True)
    got = []
    for k, trial in enumerate(TIMED):
        filt.start_trial(trial.trial, trial.start, g0 if k == 0 else None, gaps[k])
        run_trial(filt, trial, 10.0, lambda t, res: got.append(tuple(r.posterior for r in res)))
        if reports[k]:
            filt.observe_report(reports[k])
    assert filt.log_evidence == pytest.approx(log_z, abs=1e-9)
    assert len(got) == len(want) == 6
    for (g1, g2), (w1, w2) in zip(got, want, strict=True):
        np.testing.assert_allclose(g1, w1, atol=1e-10)
        np.testing.assert_allclose(g2, w2, atol=1e-10)
    # the fit's tape (person_tape takes the same gaps) and its batch give the same evidence
    person = PersonData("x", TIMED, reports, initial=g0, initial_at=70.0)
    tape = person_tape(params, person)
    assert tape == filt.tape
    assert TapeBatch([tape], 2).log_evidence(params) == pytest.approx(log_z, abs=1e-9)
    # both matter: without the times (nothing between trials), or with the start at the set
    # point, the evidence is another
    untimed, _ = brute_force(params, [replace(t, started_at=None) for t in TIMED], g0, reports)
    assert abs(untimed - log_z) > 1e-3
    at_set_point, _ = brute_force(
        params.replace(initial_offset=0.0), TIMED, g0, reports, 10.0, 70.0
    )
    assert abs(at_set_point - log_z) > 1e-3


def test_the_time_between_trials_is_read_from_their_timestamps():
    from app.trust.design import gap_between
    from app.trust.dynamics_fit import trial_gaps

    assert trial_gaps(TIMED) == [0.0, 60.0]  # nothing known before the first trial
    assert trial_gaps([replace(t, started_at=None, ended_at=None) for t in TIMED]) == [0.0, 0.0]
    with pytest.raises(ValueError, match="before"):
        gap_between(200.0, TIMED[1])  # a clock that runs backwards
    with pytest.raises(ValueError, match="gap"):
        DynamicsFilter(PARAMS, ROBOTS).start_trial("a", 0.0, None, -1.0)
    with pytest.raises(ValueError, match="initial_offset"):
        PARAMS.replace(initial_offset=1.5)
    # parameters written before the offset existed still load (the model without it)
    old = {k: v for k, v in PARAMS.to_dict().items() if k != "initial_offset"}
    assert DynamicsParams.from_dict(old).initial_offset == 0.0
    back = DynamicsParams.from_dict(PARAMS.replace(initial_offset=-0.1).to_dict())
    assert back.to_dict() == PARAMS.replace(initial_offset=-0.1).to_dict()


def _timed_files(folder, trials_csv: str) -> list[str]:
    """TIMED as the files `sartrust infer` reads, with `trials_csv` as the trials file."""
    from app.trust.io import write_events, write_exposures, write_outcomes

    write_events(folder / "events.csv", TIMED)
    write_outcomes(folder / "outcomes.csv", TIMED)
    write_exposures(folder / "exposures.csv", TIMED)
    (folder / "trials.csv").write_text(trials_csv)
    (folder / "g0.csv").write_text("receiver,trust\nR1,0.7\nR2,0.3\n")
    (folder / "params.json").write_text(__import__("json").dumps(IDLE.to_dict()))
    return [
        str(folder / "events.csv"),
        "--trials",
        str(folder / "trials.csv"),
        "--trust",
        str(folder / "g0.csv"),
        "--theta",
        str(folder / "params.json"),
        "--model",
        "trust-dynamics",
        "--outcomes",
        str(folder / "outcomes.csv"),
        "--exposures",
        str(folder / "exposures.csv"),
    ]


#: TIMED's trials file as a study export writes it (ISO 8601 UTC; created_at is when the
#: live controller measures the gap to) and as seconds on the person's clock
TIMED_ISO = (
    "trial,start,end,created_at,started_at,ended_at\n"
    "a,0,27,2026-05-01T10:01:40.000000+00:00,2026-05-01T10:01:41.5+00:00,"
    "2026-05-01T10:02:07.000000+00:00\n"
    "b,0,27,2026-05-01T10:03:07.000000+00:00,,2026-05-01T10:03:34+00:00\n"
)
TIMED_SECONDS = "trial,start,end,created_at,ended_at\na,0,27,100,127\nb,0,27,187,214\n"


def test_infer_reads_the_time_between_trials_from_the_trials_file(tmp_path, capsys):
    """`sartrust infer --model trust-dynamics` relaxes trust over the trials file's created_at
    minus the previous trial's ended_at (and from --reported-at before the first), as the
    filter given those gaps does: ISO times (an export's) and seconds alike; a file without
    the columns is the model with nothing between trials."""
    import csv

    from app.cli import main
    from app.trust.dynamics_fit import trial_gaps

    g0 = {"R1": 0.7, "R2": 0.3}

    def api(gaps):
        filt = DynamicsFilter(IDLE, ROBOTS)
        means = []
        for k, trial in enumerate(TIMED):
            filt.start_trial(trial.trial, trial.start, g0 if k == 0 else None, gaps[k])
            run_trial(filt, trial, 10.0, lambda t, res: means.extend(r.trust_mean for r in res))
        return means

    def cli(trials_csv, *extra):
        folder = tmp_path / str(len(list(tmp_path.iterdir())))
        folder.mkdir()
        code = main(["infer", *_timed_files(folder, trials_csv), *extra])
        out, err = capsys.readouterr()
        assert code == 0, err
        return [float(r["trust_mean"]) for r in csv.DictReader(out.splitlines())]

    timed = api(trial_gaps(TIMED, 70.0))  # 30 s after the report, 60 s between the trials
    untimed = api([0.0, 0.0])
    assert max(abs(a - b) for a, b in zip(timed, untimed, strict=True)) > 1e-3
    at = "2026-05-01T10:01:10+00:00"
    assert cli(TIMED_ISO, "--reported-at", at) == pytest.approx(timed, abs=1e-12)
    assert cli(TIMED_SECONDS, "--reported-at", "70") == pytest.approx(timed, abs=1e-12)
    # without --reported-at nothing is known before the first trial; without the columns
    # nothing between any
    assert cli(TIMED_ISO) == pytest.approx(api(trial_gaps(TIMED)), abs=1e-12)
    assert cli("trial,start,end\na,0,27\nb,0,27\n") == pytest.approx(untimed, abs=1e-12)
    # an empty cell is a time not known: no gap before b
    blank = TIMED_SECONDS.replace(",127\n", ",\n")
    assert cli(blank, "--reported-at", "70") == pytest.approx(api([30.0, 0.0]), abs=1e-12)


@pytest.mark.parametrize(
    ("trials_csv", "extra", "message"),
    [
        (
            TIMED_ISO.replace("10:03:07.000000", "10:03:07.x"),
            (),
            "trials.csv, line 3: created_at '2026-05-01T10:03:07.x+00:00' is neither seconds nor an ISO 8601 time",
        ),
        (
            TIMED_SECONDS.replace(",127\n", ",99\n"),
            (),
            "trials.csv, line 2: ended_at is 1 s before created_at (trial a)",
        ),
        (
            TIMED_SECONDS.replace(",127\n", ",2026-05-01T10:02:07+00:00\n"),
            (),
            "mix seconds and ISO 8601 times",
        ),
        (TIMED_SECONDS.replace(",187,", ",120,"), (), "trial b starts at 120.0, before 127.0"),
        (
            TIMED_ISO,
            ("--reported-at", "yesterday"),
            "--reported-at 'yesterday' is neither seconds nor an ISO 8601 time",
        ),
        (
            "trial,start,end\na,0,27\nb,0,27\n",
            ("--reported-at", "70"),
            "--reported-at needs the trials file's created_at and ended_at columns",
        ),
    ],
    ids=[
        "malformed",
        "ends-before-it-began",
        "mixed",
        "backwards",
        "bad-reported-at",
        "no-columns",
    ],
)
def test_infer_names_the_row_of_a_bad_time(tmp_path, capsys, trials_csv, extra, message):
    from app.cli import main

    assert main(["infer", *_timed_files(tmp_path, trials_csv), *extra]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert message in err


def test_the_papers_model_refuses_reported_at_and_its_fit_reads_an_export_trials_file(
    tmp_path, capsys
):
    """--reported-at is the trust-dynamics model's; the paper's fit and infer read a trials
    file with the timestamps as they read one without."""
    import json

    from app.cli import main

    files = _timed_files(tmp_path, TIMED_ISO)
    paper = files[:5]
    assert main(["infer", *paper, "--theta", files[6], "--reported-at", "70"]) == 2
    assert "--reported-at needs --model trust-dynamics" in capsys.readouterr().err
    (tmp_path / "trust.csv").write_text("receiver,trust\nR1,0.7\nR2,0.3\n")
    fits = []
    for trials_csv in (TIMED_ISO, "trial,start,end\na,0,27\nb,0,27\n"):
        (tmp_path / "trials.csv").write_text(trials_csv)
        assert main(["fit", *paper]) == 0
        fits.append(json.loads(capsys.readouterr().out))
    assert fits[0] == fits[1]


def test_initial_offset_fit_equals_the_brute_force_optimum(two_trials):
    """The offset of the first trial's trust from the set point, fitted alone (MAP, its normal
    prior of sd 0.25 around 0) on a pilot of one game per person with a report after it,
    against a bounded scalar optimum of the brute-force marginal likelihood."""
    from scipy.optimize import minimize_scalar

    from app.trust.dynamics_fit import SCALAR_PRIORS

    kind, sd = SCALAR_PRIORS["initial_offset"]
    assert kind == "identity"
    people = [
        PersonData("x", two_trials[:1], [{"R1": 0.2, "R2": 0.3}]),
        PersonData("y", two_trials[1:], [{"R1": 0.3, "R2": 0.2}]),
        PersonData("z", two_trials[:1], [{"R1": 0.4, "R2": 0.3}]),
    ]
    fit = fit_dynamics(
        people, population=PARAMS, free_names=["initial_offset"], standard_errors=False
    )

    def objective(x):
        p = PARAMS.replace(initial_offset=x)
        prior = 0.5 * (x / sd) ** 2
        return -sum(brute_force(p, q.trials, None, q.reports)[0] for q in people) + prior

    ref = minimize_scalar(objective, bounds=(-0.9, 0.9), method="bounded", options={"xatol": 1e-9})
    assert fit.estimate["initial_offset"] < -0.05  # reports below the set point of 0.6
    assert fit.estimate["initial_offset"] == pytest.approx(ref.x, abs=1e-4)
    assert -fit.log_posterior == pytest.approx(ref.fun, abs=1e-7)
    assert fit.params.initial_offset == fit.estimate["initial_offset"]


# -- the optimiser: restarted until it stops improving -----------------------------------------
def test_converge_restarts_until_a_run_stops_improving_and_says_when_it_did_not():
    """_converge on Rosenbrock's valley from its classic start: a run of 10 L-BFGS-B iterations
    stops far short; restarted from where each stopped the runs reach the minimum (1, 1) and say
    converged. Runs of two iterations within a budget of 20 cannot reach it, and say not
    converged; nor do runs that end at their cap, however little they gain."""
    from scipy.optimize import rosen

    from app.trust.dynamics_fit import MAX_RUNS, RESTART_TOL, _converge

    z0 = np.array([-1.2, 1.0])
    one = minimize(rosen, z0, method="L-BFGS-B", options={"maxiter": 10})
    assert one.fun > 1.0  # one run stops short
    opt = _converge(rosen, z0, 200, run_iter=10)
    assert opt.converged and 2 < opt.runs < MAX_RUNS
    assert opt.fun < RESTART_TOL and opt.fun == rosen(opt.x)
    assert opt.x == pytest.approx([1.0, 1.0], abs=1e-3)
    assert _converge(rosen, z0, 200).converged  # one run to the end, one to confirm it
    short = _converge(rosen, z0, 20, run_iter=2)
    assert not short.converged and short.runs == 10
    assert short.fun > 0.1 and short.fun == rosen(short.x)
    capped = _converge(rosen, z0, 200, run_iter=3)  # the last runs gain < RESTART_TOL each
    assert not capped.converged and capped.runs == MAX_RUNS


#: a pilot of five people (one game each) and the free parameters of the tests below
PILOT_NAMES = ["trust", "gain_success", "gain_failure", "report_sd", "relax_time", "diffusion"]


def _pilot(two_trials):
    reports = [(0.8, 0.3), (0.6, 0.5), (0.7, 0.2), (0.5, 0.4), (0.9, 0.35)]
    return [
        PersonData(f"p{i}", two_trials[i % 2 : i % 2 + 1], [{"R1": a, "R2": b}])
        for i, (a, b) in enumerate(reports)
    ]


def test_fit_reaches_the_optimum_where_one_lbfgsb_run_stops_short(two_trials):
    """The fit at 3 L-BFGS-B iterations per run (one run stops well short of the optimum)
    equals the best of independent Powell and Nelder-Mead optima with tiny tolerances from
    three starts, of the same log posterior written out here (the model's evidence, equal to
    the brute force above, plus the normal priors on the unconstrained scale): in the log
    posterior to 2e-3 (the restart tolerance is 1e-3) and in every estimate to 0.02 on its
    unconstrained scale."""
    from app.trust.dynamics_fit import free_parameters, kinds_seen, params_from

    people = _pilot(two_trials)
    free = [f for f in free_parameters(PARAMS, kinds_seen(people)) if f.name in PILOT_NAMES]
    assert [f.name for f in free] == [n for n in [f.name for f in free] if n in PILOT_NAMES]
    tapes = [person_tape(PARAMS, p, ROBOTS) for p in people]
    batch = TapeBatch(tapes, len(ROBOTS))

    def objective(z):
        values = {f.name: f.from_z(zi) for f, zi in zip(free, z, strict=True)}
        prior = sum(
            0.5 * ((zi - f.to_z(f.centre)) / f.prior_sd) ** 2 for f, zi in zip(free, z, strict=True)
        )
        return -batch.log_evidence(params_from(PARAMS, free, values)) + prior

    centre = np.array([f.to_z(f.centre) for f in free])
    sd = np.array([f.prior_sd for f in free])
    refs = []
    for k, shift in enumerate([0.0, 0.5, -0.5]):
        start = centre + shift * sd * np.where(np.arange(len(free)) % 2, 1.0, -1.0)
        method = "Powell" if k % 2 == 0 else "Nelder-Mead"
        opts = (
            {"xtol": 1e-8, "ftol": 1e-12, "maxfev": 20000}
            if method == "Powell"
            else {"xatol": 1e-8, "fatol": 1e-12, "maxfev": 20000, "adaptive": True}
        )
        refs.append(minimize(objective, start, method=method, options=opts))
    ref = min(refs, key=lambda r: r.fun)
    assert max(r.fun for r in refs) - ref.fun < 1e-3  # the starts agree: one optimum

    one = minimize(objective, centre, method="L-BFGS-B", options={"maxiter": 3})
    assert one.fun - ref.fun > 0.01  # one run of 3 iterations stops short

    fit = fit_dynamics(
        people, population=PARAMS, free_names=PILOT_NAMES, standard_errors=False, run_iter=3
    )
    assert fit.converged and fit.runs > 2
    assert -fit.log_posterior == pytest.approx(ref.fun, abs=2e-3)
    assert -fit.log_posterior >= ref.fun - 1e-6  # no better than the optimum
    for f, z in zip(free, ref.x, strict=True):
        assert f.to_z(fit.estimate[f.name]) == pytest.approx(z, abs=0.02), f.name
    assert fit.to_dict()["runs"] == fit.runs


def test_fit_does_not_depend_on_the_order_of_the_pilots_people(two_trials):
    """The same pilot fitted in three orders of its people (with the standard errors and the
    refit without the parameters they cannot tell): the same log posterior to 2e-3, the same
    parameters kept, and every estimate the same to 0.02 on its unconstrained scale. (On a pilot
    this small one run is order-invariant too; on a large one the order's rounding steers where a
    single run stops, which the restarts take out.)"""
    from app.trust.dynamics_fit import free_parameters, kinds_seen

    people = _pilot(two_trials)
    orders = [people, people[::-1], [people[i] for i in (2, 0, 4, 1, 3)]]
    fits = [fit_dynamics(p, population=PARAMS, free_names=PILOT_NAMES, run_iter=3) for p in orders]
    free = {f.name: f for f in free_parameters(PARAMS, kinds_seen(people))}
    first = fits[0]
    for fit in fits:
        assert fit.converged
        assert fit.log_posterior == pytest.approx(first.log_posterior, abs=2e-3)
        assert fit.identified == first.identified
        for name in PILOT_NAMES:
            f = free[name]
            assert f.to_z(fit.estimate[name]) == pytest.approx(
                f.to_z(first.estimate[name]), abs=0.02
            ), name
