"""Study protocol files (SPEC §5): the schema, its defaults (the paper's study) and the loader.

A protocol is one YAML file in `study_protocols/`. Every field has the paper's value as its
default, so a protocol only needs the lines where it departs from Li & Zhang (2024); the
shipped `study_protocols/li-zhang-2024.yaml` spells every one out. Unknown keys, wrong types,
out-of-range and inconsistent values are refused by `load_protocol` with a `ProtocolError`
that names the file, the line and the reason.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from app.game.inputs import REPAIR_STRATEGIES
from app.game.settings import GameSettings
from app.live.settings import LiveSettings
from app.participants.settings import ParticipantSettings
from app.trust.model import ModelSpec
from app.trust.risk import parse_risk
from app.trust.statistics import STATISTIC_NAMES

PROTOCOL_DIR = Path(__file__).resolve().parents[2] / "study_protocols"
DEFAULT_PROTOCOL_NAME = "li-zhang-2024"
SCHEMA_VERSION = 1

STRATEGIES = ("baseline", "trust_preserved")
#: The repair strategies the engine knows (SPEC §4); the protocol switches each on or off.
REPAIR_NAMES = REPAIR_STRATEGIES
#: The default population theta (see study_protocols/li-zhang-2024.yaml for its provenance).
THETA_POP: dict[str, float] = {
    "baseline_inquire": -2.066,
    "baseline_instruct": -2.395,
    "inertia": 0.184,
    "reciprocity": -0.255,
    "command": 0.029,
    "trust": -1.75,
}
THETA_POP_SOURCE = (
    "sartrust fit on 20 practice trials (322 commands) of the engine's scripted human, robots "
    "at 0.9/0.1, latent and reported trust 0.8/0.3: python -m app.study.theta_pop --trials 20 "
    "--seed 1 (values rounded to 3 decimals)"
)
_IDENT = re.compile(r"^[a-z][a-z0-9_]{0,39}$")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# -- SPEC §3: the trust model ---------------------------------------------------------------
class TrustModelSettings(_Model):
    """The online filter and the grounding fit."""

    window: float = Field(10.0, gt=0, description="T: window length of the online filter, s")
    memory: float = Field(30.0, gt=0, description="W: memory window of the statistics, s")
    drift: float = Field(0.02, ge=0, le=1, description="eps: drift of the predict step")
    prior: Literal["uniform", "reported"] = Field(
        "reported", description="pi_0: uniform, or centred on the trust reported after practice"
    )
    prior_sd: float = Field(0.15, gt=0, description="sd of the reported-trust prior")
    risk: str = Field("mean", description="trust level: mean | meanvar:beta | var:a | cvar:a")
    carry_over: bool = Field(
        True, description="the filter carries over between a condition's trials"
    )
    theta_pop: dict[str, float] = Field(
        default_factory=lambda: dict(THETA_POP),
        description="population theta: the grounding fallback (and the ridge prior's centre)",
    )
    theta_pop_source: str = Field(
        THETA_POP_SOURCE, description="how theta_pop was obtained (free text)"
    )
    ridge_tau: float | None = Field(
        None, gt=0, description="precision of a Gaussian prior on theta around theta_pop (MAP)"
    )
    max_se: float = Field(
        5.0, gt=0, description="a fit whose largest standard error exceeds this is unreliable"
    )
    min_commands: int = Field(
        5, ge=0, description="fewer practice commands than this: do not fit, use theta_pop"
    )
    # model extensions (docs/model.md §9); the defaults are the paper's model, li-zhang-2024
    effects: Literal["shared", "type_specific"] = Field(
        "shared", description="trust effects: one coefficient, or trust_inquire/trust_instruct"
    )
    statistics: tuple[str, ...] = Field(
        (), description="extra statistics of the model: recency, refusal"
    )
    drift_model: Literal["uniform", "mixture"] = Field(
        "uniform", description="predict step: the paper's, or slow Gaussian drift + sudden change"
    )
    drift_sd: float = Field(0.05, gt=0, description="sd of the slow drift per window (mixture)")
    probe_observation: bool = Field(
        False, description="the main-phase trust probe re-anchors the carried-over posterior"
    )
    probe_sd: float = Field(0.15, gt=0, description="sd of a probe answer around trust")

    @field_validator("statistics")
    @classmethod
    def _statistics(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        return ModelSpec("shared", tuple(value)).statistics  # known names, canonical order

    def model(self) -> ModelSpec:
        """The relational event model these settings name (app.trust.model)."""
        return ModelSpec(self.effects, self.statistics)

    @field_validator("risk")
    @classmethod
    def _risk(cls, value: str) -> str:
        return str(parse_risk(value))

    @field_validator("theta_pop")
    @classmethod
    def _theta(cls, value: dict[str, float]) -> dict[str, float]:
        missing = [n for n in STATISTIC_NAMES if n not in value]
        extra = [n for n in value if n not in STATISTIC_NAMES]
        if missing or extra:
            raise ValueError(
                f"theta_pop needs exactly the statistics {list(STATISTIC_NAMES)}"
                + (f"; missing {missing}" if missing else "")
                + (f"; unknown {extra}" if extra else "")
            )
        return {n: float(value[n]) for n in STATISTIC_NAMES}


# -- SPEC §4: shared autonomy ----------------------------------------------------------------
class RepairSettings(_Model):
    """Which trust-repair strategies (the paper's Table I) a robot deploys in a revolutionary
    period. Where two apply to the same reply the engine prefers seek confirmation over
    explanation (on a refusal) and apology over denial (after a mistake)."""

    explanation: bool = True
    seek_confirmation: bool = True
    convey_uncertainty: bool = True
    show_critical_states: bool = True
    apology: bool = True
    denial: bool = False

    def enabled(self) -> frozenset[str]:
        return frozenset(name for name in REPAIR_NAMES if getattr(self, name))


class AutonomySettings(_Model):
    autonomy_min: float = Field(0.1, ge=0, le=1, description="clip: lowest autonomy")
    autonomy_max: float = Field(0.9, ge=0, le=1, description="clip: highest autonomy")
    pem_threshold: float = Field(
        -0.01, lt=0, description="a window with D_k below this (per second) is an inflection"
    )
    initial_windows: int = Field(
        3, ge=0, description="revolutionary windows at the start of a robot's first trial"
    )
    extension_windows: int = Field(
        3, ge=0, description="revolutionary windows after the last inflection"
    )
    repair: RepairSettings = RepairSettings()

    @model_validator(mode="after")
    def _order(self) -> AutonomySettings:
        if self.autonomy_min > self.autonomy_max:
            raise ValueError(
                f"autonomy_min ({self.autonomy_min}) exceeds autonomy_max ({self.autonomy_max})"
            )
        return self


# -- SPEC §5: the procedure ------------------------------------------------------------------
class PracticeSettings(_Model):
    autonomies: tuple[float, float] = Field(
        (0.9, 0.1), description="fixed practice autonomies (the high and the low robot)"
    )
    randomise_robots: bool = Field(True, description="which robot gets which, per participant")
    min_trials: int = Field(1, ge=1)
    max_trials: int = Field(5, ge=1)

    @field_validator("autonomies")
    @classmethod
    def _levels(cls, value: tuple[float, float]) -> tuple[float, float]:
        for level in value:
            if not 0 <= level <= 1:
                raise ValueError(f"autonomy {level} is outside [0, 1]")
        return value

    @model_validator(mode="after")
    def _range(self) -> PracticeSettings:
        if self.min_trials > self.max_trials:
            raise ValueError(
                f"min_trials ({self.min_trials}) exceeds max_trials ({self.max_trials})"
            )
        return self


class Condition(_Model):
    id: str = Field(description="identifier in the data (never shown to the participant)")
    strategy: Literal["baseline", "trust_preserved"]
    label: str = Field(min_length=1, max_length=40, description="the neutral name participants see")
    autonomy: AutonomySettings | None = Field(
        None,
        description="this condition's own autonomy settings (e.g. no repair, for an ablation); "
        "null: the protocol's",
    )

    @field_validator("id")
    @classmethod
    def _ident(cls, value: str) -> str:
        if not _IDENT.match(value):
            raise ValueError(f"condition id {value!r} must be lower-case letters, digits, _")
        return value


class MainSettings(_Model):
    conditions: tuple[Condition, ...] = Field(
        (
            Condition(id="baseline", strategy="baseline", label="Team A"),
            Condition(id="trust_preserved", strategy="trust_preserved", label="Team B"),
        ),
        min_length=1,
    )
    trials_per_condition: int = Field(6, ge=1, le=50)
    scenario_seeds: tuple[int, ...] | None = Field(
        None,
        description="the main phase's scenarios, the same for every participant; "
        "null: drawn per participant",
    )
    dropout_after_minutes: float = Field(
        60.0, gt=0, description="a participant idle this long counts as a dropout"
    )

    @model_validator(mode="after")
    def _check(self) -> MainSettings:
        ids = [c.id for c in self.conditions]
        labels = [c.label for c in self.conditions]
        if len(set(ids)) != len(ids):
            raise ValueError(f"condition ids must be unique, got {ids}")
        if len(set(labels)) != len(labels):
            raise ValueError(f"condition labels must be unique, got {labels}")
        if (
            self.scenario_seeds is not None
            and len(self.scenario_seeds) != self.trials_per_condition
        ):
            raise ValueError(
                f"scenario_seeds has {len(self.scenario_seeds)} seeds for "
                f"{self.trials_per_condition} trials per condition"
            )
        return self


class Item(_Model):
    """One 0–10 (or min–max) rating question."""

    id: str
    text: str = Field(min_length=1)
    low: str = Field("0 - Not at all", description="anchor of the lowest answer")
    high: str = Field("10 - Totally", description="anchor of the highest answer")
    min: int = 0
    max: int = 10
    required: bool = True

    @field_validator("id")
    @classmethod
    def _ident(cls, value: str) -> str:
        if not _IDENT.match(value):
            raise ValueError(f"item id {value!r} must be lower-case letters, digits, _")
        return value

    @model_validator(mode="after")
    def _range(self) -> Item:
        if self.min >= self.max:
            raise ValueError(f"item {self.id}: min ({self.min}) must be below max ({self.max})")
        return self


def _unique(items: tuple[Item, ...], what: str) -> None:
    ids = [i.id for i in items]
    if len(set(ids)) != len(ids):
        raise ValueError(f"{what} item ids must be unique, got {ids}")


AGREE_LOW = "0 - Not at all agree"
AGREE_HIGH = "10 - Totally agree"


class TrustSurvey(_Model):
    """After practice, once per robot ({robot} in the text is the robot's name)."""

    text: str = "To what degree do you accept {robot}'s decisions?"
    low: str = "0 - Not at all"
    high: str = "10 - Completely"
    min: int = 0
    max: int = 10


_FLUENCY = (
    Item(
        id="easy",
        text="It was easy to complete the tasks with this team.",
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="helpful",
        text="The robots were helpful in completing the tasks.",
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="trust",
        text="I trusted the robots' awareness of the situation.",
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="member",
        text="The robots acted like members of the team.",
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
    Item(
        id="improve",
        text="The robots' responses helped improve my trust in them.",
        low=AGREE_LOW,
        high=AGREE_HIGH,
    ),
)


class Surveys(_Model):
    trust: TrustSurvey = TrustSurvey()
    fluency: tuple[Item, ...] = Field(_FLUENCY, min_length=1)
    preference_text: str = "Which team would you rather work with in the future?"

    @field_validator("fluency")
    @classmethod
    def _ids(cls, value: tuple[Item, ...]) -> tuple[Item, ...]:
        _unique(value, "fluency")
        return value


class ChoiceItem(_Model):
    id: str
    text: str
    choices: tuple[str, ...] = Field(min_length=2)
    required: bool = True


class Demographics(_Model):
    enabled: bool = False
    age: bool = Field(True, description="ask the age in years (18-120)")
    choices: tuple[ChoiceItem, ...] = (
        ChoiceItem(
            id="gender",
            text="Gender",
            choices=("Female", "Male", "Non-binary", "Prefer not to say"),
        ),
        ChoiceItem(
            id="gaming",
            text="How often do you play video games?",
            choices=("Never", "Rarely", "Monthly", "Weekly", "Daily"),
        ),
    )


class TrustProbe(_Model):
    """After every main-phase trial: trust in each robot (the filter's ground truth); with
    `in_practice` also after every practice trial, and grounding then fits each practice trial
    with the trust reported after it (SPEC §3)."""

    enabled: bool = False
    in_practice: bool = Field(False, description="ask it after every practice trial as well")
    text: str = "Right now, to what degree do you accept {robot}'s decisions?"
    min: int = 0
    max: int = 10


_TLX = (
    Item(
        id="mental",
        text="How mentally demanding was the task?",
        low="0 - Very low",
        high="10 - Very high",
    ),
    Item(
        id="physical",
        text="How physically demanding was the task?",
        low="0 - Very low",
        high="10 - Very high",
    ),
    Item(
        id="temporal",
        text="How hurried or rushed was the pace of the task?",
        low="0 - Very low",
        high="10 - Very high",
    ),
    Item(
        id="performance",
        text="How successful were you in accomplishing what you were asked to do?",
        low="0 - Perfect",
        high="10 - Failure",
    ),
    Item(
        id="effort",
        text="How hard did you have to work to accomplish your level of performance?",
        low="0 - Very low",
        high="10 - Very high",
    ),
    Item(
        id="frustration",
        text="How insecure, discouraged, irritated, stressed and annoyed were you?",
        low="0 - Very low",
        high="10 - Very high",
    ),
)


class NasaTlx(_Model):
    """Raw (unweighted) NASA-TLX after each condition, on the protocol's 0–10 scale."""

    enabled: bool = False
    items: tuple[Item, ...] = _TLX

    @field_validator("items")
    @classmethod
    def _ids(cls, value: tuple[Item, ...]) -> tuple[Item, ...]:
        _unique(value, "NASA-TLX")
        return value


class AttentionCheck(_Model):
    id: str
    text: str
    expected: int = Field(description="the only correct answer on the 0-10 scale")
    after: Literal["instructions", "practice", "condition"] = Field(
        "condition", description="shown after the instructions, practice or each condition"
    )


class AttentionChecks(_Model):
    enabled: bool = False
    items: tuple[AttentionCheck, ...] = (
        AttentionCheck(
            id="attention_1",
            text="To show that you are reading carefully, please answer 7 here.",
            expected=7,
        ),
    )
    max_failures: int = Field(
        0, ge=0, description="more failed checks than this: the participant is excluded"
    )
    on_exclusion: Literal["flag", "end"] = Field(
        "flag", description="flag: keep going, marked excluded; end: go to the debrief now"
    )


class Completion(_Model):
    code: str | None = Field(
        None,
        description="one completion code for everybody (Prolific style); null: per participant",
    )
    redirect_url: str | None = Field(
        None,
        description="where the debrief sends the participant; {code} and {PROLIFIC_PID} are filled in",
    )
    debrief: str = (
        "Thank you for taking part. In this study we compared two ways robots adapt how much they "
        "follow your instructions: one team kept a fixed level, the other inferred your trust "
        "from your messages and adjusted itself, explaining its choices when your trust dropped."
    )

    @field_validator("redirect_url")
    @classmethod
    def _url(cls, value: str | None) -> str | None:
        if value is not None and not value.startswith(("https://", "http://")):
            raise ValueError("redirect_url must be an http(s) URL")
        return value


class Limits(_Model):
    """Bounds on what anonymous visitors of the study link can make the server do."""

    max_live_trials: int = Field(
        200, ge=1, description="study trials pending/running/paused at once; beyond: 'full'"
    )
    max_entries_per_minute: int = Field(
        120, ge=1, description="new participants per minute; beyond: 'try again shortly'"
    )


class Texts(_Model):
    title: str = "Search and rescue with robots"
    consent: str = (
        "You are invited to take part in a research study on how people work with robot "
        "teammates. You will play a short search-and-rescue game several times and answer a "
        "few questions; it takes about 45 minutes. Your messages to the robots and your "
        "answers are recorded under a pseudonymous code. You may stop at any time."
    )
    consent_agree: str = "I have read the above and agree to take part."
    instructions: str = (
        "An earthquake hit the area. With two robots, R1 and R2, you must search every "
        "building, treat the injured victims (only you can) and have the robots carry them "
        "to the shelter, and shut down a gas leak before the building explodes. Fire blocks a "
        "building's entrance until a robot puts it out. Only the robots can sense the gas. "
        "Ask a robot what it is doing with Status?, or send it to a building with Go!; a robot "
        "may refuse an instruction when it believes something else is more urgent."
    )


class Protocol(_Model):
    """A whole study. Defaults reproduce Li & Zhang (2024)."""

    schema_version: Literal[1] = SCHEMA_VERSION
    name: str = DEFAULT_PROTOCOL_NAME
    description: str = (
        "Within-subject comparison of Baseline SA and Trust-preserved SA (6 trials each, order "
        "counterbalanced) after a free practice phase with robots at autonomy 0.9 and 0.1."
    )
    texts: Texts = Texts()
    game: GameSettings = GameSettings()
    trust: TrustModelSettings = TrustModelSettings()
    autonomy: AutonomySettings = AutonomySettings()
    practice: PracticeSettings = PracticeSettings()
    main: MainSettings = MainSettings()
    surveys: Surveys = Surveys()
    demographics: Demographics = Demographics()
    trust_probe: TrustProbe = TrustProbe()
    nasa_tlx: NasaTlx = NasaTlx()
    attention_checks: AttentionChecks = AttentionChecks()
    completion: Completion = Completion()
    live: LiveSettings = LiveSettings()
    limits: Limits = Limits()
    #: the synthetic participants of `sartrust simulate` / `sartrust bots` (docs/participants.md)
    participants: ParticipantSettings = ParticipantSettings()

    def autonomy_for(self, condition_id: str) -> AutonomySettings:
        """The autonomy settings of a condition: its own, or the protocol's."""
        return self.condition(condition_id).autonomy or self.autonomy

    def condition(self, condition_id: str) -> Condition:
        for c in self.main.conditions:
            if c.id == condition_id:
                return c
        raise KeyError(condition_id)


# -- loading -----------------------------------------------------------------------------------
class ProtocolError(ValueError):
    """A protocol file that cannot be used: `file`, 1-based `line` (or None) and `reason`."""

    def __init__(self, file: str, line: int | None, reason: str) -> None:
        self.file, self.line, self.reason = file, line, reason
        where = f"{file}:{line}" if line is not None else file
        super().__init__(f"{where}: {reason}")


def _check_duplicates(node: yaml.Node, file: str) -> None:
    if isinstance(node, yaml.MappingNode):
        seen: set[Any] = set()
        for key, value in node.value:
            if isinstance(key, yaml.ScalarNode):
                if key.value in seen:
                    raise ProtocolError(
                        file, key.start_mark.line + 1, f"duplicate key {key.value!r}"
                    )
                seen.add(key.value)
            _check_duplicates(value, file)
    elif isinstance(node, yaml.SequenceNode):
        for item in node.value:
            _check_duplicates(item, file)


def _line_of(root: yaml.Node | None, loc: tuple[int | str, ...]) -> int | None:
    """The line of the YAML node at Pydantic error location `loc` (or of its nearest parent)."""
    if root is None:
        return None
    node: yaml.Node = root
    line = node.start_mark.line + 1
    for part in loc:
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                if isinstance(key, yaml.ScalarNode) and key.value == str(part):
                    line = key.start_mark.line + 1
                    node = value
                    break
            else:
                continue  # a union/validator tag in loc, or a missing key: stay at the parent
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int):
            if 0 <= part < len(node.value):
                node = node.value[part]
                line = node.start_mark.line + 1
            else:
                break
        else:
            continue
    return line


def parse_protocol(text: str, file: str = "<protocol>") -> Protocol:
    """Validate protocol `text` (YAML); a bad one raises ProtocolError with file and line."""
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        raise ProtocolError(file, line, f"not valid YAML: {exc.problem or exc}") from None
    except yaml.YAMLError as exc:
        raise ProtocolError(file, None, f"not valid YAML: {exc}") from None
    if root is None:
        raise ProtocolError(file, 1, "the file is empty")
    _check_duplicates(root, file)
    data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise ProtocolError(file, root.start_mark.line + 1, "a protocol is a mapping of sections")
    try:
        return Protocol.model_validate(data)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        loc = tuple(err["loc"])
        path = ".".join(str(p) for p in loc)
        message = err["msg"]
        if err["type"] == "extra_forbidden":
            message = f"unknown setting {loc[-1]!r}"
        elif err["type"] == "missing":
            message = f"missing setting {loc[-1]!r}"
        reason = f"{path}: {message}" if path else message
        more = exc.error_count() - 1
        if more:
            reason += f" (and {more} more problem{'s' if more > 1 else ''})"
        raise ProtocolError(file, _line_of(root, loc), reason) from None


def load_protocol(path: str | Path | None = None) -> Protocol:
    """Load and validate a protocol file; a bare name is looked up in `study_protocols/`.

    Without a path, the default protocol (the paper's study) is loaded.
    """
    if path is None:
        path = DEFAULT_PROTOCOL_NAME
    p = Path(path)
    if not p.exists() and p.suffix == "" and (PROTOCOL_DIR / f"{p}.yaml").exists():
        p = PROTOCOL_DIR / f"{p}.yaml"
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ProtocolError(
            str(path), None, f"cannot read the file: {exc.strerror or exc}"
        ) from None
    except UnicodeDecodeError:
        raise ProtocolError(str(path), None, "the file is not UTF-8 text") from None
    return parse_protocol(text, str(p))


def default_protocol() -> Protocol:
    return load_protocol(None)


__all__ = [
    "DEFAULT_PROTOCOL_NAME",
    "PROTOCOL_DIR",
    "REPAIR_NAMES",
    "AutonomySettings",
    "Condition",
    "Item",
    "MainSettings",
    "PracticeSettings",
    "Protocol",
    "ProtocolError",
    "RepairSettings",
    "Surveys",
    "TrustModelSettings",
    "default_protocol",
    "load_protocol",
    "parse_protocol",
]
