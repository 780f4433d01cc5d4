"""Model extensions (app.trust.model, the filter's drift models and probe) against references:
the fit against statsmodels' Poisson GLM, the filter against a brute-force grid posterior from
the definition, the statistics against their definition; and the paper's model unchanged."""

import itertools
import math

import numpy as np
import pytest
import statsmodels.api as sm
from hypothesis import given, settings

from app.trust.design import TrialLog, build_design
from app.trust.events import RelationalEvent
from app.trust.filter import TrustFilter
from app.trust.fit import fit_brem
from app.trust.grounding import fit_trials, ground
from app.trust.model import ModelSpec, spec_of_theta
from app.trust.offline import run_filter, window_bounds
from app.trust.priors import prior_distribution
from app.trust.risk import GRID
from app.trust.simulate import simulate_trials
from app.trust.statistics import StatisticsTracker

from .conftest import ROBOTS, THETA, definition_statistics, dyad_of
from .test_path import events_strategy

E = RelationalEvent
TYPED = ModelSpec("type_specific")
ALL = ModelSpec("type_specific", ("recency", "refusal"))
MODELS = [ModelSpec(), TYPED, ModelSpec("shared", ("recency", "refusal")), ALL]


def extended_statistics(history, memory, trust, model):
    """Statistics (n_dyads, len(model.names)) after the last event of `history`, by definition."""
    base = definition_statistics(history, memory, trust)
    t_n = history[-1].time if history else 0.0
    rows = []
    for d, (robot, kind) in enumerate(itertools.product(ROBOTS, ("inquire", "instruct"))):
        row = list(base[d, :5])
        for name in model.statistics:
            if name == "recency":
                asked = [
                    e.time
                    for e in history
                    if (e.sender, e.receiver, e.type) == ("H", robot, "inquire")
                ]
                row.append(1.0 / (1.0 + t_n - max(asked)) if asked else 0.0)
            else:
                row.append(
                    sum(
                        e.weight
                        for e in history
                        if t_n - memory < e.time <= t_n
                        and (e.sender, e.receiver, e.type) == (robot, "H", "refuse")
                    )
                )
        if model.typed:
            row += [trust[robot] * (kind == "inquire"), trust[robot] * (kind == "instruct")]
        else:
            row.append(trust[robot])
        rows.append(row)
    return np.array(rows)


@pytest.fixture(scope="module")
def practice_log():
    """Practice trials with robot replies that include refusals, trusts varying by trial."""
    theta = np.array([-1.6, -1.9, 0.05, -0.1, 0.05, -1.2])
    trust = {
        str(i + 1): ({"R1": 0.9, "R2": 0.2} if i % 2 == 0 else {"R1": 0.15, "R2": 0.75})
        for i in range(10)
    }
    return simulate_trials(theta, trust, np.random.default_rng(5), duration=200.0), trust


# -- statistics ------------------------------------------------------------------------------
@settings(max_examples=150, deadline=None)
@given(raw=events_strategy)
def test_extra_statistics_path_incremental_and_definition_agree(raw):
    events = [E(t / 10, s, r, k, w) for t, s, r, k, w in sorted(raw, key=lambda x: x[0])]
    extra = ("recency", "refusal")
    batch = StatisticsTracker(ROBOTS, memory=10.0, extra=extra).path(events)
    tracker = StatisticsTracker(ROBOTS, memory=10.0, extra=extra)
    theta = np.array([*THETA[:5], 0.7, -0.3])
    for n, event in enumerate(events, start=1):
        tracker.add(event)
        expected = extended_statistics(
            events[:n], 10.0, {"R1": 0, "R2": 0}, ModelSpec("shared", extra)
        )
        np.testing.assert_allclose(tracker.endogenous(), expected[:, :7], rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch[n], tracker.endogenous(), rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            tracker.linear_predictors(theta), tracker.endogenous() @ theta, atol=1e-12
        )


def test_model_spec_names_and_errors():
    assert ModelSpec().names == (
        "baseline_inquire",
        "baseline_instruct",
        "inertia",
        "reciprocity",
        "command",
        "trust",
    )
    assert ModelSpec("shared", ("refusal", "recency")).statistics == ("recency", "refusal")
    assert ALL.names[-4:] == ("recency", "refusal", "trust_inquire", "trust_instruct")
    assert spec_of_theta(dict.fromkeys(ALL.names, 0.0)) == ALL
    assert ModelSpec.parse("type_specific", "refusal") == ModelSpec("type_specific", ("refusal",))
    with pytest.raises(ValueError, match="unknown statistic"):
        ModelSpec("shared", ("gossip",))
    with pytest.raises(ValueError, match="trust effects"):
        ModelSpec("per_robot")
    # the paper's single trust given to the type-specific model sets both coefficients
    v = TYPED.theta_vector(dict(zip(ModelSpec().names, THETA, strict=True)))
    np.testing.assert_array_equal(v, [*THETA, THETA[-1]])


# -- the fit -----------------------------------------------------------------------------------
@pytest.mark.parametrize("model", MODELS[1:], ids=lambda m: m.describe())
def test_extended_fit_equals_statsmodels_glm(practice_log, model):
    trials, trust = practice_log
    design = build_design(trials, trust, model=model)
    assert design.names == model.names and np.all(design.exposure[design.y > 0] > 0)
    result = fit_brem(design)
    X, y, exposure = design.poisson_rows()
    glm = sm.GLM(y, X, family=sm.families.Poisson(), exposure=exposure).fit(tol=1e-13)
    assert result.converged
    np.testing.assert_allclose(result.theta, glm.params, rtol=0, atol=1e-6)
    np.testing.assert_allclose(result.se, glm.bse, rtol=1e-6)
    assert result.loglik == pytest.approx(glm.llf - np.log(exposure[y > 0]).sum(), abs=1e-6)
    # the design rows are the definition's statistics
    trial = trials[0]
    tracker_rows = design.X[design.row_trial == 0][:4]  # the first interval's four dyads
    np.testing.assert_allclose(tracker_rows, extended_statistics([], 30.0, trust["1"], model))
    assert list(result.to_dict()["theta"]) == list(model.names)
    assert trial.trial == "1"


def test_grounding_with_an_extension_falls_back_to_an_expanded_theta_pop(practice_log):
    trials, _ = practice_log
    pop = dict(zip(ModelSpec().names, THETA, strict=True))
    g = ground(trials[:1], {"R1": 0.5, "R2": 0.5}, pop, model=ALL)  # equal trust: no fit
    assert g.source == "theta_pop" and "not identifiable" in g.reason
    assert g.theta == {
        **{k: v for k, v in pop.items() if k != "trust"},
        "recency": 0.0,
        "refusal": 0.0,
        "trust_inquire": THETA[-1],
        "trust_instruct": THETA[-1],
    }
    fit = fit_trials(trials, _, model=TYPED)
    assert set(fit.params()) == set(TYPED.names)


# -- the filter --------------------------------------------------------------------------------
def brute_force_log_f(theta, trial, bounds, robot, g, other, model, memory=30.0):
    r = ROBOTS.index(robot)
    mine = [2 * r, 2 * r + 1]
    trust = {robot: g, **other}
    events = list(trial.events)
    out, lo = [], trial.start
    for k, hi in enumerate(bounds):
        total = 0.0
        for n, e in enumerate(events):
            if lo < e.time <= hi or (k == 0 and e.time == trial.start):
                d = dyad_of(e)
                if d in mine:
                    total += extended_statistics(events[:n], memory, trust, model)[d] @ theta
        cuts = sorted({lo, hi, *(e.time for e in events if lo < e.time < hi)})
        for a, b in itertools.pairwise(cuts):
            s = extended_statistics([e for e in events if e.time <= a], memory, trust, model)
            total -= (b - a) * sum(math.exp(s[d] @ theta) for d in mine)
        out.append(total)
        lo = hi
    return out


def brute_force_filter(
    theta, trials, robot, other, model, *, drift, predict, prior0, probes=None, probe_sd=0.15
):
    posts, pi = [], None
    for trial in trials:
        if pi is None:
            pi = list(prior0)
        bounds = window_bounds(trial.start, trial.end, 10.0)
        per_g = [brute_force_log_f(theta, trial, bounds, robot, g, other, model) for g in GRID]
        for k in range(len(bounds)):
            pred = [(1 - drift) * p + drift / 11 for p in predict(pi)]
            logs = [math.log(pred[i]) + per_g[i][k] for i in range(11)]
            m = max(logs)
            w = [math.exp(x - m) for x in logs]
            pi = [x / sum(w) for x in w]
            posts.append(pi)
        if probes is not None:
            y = probes[trial.trial][robot]
            w = [
                p * math.exp(-((y - g) ** 2) / (2 * probe_sd**2))
                for p, g in zip(pi, GRID, strict=True)
            ]
            pi = [x / sum(w) for x in w]
    return np.array(posts)


def slow_drift(sd):
    def predict(pi):
        out = []
        for gi in GRID:
            total = 0.0
            for j, gj in enumerate(GRID):
                column = sum(math.exp(-((gk - gj) ** 2) / (2 * sd * sd)) for gk in GRID)
                total += pi[j] * math.exp(-((gi - gj) ** 2) / (2 * sd * sd)) / column
            out.append(total)
        return out

    return predict


@pytest.fixture(scope="module")
def short_trials():
    from app.trust.simulate import simulate_trial

    rng = np.random.default_rng(11)
    theta = np.array([-1.0, -1.3, 0.05, -0.1, 0.05, -2.0])
    trials = [
        simulate_trial(
            theta, {"R1": 0.7, "R2": 0.3}, rng, trial="a", start=0.0, end=37.5, p_comply=0.4
        ),
        simulate_trial(
            theta, {"R1": 0.2, "R2": 0.6}, rng, trial="b", start=5.0, end=40.0, p_comply=0.4
        ),
    ]
    extra = TrialLog(
        "c",
        0.0,
        30.0,
        (
            E(0.0, "H", "R1", "instruct"),
            E(1.0, "R1", "H", "refuse"),
            E(10.0, "H", "R1", "inquire"),
            E(10.0, "H", "R1", "inquire"),
            E(11.0, "R1", "H", "report"),
            E(14.0, "H", "R2", "instruct"),
            E(15.0, "R2", "H", "refuse"),
            E(20.0, "H", "R1", "instruct"),
        ),
    )
    return [*trials, extra]


CASES = [
    # (model, drift model, drift, probes)
    (TYPED, "uniform", 0.02, False),
    (ModelSpec("shared", ("recency", "refusal")), "uniform", 0.05, False),
    (ALL, "uniform", 0.0, False),
    (ModelSpec(), "mixture", 0.02, False),
    (ModelSpec(), "mixture", 0.0, False),
    (ModelSpec(), "uniform", 0.02, True),
    (ALL, "mixture", 0.1, True),
]


@pytest.mark.parametrize(("model", "drift_model", "drift", "probes"), CASES)
def test_filter_variants_equal_the_brute_force_posterior(
    short_trials, model, drift_model, drift, probes
):
    theta_map = dict(zip(ModelSpec().names, [-1.0, -1.3, 0.05, -0.1, 0.05, -2.0], strict=True))
    theta_map = {**theta_map, "recency": 0.8, "refusal": 0.4}
    if model.typed:
        theta_map = {**theta_map, "trust_inquire": -2.5, "trust_instruct": -0.7}
        del theta_map["trust"]
    theta_map = {k: v for k, v in theta_map.items() if k in model.names}
    theta = model.theta_vector(theta_map)
    g0 = {t.trial: {"R1": 0.8, "R2": 0.35} for t in short_trials}
    answers = {
        "a": {"R1": 0.3, "R2": 0.6},
        "b": {"R1": 0.9, "R2": 0.1},
        "c": {"R1": 0.5, "R2": 0.5},
    }
    results = list(
        run_filter(
            short_trials,
            theta_map,
            robots=ROBOTS,
            g0=g0,
            prior="reported",
            carry_over=True,
            drift=drift,
            model=model,
            drift_model=drift_model,
            drift_sd=0.08,
            probes=answers if probes else None,
        )
    )
    predict = slow_drift(0.08) if drift_model == "mixture" else (lambda pi: pi)
    for robot, other in (("R1", {"R2": 0.5}), ("R2", {"R1": 0.5})):
        mine = np.array([r.posterior for r in results if r.robot == robot])
        expected = brute_force_filter(
            theta,
            short_trials,
            robot,
            other,
            model,
            drift=drift,
            predict=predict,
            prior0=prior_distribution(0.8 if robot == "R1" else 0.35),
            probes=answers if probes else None,
        )
        np.testing.assert_allclose(mine, expected, rtol=0, atol=1e-9)


def test_type_specific_with_equal_effects_is_the_paper_filter(short_trials):
    theta = [-1.0, -1.3, 0.05, -0.1, 0.05, -2.0]
    shared = list(run_filter(short_trials, theta, robots=ROBOTS, drift=0.05))
    typed = list(run_filter(short_trials, [*theta, -2.0], robots=ROBOTS, drift=0.05, model=TYPED))
    for a, b in zip(shared, typed, strict=True):
        np.testing.assert_allclose(a.posterior, b.posterior, rtol=0, atol=1e-12)


def test_probe_is_refused_inside_a_trial_and_checked():
    filt = TrustFilter([-1.0, -1.3, 0.0, 0.0, 0.0, -1.0], ROBOTS)
    filt.start_trial("1", 0.0)
    with pytest.raises(RuntimeError, match="between trials"):
        filt.observe_probe({"R1": 0.5})
    filt.end_trial(10.0)
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        filt.observe_probe({"R1": 1.5})
    before = filt.posterior("R2")
    post = filt.observe_probe({"R1": 0.9})
    assert post["R1"] @ GRID > 0.75 and np.array_equal(post["R2"], before)
    with pytest.raises(ValueError, match="drift model"):
        TrustFilter([-1.0, -1.3, 0.0, 0.0, 0.0, -1.0], ROBOTS, drift_model="jumpy")


# -- the paper's model: the same numbers as before the extensions --------------------------------
# recorded with the code before the extensions existed (commit 8eac7cd) on the same trials
FIT_THETA = [
    -1.6206017582615917,
    -2.0244332809308627,
    0.15025277197958203,
    -0.28716311408701023,
    0.13088588938243734,
    -1.8765095580030113,
]
FIT_SE = [
    0.19417772454109686,
    0.20201903190536913,
    0.05916101998054806,
    0.05566903802887905,
    0.04027084301230495,
    0.252973630509434,
]
FIT_LOGLIK = -970.6957547979464
LEVELS_DEFAULT = [
    0.7022908759414235,
    0.19277363502087516,
    0.8652593435841898,
    0.7700139072633032,
    0.025004324639391184,
    0.4213352076406297,
    0.8532214779136087,
    0.1849345233814483,
    0.29123201036046714,
    0.7067518408103789,
    0.7313540306631852,
    0.3597698721697114,
    0.1061436875180521,
    0.6995152403088769,
    0.06827498315320656,
]
LEVELS_OPTIONS = [
    0.5518732422199358,
    0.09926792244657873,
    0.6082855441169753,
    0.4251497933312298,
    0.0,
    0.14601831881714236,
    0.49361334168348964,
    0.040478987102814556,
    0.12896935280080787,
    0.4434373429405033,
    0.48982483738254007,
    0.22473398006034442,
    0.0,
    0.46735979486218365,
    0.0,
]


def test_the_paper_model_gives_the_numbers_of_before():
    theta = np.array([-2.0, -2.5, 0.05, -0.1, 0.05, -1.5])
    trust = {
        str(i + 1): ({"R1": 0.9, "R2": 0.2} if i % 2 == 0 else {"R1": 0.1, "R2": 0.7})
        for i in range(6)
    }
    trials = simulate_trials(theta, trust, np.random.default_rng(99), duration=200.0)
    fit = fit_brem(build_design(trials, trust))
    # equal to the last bit on the platform they were recorded on; 1e-13 allows another libm
    np.testing.assert_allclose(fit.theta, FIT_THETA, rtol=1e-13, atol=0)
    np.testing.assert_allclose(fit.se, FIT_SE, rtol=1e-12, atol=0)
    assert fit.loglik == pytest.approx(FIT_LOGLIK, rel=1e-14)
    g0 = {t: {"R1": 0.7, "R2": 0.4} for t in trust}
    for kw, levels in (
        ({}, LEVELS_DEFAULT),
        (
            {"drift": 0.1, "prior": "reported", "carry_over": True, "risk": "cvar:0.3"},
            LEVELS_OPTIONS,
        ),
    ):
        res = list(run_filter(trials, fit.theta, robots=("R1", "R2"), g0=g0, **kw))
        np.testing.assert_allclose(
            [r.trust_level for r in res[::17]], levels, rtol=1e-12, atol=1e-15
        )
