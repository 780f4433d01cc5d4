"""How a participation ends: one named outcome per way, each with its own code and/or redirect.

Crowdsourcing sites pay by outcome. Prolific, for one, lets a study list several completion
codes, each with an action (approve and pay, screen-out payment, request a return, manually
review); a participant enters the code their outcome shows, or is redirected to
``https://app.prolific.com/submissions/complete?cc=CODE``. The protocol's ``outcomes:`` names
the code and redirect of each outcome; ``action`` says what the researcher set up on the site
for it and chooses the words the participant reads (``text`` replaces them).

- ``completed``: reached the debrief. Its code defaults to ``completion.code``, else a code
  drawn per participant; its redirect to ``completion.redirect_url``.
- ``failed_attention``: sent to the end by the attention-check rule (``on_exclusion: end``).
- ``timed_out``: no move for ``main.dropout_after_minutes`` (a dropout); shown when they return.
- ``withdrawn``: used their withdraw link.
- ``screened_out``: refused by an admission rule before consent (nothing is stored about them).
- ``study_full``: arrived when the study had all the completers it needs (nothing stored).

Every outcome without a code of its own shows none: the words of its action say what to do on
the recruitment site instead (return the submission, for example).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from app.data.outcome_names import STORED_OUTCOMES, VISITOR_OUTCOMES
from app.i18n import N_
from app.i18n.text import Text
from app.study.protocol.base import RedirectUrl, _Model

#: every outcome, in the order the console and the codebook list them
OUTCOME_NAMES = (*STORED_OUTCOMES, *VISITOR_OUTCOMES)
OutcomeName = Literal[
    "completed", "failed_attention", "timed_out", "withdrawn", "screened_out", "study_full"
]

Action = Literal["approve", "screen_out", "return", "review"]

#: what the participant is told to do on the recruitment site, per action (with a code, and
#: without one); ``text`` of an outcome replaces them
ACTION_TEXTS: dict[str, tuple[str, str]] = {
    "approve": (
        N_(
            "Please enter this code on the site you were recruited on (on Prolific: paste it into "
            "the study's completion box), or press the button below to go back there."
        ),
        N_("Please go back to the site you were recruited on and mark the study as completed."),
    ),
    "screen_out": (
        N_(
            "Please enter this code on the site you were recruited on (on Prolific: paste it into "
            "the study's completion box) so that you are paid for your time so far."
        ),
        N_(
            "Please return your submission on the site you were recruited on (on Prolific: "
            "“Return submission” on the study's page), so that it does not count against you."
        ),
    ),
    "return": (
        N_(
            "Please enter this code on the site you were recruited on (on Prolific: paste it into "
            "the study's completion box)."
        ),
        N_(
            "Please return your submission on the site you were recruited on (on Prolific: "
            "“Return submission” on the study's page), so that it does not count against you."
        ),
    ),
    "review": (
        N_(
            "Please enter this code on the site you were recruited on (on Prolific: paste it into "
            "the study's completion box); the researchers will review your submission."
        ),
        N_(
            "Please tell the site you were recruited on that you have finished; the researchers "
            "will review your submission."
        ),
    ),
}


class Outcome(_Model):
    code: str | None = Field(
        None,
        min_length=1,
        max_length=64,
        description="the code shown for this outcome (on Prolific: one of the study's "
        "completion codes); null: none (completed: completion.code, else per participant)",
    )
    redirect_url: RedirectUrl | None = Field(
        None,
        description="where the outcome's page sends the participant; {code} and "
        "{PROLIFIC_PID} are filled in (completed: completion.redirect_url)",
    )
    action: Action = Field(
        description="what the code does on the recruitment site (default: the outcome's own)"
    )
    text: Text | None = Field(
        None, description="what the participant is told to do; null: the action's words"
    )

    def instructions(self, has_code: bool) -> str:
        if self.text:
            return self.text
        with_code, without = ACTION_TEXTS[self.action]
        return with_code if has_code else without


#: each outcome's action when the protocol names none
DEFAULT_ACTIONS: dict[str, str] = {
    "completed": "approve",
    "failed_attention": "review",
    "timed_out": "return",
    "withdrawn": "return",
    "screened_out": "screen_out",
    "study_full": "return",
}


class Outcomes(_Model):
    completed: Outcome = Outcome(action="approve")
    failed_attention: Outcome = Outcome(action="review")
    timed_out: Outcome = Outcome(action="return")
    withdrawn: Outcome = Outcome(action="return")
    screened_out: Outcome = Outcome(action="screen_out")
    study_full: Outcome = Outcome(action="return")

    @model_validator(mode="before")
    @classmethod
    def _actions(cls, data: Any) -> Any:
        """An outcome given without `action` takes its own default action."""
        if isinstance(data, dict):
            data = dict(data)
            for name, value in data.items():
                if isinstance(value, dict) and "action" not in value and name in DEFAULT_ACTIONS:
                    data[name] = {**value, "action": DEFAULT_ACTIONS[name]}
        return data

    def of(self, name: str) -> Outcome:
        if name not in OUTCOME_NAMES:
            raise KeyError(name)
        outcome: Outcome = getattr(self, name)
        return outcome


__all__ = [
    "ACTION_TEXTS",
    "DEFAULT_ACTIONS",
    "OUTCOME_NAMES",
    "VISITOR_OUTCOMES",
    "Action",
    "Outcome",
    "OutcomeName",
    "Outcomes",
]
