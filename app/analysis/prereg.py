"""A pre-registration document from a protocol, in the shape of OSF's Preregistration template
(Study information, Design plan, Sampling plan, Variables, Analysis plan, Other).

Everything that the protocol determines (conditions, counterbalancing, trials, measures,
exclusion rules, the primary tests and their correction) is written from it; what it cannot
know (authors, existing data) is left as a line for the researcher to fill in, marked
``[to fill in]``.
"""

from __future__ import annotations

from typing import Any

from app.study.protocol.analysis import OBJECTIVE_MEASURES

FILL = "[to fill in]"

TEST_TEXT = {
    "gee": "a generalized estimating equation over games (participant as cluster, exchangeable "
    "working correlation, robust standard errors): outcome ~ condition + period + game within "
    "block + order of conditions; {family}",
    "paired_t": "a paired t-test of the participants' per-condition means, with Cohen's d_z and "
    "its exact 95% confidence interval",
    "two_sample_t": "a two-sample t-test of the participants' per-condition means (the "
    "original paper's test; it treats the conditions as independent samples), with Cohen's d",
    "wilcoxon": "a Wilcoxon signed-rank test, with the matched-pairs rank-biserial correlation "
    "and its percentile-bootstrap 95% confidence interval",
    "binomial": "an exact binomial test of the preference against 1/2, with the Clopper–Pearson "
    "95% interval of the proportion",
}

MEASURE_TEXT = {
    "success_rate": "success (the team rescued every injured victim and shut the gas before the "
    "explosion and the time limit), per game; per participant and condition, the share of "
    "successful games",
    "duration": "duration of successful games (s of game time)",
    "commands": "commands sent per game (Status? inquiries and Go! instructions)",
    "commands_per_minute": "commands per minute of game (commands / game time), so that longer "
    "games do not count as more commands",
    "preference": "the team the participant would rather work with (one answer at the end)",
}


def _measure(protocol: Any, m: str) -> str:
    if m in MEASURE_TEXT:
        return MEASURE_TEXT[m]
    for item in protocol.surveys.fluency:
        if item.id == m:
            return f'the fluency item "{item.text}" ({item.min}–{item.max}), after each condition'
    for item in protocol.nasa_tlx.items:
        if f"tlx_{item.id}" == m:
            return f'the NASA-TLX item "{item.text}" ({item.min}–{item.max}), after each condition'
    return m


def _test(p: Any) -> str:
    family = (
        "Binomial family, logit link; the effect is the odds ratio"
        if p.measure == "success_rate"
        else "Gaussian family, identity link; the effect is the difference of means"
    )
    return TEST_TEXT[p.test].format(family=family)


def preregistration(protocol: Any, *, source: str = "") -> str:
    """The pre-registration of `protocol` as Markdown."""
    plan = protocol.analysis
    main = protocol.main
    conds = main.conditions
    k = len(conds)
    lines: list[str] = []
    add = lines.append
    add(f"# Preregistration: {protocol.texts.title}")
    add("")
    add(
        f"Written by `sartrust protocol plan` from the protocol `{protocol.name}`"
        + (f" ({source})" if source else "")
        + ", in the shape of OSF's Preregistration template. Lines marked "
        f"{FILL} are for the researchers."
    )
    add("")
    add("## 1. Study information")
    add("")
    add(f"**Title.** {protocol.texts.title}")
    add("")
    add(f"**Authors.** {FILL}")
    add("")
    add(f"**Description.** {protocol.description}")
    add("")
    add("**Hypotheses.**")
    add("")
    for n, p in enumerate(plan.primary, start=1):
        said = p.hypothesis or f"{p.measure} differs between the conditions"
        add(f"- H{n} ({p.measure}, {p.test}): {said}")
    add("")
    add("## 2. Design plan")
    add("")
    add("**Study type.** Experiment: participants are assigned to the order of conditions by "
        "the server.")  # fmt: skip
    add("")
    add(
        "**Blinding.** Participants see each condition only under its neutral label ("
        + ", ".join(f"{c.label}" for c in conds)
        + "); they are not told which strategy a label stands for. The analysis is run by "
        "`sartrust analyze` on the exported data, with the conditions' identifiers."
    )
    add("")
    add(
        f"**Study design.** Within-subject, {k} condition(s) ("
        + "; ".join(f"`{c.id}`: {c.strategy} shared autonomy, shown as {c.label}" for c in conds)
        + f"), {main.trials_per_condition} games per condition, after a practice phase of "
        f"{protocol.practice.min_trials}–{protocol.practice.max_trials} games with the robots "
        f"at autonomy {protocol.practice.autonomies[0]} and {protocol.practice.autonomies[1]}."
        + (" The same scenarios are met in every condition." if main.scenario_seeds is None
           else f" Scenario seeds: {', '.join(map(str, main.scenario_seeds))}.")
    )  # fmt: skip
    add("")
    add(
        "**Randomization.** The order of conditions is counterbalanced by a balanced Latin "
        "square over the participants who complete the study (each new participant takes the "
        "least-used order); which robot is the high-autonomy one in practice is "
        + ("randomised per participant." if protocol.practice.randomise_robots else "fixed.")
    )
    add("")
    add("## 3. Sampling plan")
    add("")
    add(f"**Existing data.** {FILL} (e.g. registration prior to creation of data)")
    add("")
    add(
        "**Data collection procedures.** Participants take part online through the study link "
        f"(`/study/...`); a participant inactive for {main.dropout_after_minutes:g} minutes is "
        "counted as a dropout and their counterbalancing slot released."
    )
    add("")
    size = f"{plan.sample_size} participants who complete the study" if plan.sample_size else FILL
    add(f"**Sample size.** {size}")
    add("")
    add(f"**Sample size rationale.** {plan.sample_size_rationale or FILL} "
        "(`sartrust power` simulates the study's tests by sample size.)")  # fmt: skip
    add("")
    add(f"**Stopping rule.** {plan.stopping_rule or FILL}")
    add("")
    add("## 4. Variables")
    add("")
    add("**Manipulated variables.** The shared-autonomy strategy: " + ", ".join(
        f"`{c.id}` ({c.strategy})" for c in conds) + ".")  # fmt: skip
    add("")
    add("**Measured variables.**")
    add("")
    for m in protocol.measures():
        add(f"- `{m}`: {_measure(protocol, m)}")
    add("")
    add(
        "**Indices.** Per participant and condition, the mean of the games (success share, "
        "mean duration of the successful games, mean commands per game, commands per minute "
        "as total commands over total game minutes); questionnaire items are analysed one by one."
    )
    add("")
    add("## 5. Analysis plan")
    add("")
    add("**Statistical models.** Confirmatory tests (the condition effect):")
    add("")
    for n, p in enumerate(plan.primary, start=1):
        add(f"- H{n}, `{p.measure}`: {_test(p)}.")
    add("")
    add(
        "Reported beside them as exploratory: the paired t-test of every objective measure and "
        "questionnaire item, the Wilcoxon signed-rank test of every questionnaire item, the GEE "
        "of every per-game outcome (success, duration, commands, commands per minute) with its "
        "period, game and order terms, and the preference test. The original paper's "
        "two-sample t-tests are reported as its replication only."
    )
    add("")
    add("**Transformations.** None beyond the indices above; commands per minute divides a "
        "game's commands by its length in minutes.")  # fmt: skip
    add("")
    correction = (
        "no correction" if plan.correction == "none"
        else f"the {plan.correction} correction (statsmodels' multipletests)"
    )  # fmt: skip
    add(
        f"**Inference criteria.** Two-sided tests at α = {plan.alpha:g}, with {correction} "
        "within each family: the confirmatory family (the tests above), and separately the "
        "exploratory objective, questionnaire, preference and design-effect families and the "
        "replication's two-sample t-tests."
    )
    add("")
    checks = protocol.attention_checks
    exclusion = (
        f"A participant failing more than {checks.max_failures} of the "
        f"{len(checks.items)} attention check(s) is excluded"
        + (" and sent to the debrief." if checks.on_exclusion == "end" else " (flagged).")
        if checks.enabled
        else "No attention checks."
    )
    add(
        f"**Data exclusion.** {exclusion} Participants who do not complete the study, withdraw "
        "or are excluded by the experimenter (with a logged reason) are not analysed; each is "
        "listed with the reason in the report. Games marked invalid (paused past the limit) "
        "or replaced after a server restart do not count."
    )
    add("")
    add(
        "**Missing data.** A participant without a value in a condition is left out of that "
        "measure's paired tests (and listed); the duration of a condition without a successful "
        "game is missing. The GEE uses every game with a value."
    )
    add("")
    add(f"**Exploratory analysis.** {plan.exploratory}")
    add("")
    add("## 6. Other")
    add("")
    objective = ", ".join(OBJECTIVE_MEASURES)
    add(
        "The trust model (Bayesian relational event model) and the robots' adaptation are "
        f"specified in the protocol file itself; the objective measures ({objective}) come "
        "from the server's log of every game."
    )
    add("")
    return "\n".join(lines)


__all__ = ["preregistration"]
