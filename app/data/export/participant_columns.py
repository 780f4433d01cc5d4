"""The per-participant files: participants, pages, surveys, fits, trust, and the
protocol-dependent analysis-ready ``participants_wide.csv`` (`wide_table`)."""

from __future__ import annotations

from collections.abc import Sequence

from app.constants import ROBOTS
from app.data.export.schema import (
    EXCLUDED_BY,
    FIT_PARAMETERS,
    GROUNDING_SOURCES,
    PARAMETER_SOURCES,
    PARTICIPANT,
    PARTICIPANT_OUTCOMES,
    PARTICIPANT_STATUSES,
    PHASES,
    TRIAL,
    TRUST_MODELS,
    TRUST_REPORT_SOURCES,
    Column,
    Table,
    boolean,
    integer,
    moment,
    number,
    string,
    to_participant,
    to_trial,
)
from app.data.study_models import STORED_INTERACTION_KINDS, VISITOR_OUTCOMES

PARTICIPANTS = Table(
    "participants",
    "participant",
    "Everyone who entered a study, whatever happened after; nobody is dropped.",
    (
        PARTICIPANT,
        string("study", "the study (protocol name) the participant entered", required=True),
        string(
            "status",
            "active (still going, or left without finishing), completed (reached the "
            "debrief), excluded (by an experimenter, or sent to the debrief by the attention "
            "rule), withdrawn, dropped",
            enum=PARTICIPANT_STATUSES,
            required=True,
        ),
        string(
            "status_reason",
            "why the participant has that status, in words: the experimenter's exclusion with "
            "who, when and their reason; the attention rule with the failures; a withdrawal "
            "(also after the debrief); a dropout",
        ),
        boolean(
            "excluded",
            "excluded: by an experimenter, or by the attention rule (also when allowed to "
            "continue)",
        ),
        boolean("withdrawn", "withdrew from the study"),
        integer("order_row", "counterbalancing row (index into the protocol's condition orders)"),
        string("condition_order", "condition ids in the order played, joined by |"),
        string("prolific_pid", "PROLIFIC_PID of the study link (crowdsourcing id), if given"),
        string("crowd_study_id", "STUDY_ID of the study link, if given"),
        string("crowd_session_id", "SESSION_ID of the study link, if given"),
        moment("started_at", "when the participant entered (UTC)"),
        moment("ended_at", "when the participant reached the debrief (UTC); empty if not"),
        moment("last_seen_at", "the last change of the participant's record (UTC)"),
        integer("position", "index of the page the participant is on (or ended on)", minimum=0),
        string("page", "slug of that page"),
        integer("practice_trials", "practice trials finished", minimum=0),
        integer("attention_failures", "attention checks failed", minimum=0),
        number(
            "reported_trust_R1",
            "trust in R1 reported after practice, scaled to [0, 1]",
            minimum=0,
            maximum=1,
        ),
        number(
            "reported_trust_R2",
            "trust in R2 reported after practice, scaled to [0, 1]",
            minimum=0,
            maximum=1,
        ),
        string("grounding", "where the filter's theta came from", enum=GROUNDING_SOURCES),
        integer("seed", "the participant's assignment seed (practice robots, scenarios, orders)"),
        string(
            "outcome",
            "how the participation ended: completed, failed_attention (ended by the attention "
            "rule), timed_out (no move for main.dropout_after_minutes), withdrawn; empty while "
            "it goes on",
            enum=PARTICIPANT_OUTCOMES,
        ),
        string(
            "outcome_code",
            "the code the participant was shown for that outcome (the protocol's outcomes:), "
            "empty when it has none",
        ),
        string(
            "excluded_by",
            "who excluded the participant: experimenter (on the console; see "
            "console_actions.csv) or attention_rule; empty if not excluded",
            enum=EXCLUDED_BY,
        ),
        string(
            "exclusion_reason",
            "the experimenter's reason as typed, or the attention rule's count",
        ),
        string(
            "team_labels",
            "the team name each condition had for this participant, condition=name joined "
            "by | (main.label_order counterbalanced: rotated apart from the condition)",
        ),
    ),
    primary_key=("participant",),
)

CONSOLE_ACTIONS = Table(
    "console_actions",
    "console action",
    "Every experimenter's action on the console concerning the exported study (exclusions, "
    "ended games, status changes, ...): who, when, what on which target and why. "
    "`status_reason` and `exclusion_reason` of participants.csv quote the exclusions.",
    (
        integer("action_id", "the action's id (in log order)", required=True),
        moment("at", "when (UTC)"),
        string("experimenter", "the experimenter's account (email)"),
        string("action", "what was done (participant excluded, trial ended, study closed, ...)"),
        string("target_kind", "study, participant, trial or account"),
        string("target", "the target: a study's slug, a participant's code, a trial's id"),
        string("study", "the study (protocol name) concerned"),
        string("participant", "the participant's code when the target is a participant"),
        string("reason", "the reason the experimenter typed"),
        string("data", "details as JSON (e.g. the status before)"),
    ),
    primary_key=("action_id",),
    foreign_keys=(to_participant(),),
)

VISITORS = Table(
    "visitor_outcomes",
    "visitor turned away",
    "Every visit of the study link that ended before consent: screened out by an admission "
    "rule, or the study full. Visitors have not consented, so nothing identifies them: the "
    "study, the outcome, the rule with what was measured, the time.",
    (
        integer("visit", "the visit's id (in log order)", required=True, minimum=1),
        moment("at", "when (UTC)"),
        string("study", "the study (protocol name)"),
        string("outcome", "screened_out or study_full", enum=VISITOR_OUTCOMES, required=True),
        string("rule", "screened_out: the admission rule that failed (earlier_study, browser, "
               "keyboard, viewport, rtt); study_full: study_full"),
        string("reason", "what was measured, e.g. 'viewport: 900x700 below 1024x600'"),
    ),
    primary_key=("visit",),
)  # fmt: skip

INTERACTIONS = Table(
    "interactions",
    "interaction event",
    "What each page's script reported: the tab hidden or shown, the window blurred or "
    "focused, fullscreen entered or left, the window resized, a page loaded, and round-trip "
    "samples to the server (as jsPsych's interaction data).",
    (
        PARTICIPANT,
        integer("event", "1-based number of the event within the participant", required=True,
                minimum=1),
        integer("page_position", "the page's index in the participant's sequence", minimum=0),
        string("page", "the page's slug (a game page: trial-b1-t2, practice)"),
        string("kind", "load, hidden, visible, blur, focus, fullscreen_enter, fullscreen_exit, "
               "resize, rtt; admission: the device check before consent (window size, median "
               "round trip)", enum=STORED_INTERACTION_KINDS, required=True),
        integer("tick", "the game's tick when it happened (game pages)", minimum=0),
        number("value", "rtt, admission: the measured round trip of a request to the server", unit="ms",
               minimum=0),
        integer("width", "the window's inner width then", unit="px", minimum=0),
        integer("height", "the window's inner height then", unit="px", minimum=0),
        number("client_ms", "the page's clock when it happened (ms since the page loaded)",
               unit="ms", minimum=0),
        moment("received_at", "when the server stored it (UTC)"),
    ),
    primary_key=("participant", "event"),
    foreign_keys=(to_participant(),),
)  # fmt: skip

PAGES = Table(
    "pages",
    "page visit",
    "Every page a participant was on, from the page-to-page transitions. A visit ends at the "
    "next transition; the current page of a participant has no end.",
    (
        PARTICIPANT,
        integer(
            "visit", "1-based number of the visit within the participant", required=True, minimum=1
        ),
        integer("page_position", "the page's index in the participant's page sequence", minimum=0),
        string("page", "the page's slug (kind, block b1.., trial t1.., item)"),
        string("kind", "the page's kind (consent, practice, trial, fluency, ...)"),
        string(
            "reason_entered", "what moved the participant here (entered, submitted ..., trial ...)"
        ),
        moment("entered_at", "when the participant arrived (UTC)"),
        moment("left_at", "when the participant left (UTC); empty for the current page"),
        number("seconds", "left_at - entered_at", unit="s", minimum=0),
    ),
    primary_key=("participant", "visit"),
    foreign_keys=(to_participant(),),
)

SURVEYS = Table(
    "surveys",
    "answer",
    "Every answer to every item of every page: consent, demographics, the trust survey, "
    "trust probes, the fluency questionnaire, NASA-TLX, attention checks, the practice "
    "choice and the preference.",
    (
        PARTICIPANT,
        integer(
            "answer",
            "1-based number of the answer within the participant",
            required=True,
            minimum=1,
        ),
        integer("page_position", "index of the page in the participant's sequence", minimum=0),
        string("page", "the page's slug"),
        string("instrument", "the questionnaire (the page's kind)"),
        string("condition", "condition id (answers about a condition)"),
        integer("trial", "the game number the answer follows (trust probes), empty otherwise"),
        string("item", "the item's id", required=True),
        string("robot", "the robot rated (trust items r1, r2)", enum=ROBOTS),
        string("value", "the answer as given"),
        number("numeric", "the answer as a number (rating items)"),
        number("scale_min", "the item's lowest rating (from the protocol)"),
        number("scale_max", "the item's highest rating (from the protocol)"),
        moment("answered_at", "when the page was submitted (UTC)"),
    ),
    primary_key=("participant", "answer"),
    foreign_keys=(to_participant(),),
)

FITS = Table(
    "fits",
    "statistic per participant",
    "Grounding (SPEC §5 step 4): the theta each participant's filter used, per statistic, with "
    "the practice fit's estimate and standard error when it ran, or the fallback theta_pop "
    "and the reason. With the trust-dynamics model (`model`) one row per parameter of that "
    "model (the six statistics, the outcome gains `gain_<kind>`, relaxation, drift, report "
    "noise, the person-level spreads, the idle drain, ...): the value the participant's filter "
    "used, and the practice fit's estimate, standard error and whether it identified the "
    "parameter or held it at the population value, as the fit reports them.",
    (
        PARTICIPANT,
        string(
            "statistic",
            "the statistic, or (trust-dynamics) the model's parameter",
            enum=FIT_PARAMETERS,
            required=True,
        ),
        string(
            "source",
            "fit (the participant's own) or theta_pop (the fallback: with trust-dynamics "
            "the protocol's population parameters)",
            enum=GROUNDING_SOURCES,
        ),
        number("theta", "the value the filter used (trust-dynamics dispersion empty: Poisson)"),
        number(
            "fit_theta",
            "the practice fit's estimate (empty: no fit ran, or trust-dynamics did not fit it); "
            "trust-dynamics: on the natural scale, the population value where not identified",
        ),
        number("fit_se", "its standard error (empty: not identified)"),
        boolean("converged", "the fit converged"),
        number(
            "loglik", "the fit's log likelihood (trust-dynamics: marginal, over the latent trust)"
        ),
        integer("n_commands", "practice commands the fit saw", minimum=0),
        string("reason", "why theta_pop, or how the fit went"),
        string("model", "the participant's trust model", enum=TRUST_MODELS),
        boolean(
            "identified",
            "trust-dynamics: the practice identified the parameter (its posterior sd below half "
            "its prior sd); empty: the paper's model, or no fit ran",
        ),
        string(
            "fit_source",
            "trust-dynamics: where the fit's estimate comes from: fit, or population (held at "
            "the protocol's population value)",
            enum=PARAMETER_SOURCES,
        ),
        string("not_identified", "trust-dynamics: why the fit did not identify it"),
    ),
    primary_key=("participant", "statistic"),
    foreign_keys=(to_participant(),),
)

TRUST = Table(
    "trust",
    "reported trust per game per robot",
    "Reported trust in SPEC §6 form (`trial,receiver,trust`, trust in [0, 1]): for practice "
    "games the trust the grounding fitted with (the practice probe after that game where "
    "the protocol asked it, else the trust survey), for main games the trust probe where "
    "asked. `sartrust fit` reads this file as it is.",
    (
        TRIAL,
        string("receiver", "the robot", enum=ROBOTS, required=True),
        number("trust", "reported trust, 0-10 answer scaled to [0, 1]", minimum=0, maximum=1),
        PARTICIPANT,
        string("phase", "practice or main", enum=PHASES),
        string(
            "source",
            "survey (after practice) or probe (after that game)",
            enum=TRUST_REPORT_SOURCES,
        ),
    ),
    primary_key=("trial", "receiver"),
    foreign_keys=(to_trial(), to_participant()),
)


def wide_table(conditions: Sequence[str], items: Sequence[str], tlx: Sequence[str] = ()) -> Table:
    """``participants_wide.csv`` for these condition ids, fluency items and NASA-TLX items."""
    cols: list[Column] = [
        PARTICIPANT,
        string("status", "as in participants.csv", enum=PARTICIPANT_STATUSES),
        string("condition_order", "condition ids in the order played, joined by |"),
        string("preference", "the condition preferred (its id)", enum=tuple(conditions) or None),
    ]
    for c in conditions:
        cols += [
            integer(f"{c}_trials", f"{c}: games with an outcome", minimum=0),
            integer(f"{c}_successes", f"{c}: successful games", minimum=0),
            number(
                f"{c}_success_rate", f"{c}: successes / games with an outcome", minimum=0, maximum=1
            ),
            number(
                f"{c}_duration",
                f"{c}: mean duration of the successful games (empty: none succeeded)",
                unit="s",
                minimum=0,
            ),
            number(f"{c}_commands", f"{c}: mean commands (inquire + instruct) per game", minimum=0),
        ]
        cols += [number(f"{c}_{item}", f"{c}: fluency item {item}") for item in items]
        cols += [number(f"{c}_tlx_{item}", f"{c}: NASA-TLX item {item}") for item in tlx]
    return Table(
        "participants_wide",
        "participant",
        "One analysis-ready row per participant: per condition the success rate, the mean "
        "duration of successful games, mean commands and each questionnaire item; the "
        "preference. Main-phase games with an outcome count (replaced and invalid games do "
        "not). Columns depend on the protocol's conditions and items.",
        tuple(cols),
        primary_key=("participant",),
        foreign_keys=(to_participant(),),
    )


DEFAULT_WIDE = wide_table(
    ("baseline", "trust_preserved"), ("easy", "helpful", "trust", "member", "improve")
)
