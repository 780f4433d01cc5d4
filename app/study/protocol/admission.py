"""Admission rules: who may take part, checked before the consent page.

A visitor is admitted only if every rule holds. The server decides: it reads the browser from
the request's ``User-Agent`` (parsed by ua-parser), looks up the recruitment id
(``PROLIFIC_PID``) in the listed earlier studies of its database, and judges the device report
the check page sends (keyboard, window size, round trip measured by the page). A visitor who
fails a rule is shown that rule's page with the ``screened_out`` outcome, and counted in
``visitor_outcomes`` with the rule (nothing else about them is stored).

The defaults are the paper's game: it is played with a keyboard and a mouse on a large
window, so a touch-only device and a window below 1024 x 600 are turned away.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from app.study.protocol.base import _Model

#: the rules in the order they are checked (the first that fails is the one shown and logged)
RULES = ("earlier_study", "browser", "keyboard", "viewport", "rtt")
Rule = Literal["earlier_study", "browser", "keyboard", "viewport", "rtt", "unchecked"]


class Viewport(_Model):
    """A window's inner size in CSS pixels."""

    width: int = Field(ge=200, le=10_000)
    height: int = Field(ge=200, le=10_000)


class Admission(_Model):
    keyboard: bool = Field(
        True,
        description="a keyboard and a mouse or trackpad are needed: a touch-only device (no "
        "fine pointer and no hover) is turned away",
    )
    min_viewport: Viewport | None = Field(
        Viewport(width=1024, height=600),
        description="the smallest browser window (inner size, CSS px); null: any. A game "
        "window made smaller than this is paused behind a message until it is enlarged",
    )
    browsers: list[str] | None = Field(
        None,
        description="browser families admitted (ua-parser's names, matched case-insensitively "
        "as a part: 'chrome' admits Chrome, Chrome Mobile and HeadlessChrome); null: any",
    )
    max_rtt_ms: float | None = Field(
        None, gt=0, description="the largest median round trip to the server the check page "
        "measures, ms; null: not measured",
    )  # fmt: skip
    rtt_samples: int = Field(5, ge=1, le=20, description="round trips the check page times")
    exclude_studies: list[str] = Field(
        default_factory=list,
        description="names of earlier studies (in this database) whose participants, by "
        "PROLIFIC_PID, are turned away",
    )

    @field_validator("browsers")
    @classmethod
    def _browsers(cls, value: list[str] | None) -> list[str] | None:
        if value is not None:
            if not value:
                raise ValueError("browsers: give at least one family, or null for any")
            if any(not b.strip() for b in value):
                raise ValueError("browsers: an empty name")
        return value

    @property
    def needs_check(self) -> bool:
        """Whether the check page must run in the visitor's browser before consent."""
        return self.keyboard or self.min_viewport is not None or self.max_rtt_ms is not None


__all__ = ["RULES", "Admission", "Rule", "Viewport"]
