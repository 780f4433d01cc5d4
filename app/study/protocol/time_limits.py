"""Time limits on a participation: on the whole session and on each kind of page.

The server enforces them (every request of the participant, and the minute sweep that times
out idle participants): a participant past a limit ends with outcome ``timed_out`` and a
transition saying which limit. The pages show the time left as a countdown and say what
happens when it runs out. Game pages have the game's own ``game.time_limit``; the session
limit holds there too (checked when the game's page is next asked for). The consent page has
none: a visitor who has not agreed is not stored, so nothing can time them out.
"""

from __future__ import annotations

from pydantic import Field

from app.study.protocol.base import _Model

#: the page kinds a limit can be set for (a limit on `survey` holds on every questionnaire)
SURVEY_KINDS = ("demographics", "attention", "trust_survey", "trust_probe", "fluency",
                "nasa_tlx", "preference")  # fmt: skip


class PageLimits(_Model):
    """Minutes a participant may stay on one page of each kind (null: no limit)."""

    instructions: float | None = Field(None, gt=0, description="the instructions")
    practice: float | None = Field(
        None, gt=0, description="the practice page between games (its choice or probe)"
    )
    condition: float | None = Field(None, gt=0, description="a team's introduction")
    survey: float | None = Field(
        None, gt=0, description="every questionnaire page (demographics, attention check, "
        "trust survey and probe, fluency, NASA-TLX, preference)",
    )  # fmt: skip

    def minutes(self, kind: str) -> float | None:
        if kind in SURVEY_KINDS:
            return self.survey
        value = getattr(self, kind, None)
        return value if isinstance(value, float | int) else None


class TimeLimits(_Model):
    session_minutes: float | None = Field(
        None, gt=0, description="the whole participation, from consent; null: no limit"
    )
    pages: PageLimits = PageLimits()


__all__ = ["SURVEY_KINDS", "PageLimits", "TimeLimits"]
