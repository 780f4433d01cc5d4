"""The one description of every exported file and column.

``datapackage.json`` (a Frictionless Data Package with a Table Schema per file), ``codebook.md``
and the file sections of ``docs/data.md`` are all rendered from :data:`TABLES` (and, for the
protocol-dependent ``participants_wide.csv``, from :func:`wide_table`), so they cannot disagree
with each other or with the files: the writers take their headers from here too.

Types are Table Schema types: ``string``, ``integer``, ``number``, ``boolean`` (``true`` /
``false``), ``datetime`` (ISO 8601, UTC, ``Z``). An empty cell is a missing value.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from app.constants import ROBOTS

TYPES = ("string", "integer", "number", "boolean", "datetime")

PHASES = ("practice", "main")
TRIAL_STATUSES = ("pending", "running", "paused", "ended", "invalid", "interrupted")
PARTICIPANT_STATUSES = ("active", "completed", "excluded", "withdrawn", "dropped")
EVENT_TYPES = ("inquire", "instruct", "report", "comply", "refuse", "repair")
ACTORS = ("H", "R1", "R2")
STRATEGIES = ("baseline", "trust_preserved", "fixed_repair")
PERIODS = ("evolutionary", "revolutionary")
GROUNDING_SOURCES = ("fit", "theta_pop")
STATISTICS = (
    "baseline_inquire",
    "baseline_instruct",
    "inertia",
    "reciprocity",
    "command",
    "trust",
)
POSTERIOR_GRID = tuple(round(0.1 * i, 1) for i in range(11))


@dataclass(frozen=True, slots=True)
class Column:
    name: str
    type: str
    description: str
    unit: str | None = None
    enum: tuple[str, ...] | None = None
    required: bool = False
    minimum: float | None = None
    maximum: float | None = None

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f"column {self.name}: unknown type {self.type!r}")


@dataclass(frozen=True, slots=True)
class ForeignKey:
    fields: tuple[str, ...]
    table: str
    reference: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Table:
    name: str  # the file is NAME.csv
    row: str  # "one row per ..."
    description: str
    columns: tuple[Column, ...]
    primary_key: tuple[str, ...] = ()
    foreign_keys: tuple[ForeignKey, ...] = ()
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def file(self) -> str:
        return f"{self.name}.csv"

    @property
    def header(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.columns)

    def column(self, name: str) -> Column:
        for c in self.columns:
            if c.name == name:
                return c
        raise KeyError(name)


def string(name: str, description: str, **kw) -> Column:
    return Column(name, "string", description, **kw)


def integer(name: str, description: str, **kw) -> Column:
    return Column(name, "integer", description, **kw)


def number(name: str, description: str, **kw) -> Column:
    return Column(name, "number", description, **kw)


def boolean(name: str, description: str, **kw) -> Column:
    return Column(name, "boolean", description, **kw)


def moment(name: str, description: str, **kw) -> Column:
    return Column(name, "datetime", description, **kw)


def _to_participant() -> ForeignKey:
    return ForeignKey(("participant",), "participants", ("participant",))


def _to_trial() -> ForeignKey:
    return ForeignKey(("trial",), "trials", ("trial",))


PARTICIPANT = string(
    "participant", "the participant's pseudonymous code (opaque, random)", required=True
)
TRIAL = integer("trial", "the game's id (the key of trials.csv)", required=True)
TICK = integer("tick", "game tick (10 Hz) it happened at; 0 is the trial start", minimum=0)
POSITION_IN_TICK = integer(
    "position", "order within the tick (log order = tick, position)", minimum=0
)
GAME_TIME = number("time", "game time since the trial start", unit="s", minimum=0)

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
            "debrief), excluded (sent to the debrief by an attention rule), withdrawn, dropped",
            enum=PARTICIPANT_STATUSES,
            required=True,
        ),
        string("status_reason", "why the participant has that status, in words"),
        boolean("excluded", "flagged by an attention-check rule (also when allowed to continue)"),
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
    ),
    primary_key=("participant",),
)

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
    foreign_keys=(_to_participant(),),
)

TRIALS = Table(
    "trials",
    "game",
    "Every game a participant played (practice and main), including games that were "
    "replaced after a server restart or marked invalid. `trial,start,end` is the SPEC §6 "
    "trials file: `sartrust fit` and `sartrust infer` read this file as it is.",
    (
        TRIAL,
        number("start", "start of the game in game time (always 0)", unit="s", minimum=0),
        number(
            "end",
            "end of the game: the outcome's time, or the last committed time if it has none",
            unit="s",
            minimum=0,
        ),
        PARTICIPANT,
        string("phase", "practice or main", enum=PHASES),
        string("condition", "condition id (main phase)"),
        string("condition_label", "the condition's neutral name as participants saw it"),
        string("strategy", "shared-autonomy strategy of the condition (baseline, trust_preserved)"),
        integer("block", "0-based place of the condition in the participant's order", minimum=0),
        integer(
            "index",
            "1-based number of the game within its phase (practice) or condition",
            minimum=1,
        ),
        integer("seed", "the scenario seed (the same scenarios in both conditions)"),
        string("status", "the game's final status", enum=TRIAL_STATUSES),
        string("status_reason", "why it has that status"),
        boolean("success", "the team succeeded (empty: no outcome)"),
        string("outcome_reason", "how the game ended (success, explosion, time_limit, ...)"),
        number("duration", "game time at the outcome (empty: no outcome)", unit="s", minimum=0),
        integer("commands", "commands sent by the human: inquire + instruct", minimum=0),
        integer("inquire", "inquire events (Status?)", minimum=0),
        integer("instruct", "instruct events (Go to building X)", minimum=0),
        integer("events", "relational events of the game (rows in events.csv)", minimum=0),
        integer("inputs", "inputs of the game (rows in inputs.csv)", minimum=0),
        integer("replaces", "the interrupted trial this one replaces (restart policy replace)"),
        integer("replaced_by", "the trial that replaced this one"),
        boolean("replaced", "this game was interrupted and replaced by another"),
        boolean(
            "invalid", "this game was marked invalid (paused past the limit, or never connected)"
        ),
        number("paused_seconds", "wall time spent paused", unit="s", minimum=0),
        moment("started_at", "when the game started (UTC)"),
        moment("ended_at", "when it ended (UTC)"),
    ),
    primary_key=("trial",),
    foreign_keys=(_to_participant(),),
)

EVENTS = Table(
    "events",
    "relational event",
    "Every message of every game (SPEC §2). The first six columns are exactly SPEC §6's "
    "events file, so `sartrust fit DIR/events.csv --trials DIR/trials.csv --trust "
    "DIR/trust.csv` and `sartrust infer` read it as it is. Rows are in log order per trial.",
    (
        TRIAL,
        GAME_TIME,
        string("sender", "who sent the message", enum=ACTORS, required=True),
        string("receiver", "who received it", enum=ACTORS, required=True),
        string("type", "the message's type (SPEC §2)", enum=EVENT_TYPES, required=True),
        number("weight", "the event's weight (1 unless stated)", minimum=0),
        TICK,
        POSITION_IN_TICK,
        string("text", "the message as shown"),
        string("strategy", "the repair strategy (repair events)"),
    ),
    primary_key=("trial", "tick", "position"),
    foreign_keys=(_to_trial(),),
)

INPUTS = Table(
    "inputs",
    "input",
    "Every input applied to a game (the participant's and the server's), with the tick it "
    "applied at: with the trial's seed this replays the game exactly.",
    (
        TRIAL,
        TICK,
        POSITION_IN_TICK,
        GAME_TIME,
        integer("seq", "the participant client's sequence number (empty for server inputs)"),
        string("source", "participant or controller", enum=("participant", "controller")),
        string("kind", "the input's kind (move, search, inquire, instruct, ...)"),
        boolean("accepted", "the game accepted it"),
        string("reason", "why it was rejected"),
        string("payload", "the input as JSON"),
        moment("received_at", "when the server received it (UTC)"),
    ),
    primary_key=("trial", "tick", "position"),
    foreign_keys=(_to_trial(),),
)

GAME_EVENTS = Table(
    "game_events",
    "game event",
    "Game actions and state changes (moves, sub-tasks, rejections, outcome...). Not "
    "relational events.",
    (
        TRIAL,
        TICK,
        POSITION_IN_TICK,
        GAME_TIME,
        string("kind", "what happened"),
        string("actor", "who did it (H, R1, R2; empty for the world)"),
        string("data", "details as JSON"),
    ),
    primary_key=("trial", "tick", "position"),
    foreign_keys=(_to_trial(),),
)

WINDOWS = Table(
    "windows",
    "trust-filter window per robot",
    "The online trust filter (SPEC §3) in every main-phase game of both conditions: the "
    "posterior over the grid 0, 0.1, ..., 1 at the end of each window, and what the "
    "strategy decided for the next window (SPEC §4).",
    (
        TRIAL,
        string("robot", "the robot", enum=ROBOTS, required=True),
        integer("window", "1-based window number within the game", required=True, minimum=1),
        number("t_start", "window start", unit="s", minimum=0),
        number("t_end", "window end", unit="s", minimum=0),
        TICK,
        *(
            number(f"p{i}", f"posterior probability of trust = {g:g}", minimum=0, maximum=1)
            for i, g in enumerate(POSTERIOR_GRID)
        ),
        number("mean", "posterior mean of trust", minimum=0, maximum=1),
        number(
            "level",
            "trust level from the posterior (the protocol's risk measure)",
            minimum=0,
            maximum=1,
        ),
        number("autonomy", "autonomy decided for the next window", minimum=0, maximum=1),
        number("derivative", "D_k = (L_k - L_{k-1}) / window length", unit="1/s"),
        boolean("inflection", "D_k fell below the PEM threshold"),
        string("period", "punctuated-equilibrium period of the window", enum=PERIODS),
        string(
            "repair", "repair strategies active in the next window, joined by | (none: no repair)"
        ),
        integer("condition_window", "window number counted over the condition's games", minimum=1),
        integer("n_events", "relational events of the robot's dyads in the window", minimum=0),
    ),
    primary_key=("trial", "robot", "window"),
    foreign_keys=(_to_trial(),),
)

LATENT_TRUST = Table(
    "latent_trust",
    "synthetic participant's latent trust per window per robot",
    "Ground truth of synthetic participants (`sartrust simulate`, `sartrust bots --db`; "
    "docs/participants.md): their own trust in each robot, on the trust filter's windows, in "
    "every game they played (practice too), so the filter's estimates in windows.csv can be "
    "scored against it. Empty for people.",
    (
        TRIAL,
        string("robot", "the robot", enum=ROBOTS, required=True),
        integer("window", "1-based window number within the game", required=True, minimum=1),
        number("t_start", "window start", unit="s", minimum=0),
        number("t_end", "window end (the last window ends at the outcome)", unit="s", minimum=0),
        number(
            "trust_mean",
            "time average over the window of the latent trust in force",
            minimum=0,
            maximum=1,
        ),
        number("trust_end", "latent trust in force at the window's end", minimum=0, maximum=1),
        string("model", "the participant model that produced it"),
        integer("model_seed", "the synthetic participant's seed", minimum=0),
    ),
    primary_key=("trial", "robot", "window"),
    foreign_keys=(_to_trial(),),
)

AUTONOMY = Table(
    "autonomy",
    "autonomy change",
    "Every change of a robot's autonomy or repair strategies (`initial` at the start of "
    "each game).",
    (
        TRIAL,
        TICK,
        GAME_TIME,
        string("robot", "the robot", enum=ROBOTS, required=True),
        integer(
            "change",
            "1-based order of the change within the trial and tick",
            required=True,
            minimum=1,
        ),
        number("level", "autonomy from this tick on (empty: unchanged)", minimum=0, maximum=1),
        string(
            "repair",
            "repair strategies from this tick on, joined by | (none: no repair; empty: unchanged)",
        ),
        string("source", "initial or controller", enum=("initial", "controller")),
    ),
    primary_key=("trial", "tick", "robot", "change"),
    foreign_keys=(_to_trial(),),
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
    foreign_keys=(_to_participant(),),
)

FITS = Table(
    "fits",
    "statistic per participant",
    "Grounding (SPEC §5 step 4): the theta each participant's filter used, per statistic, with "
    "the practice fit's estimate and standard error when it ran, or the fallback theta_pop "
    "and the reason.",
    (
        PARTICIPANT,
        string("statistic", "the statistic", enum=STATISTICS, required=True),
        string(
            "source",
            "fit (the participant's own) or theta_pop (the fallback)",
            enum=GROUNDING_SOURCES,
        ),
        number("theta", "the value the filter used"),
        number("fit_theta", "the practice fit's estimate (empty: no fit ran)"),
        number("fit_se", "its standard error"),
        boolean("converged", "the fit converged"),
        number("loglik", "the fit's log likelihood"),
        integer("n_commands", "practice commands the fit saw", minimum=0),
        string("reason", "why theta_pop, or how the fit went"),
    ),
    primary_key=("participant", "statistic"),
    foreign_keys=(_to_participant(),),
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
            "source", "survey (after practice) or probe (after that game)", enum=("survey", "probe")
        ),
    ),
    primary_key=("trial", "receiver"),
    foreign_keys=(_to_trial(), _to_participant()),
)

TABLES: tuple[Table, ...] = (
    PARTICIPANTS,
    PAGES,
    TRIALS,
    EVENTS,
    INPUTS,
    GAME_EVENTS,
    WINDOWS,
    LATENT_TRUST,
    AUTONOMY,
    SURVEYS,
    FITS,
    TRUST,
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
        foreign_keys=(_to_participant(),),
    )


DEFAULT_WIDE = wide_table(
    ("baseline", "trust_preserved"), ("easy", "helpful", "trust", "member", "improve")
)
