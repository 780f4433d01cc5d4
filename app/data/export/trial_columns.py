"""The per-trial files: trials, events, inputs, game events, windows, latent trust, autonomy,
seen outcomes, idle exposures."""

from __future__ import annotations

from app.data.export.schema import (
    ACTORS,
    AUTONOMY_SOURCES,
    EVENT_TYPES,
    GAME_TIME,
    INPUT_KINDS,
    INPUT_SOURCES,
    LOG_KEY,
    LOGGED,
    PARTICIPANT,
    PERIODS,
    PHASES,
    POSITION_IN_TICK,
    POSTERIOR_GRID,
    ROBOT,
    TICK,
    TRIAL,
    TRIAL_STATUSES,
    WINDOW,
    WINDOW_KEY,
    WINDOW_START,
    Table,
    boolean,
    integer,
    moment,
    number,
    string,
    to_participant,
    to_trial,
)
from app.trust.outcomes import SEEN_KINDS

TRIALS = Table(
    "trials",
    "game",
    "Every game a participant played (practice and main), including games that were "
    "replaced after a server restart or marked invalid. `trial,start,end` is the SPEC §6 "
    "trials file: `sartrust fit` and `sartrust infer` read this file as it is, and "
    "`sartrust infer --model trust-dynamics` the time between trials from `created_at` and "
    "`ended_at` (with `--reported-at` the last practice game's `ended_at`).",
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
        string(
            "condition_label",
            "the condition's label in the protocol (with main.label_order counterbalanced, "
            "the participant saw team_label)",
        ),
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
        moment(
            "created_at",
            "when the trial was created, its page reached (UTC): the trust-dynamics model's "
            "time between trials runs from the previous trial's ended_at to here",
        ),
        moment("started_at", "when the game started (UTC)"),
        moment("ended_at", "when it ended (UTC)"),
        string(
            "team_label",
            "the team name this participant saw for the condition (main phase; counterbalanced "
            "apart from the condition when main.label_order is counterbalanced)",
        ),
    ),
    primary_key=("trial",),
    foreign_keys=(to_participant(),),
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
    primary_key=LOG_KEY,
    foreign_keys=(to_trial(),),
)

INPUTS = Table(
    "inputs",
    "input",
    "Every input applied to a game (the participant's and the server's), with the tick it "
    "applied at: with the trial's seed this replays the game exactly.",
    (
        *LOGGED,
        integer("seq", "the participant client's sequence number (empty for server inputs)"),
        string("source", "participant or controller", enum=INPUT_SOURCES),
        string("kind", "the input's kind (move, search, inquire, instruct, ...)", enum=INPUT_KINDS),
        boolean("accepted", "the game accepted it"),
        string("reason", "why it was rejected"),
        string("payload", "the input as JSON"),
        moment("received_at", "when the server received it (UTC)"),
    ),
    primary_key=LOG_KEY,
    foreign_keys=(to_trial(),),
)

GAME_EVENTS = Table(
    "game_events",
    "game event",
    "Game actions and state changes (moves, sub-tasks, rejections, outcome...). Not "
    "relational events.",
    (
        *LOGGED,
        string("kind", "what happened"),
        string("actor", "who did it (H, R1, R2; empty for the world)"),
        string("data", "details as JSON"),
    ),
    primary_key=LOG_KEY,
    foreign_keys=(to_trial(),),
)

WINDOWS = Table(
    "windows",
    "trust-filter window per robot",
    "The online trust filter (SPEC §3) in every main-phase game of both conditions: the "
    "posterior over the grid 0, 0.1, ..., 1 at the end of each window, and what the "
    "strategy decided for the next window (SPEC §4).",
    (
        TRIAL,
        ROBOT,
        WINDOW,
        WINDOW_START,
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
    primary_key=WINDOW_KEY,
    foreign_keys=(to_trial(),),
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
        ROBOT,
        WINDOW,
        WINDOW_START,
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
    primary_key=WINDOW_KEY,
    foreign_keys=(to_trial(),),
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
        ROBOT,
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
        string("source", "initial or controller", enum=AUTONOMY_SOURCES),
    ),
    primary_key=("trial", "tick", "robot", "change"),
    foreign_keys=(to_trial(),),
)

OUTCOMES = Table(
    "outcomes",
    "outcome a game's view showed a robot achieve or fail",
    "What the participant's map showed the robots achieve or fail, besides their messages "
    "(`app.autonomy.seen`): a success of the robot that put a fire out, searched a building, "
    "delivered a victim to the shelter or shut the gas leak, and a failure of both robots "
    "when the game was lost (the explosion or the time limit), from game_events.csv, in log "
    "order, in every game (practice too): what the trust-dynamics model reads beside the "
    "messages, live and in the practice grounding. `trial,time,robot,kind` is that model's "
    "outcomes file: `sartrust fit --model trust-dynamics --outcomes outcomes.csv` (and `infer`) "
    "read this file as it is.",
    (
        TRIAL,
        GAME_TIME,
        ROBOT,
        string("kind", "success or failure", enum=SEEN_KINDS, required=True),
        PARTICIPANT,
    ),
    foreign_keys=(to_trial(),),
)

EXPOSURES = Table(
    "exposures",
    "stretch in which a game's view showed a robot idle",
    "What the participant's view showed a robot do between outcomes: the seconds it was seen "
    "idle (heading for, or standing at, a building that needs nobody as far as the view tells: "
    "searched, no fire, no victim waiting, not the gas leak the view shows), one row per robot "
    "and second of game time in which it was (in a study game a second its live filter's "
    "window ends in is split there, as the filter took it; in a practice game whose "
    "grounding read its idle time, at the grounding fit's window ends, the grounding's "
    "`idle_window`, as the fit took it), in every game (practice too). "
    "Not stored: each "
    "game is replayed from its seed and inputs.csv (the game is exact and seeded) and the human "
    "view of every tick judged as the study's server judges it live "
    "(`app.autonomy.seen.IdleWatch`), so these are the exposures the trust-dynamics filter "
    "read live when its idle drain was on. `trial,time,robot,seconds` is the trust-dynamics "
    "model's exposures file: `sartrust fit --model trust-dynamics --exposures exposures.csv` "
    "(and `infer`) read this file as it is.",
    (
        TRIAL,
        number(
            "time",
            "end of the stretch: the time of its last idle view (the stretch lies in the "
            "second of game time, or the part of it up to a window end, ending at or after it)",
            unit="s",
            minimum=0,
        ),
        ROBOT,
        number(
            "seconds",
            "seconds of the stretch the view showed the robot idle (up to the second's length)",
            unit="s",
            minimum=0,
        ),
        PARTICIPANT,
    ),
    primary_key=("trial", "robot", "time"),
    foreign_keys=(to_trial(),),
)
