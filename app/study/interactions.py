"""Interaction data of a participant's pages (as jsPsych records it): tab hidden and shown,
window blurred and focused, fullscreen entered and left, window resized, and round-trip
samples to the server. The page's script sends them in batches; this module checks a batch
and summarises a participant's events (time hidden, blurs, median round trip). Pure."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from statistics import median
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from app.data.study_models import INTERACTION_KINDS

#: at most this many events in one batch (the script sends 50 and a round-trip sample)
MAX_EVENTS = 60


class InteractionIn(BaseModel):
    """One event as the page sends it."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: str

    @field_validator("kind")
    @classmethod
    def _kind(cls, value: str) -> str:
        if value not in INTERACTION_KINDS:
            raise ValueError(f"unknown kind {value[:24]!r}: one of {', '.join(INTERACTION_KINDS)}")
        return value

    value: float | None = Field(None, ge=0, le=600_000)  # rtt: milliseconds
    tick: int | None = Field(None, ge=0, le=100_000_000)  # the game's tick (game pages)
    t: float | None = Field(None, ge=0, le=1e11)  # the page's clock, ms since it loaded
    width: int | None = Field(None, ge=0, le=100_000)
    height: int | None = Field(None, ge=0, le=100_000)


class InteractionBatch(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    events: list[InteractionIn] = Field(max_length=MAX_EVENTS)


class BadBatch(ValueError):
    """A batch that cannot be stored: the reason, in words (nothing of it is stored)."""


def parse_batch(body: Any) -> list[InteractionIn]:
    """The events of a JSON batch (``{"events": [...]}``), or `BadBatch` naming the problem."""
    try:
        return list(InteractionBatch.model_validate(body).events)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(part) for part in first["loc"])
        raise BadBatch(f"{where}: {first['msg']}") from None


def summarise(events: Iterable[Sequence[Any]]) -> dict[str, Any]:
    """A participant's events (kind, page, page clock ms, value) in order: seconds hidden (each
    hidden to the next visible on the same page), blurs, fullscreen exits, resizes and the
    median round trip (ms)."""
    hidden = 0.0
    since: tuple[str, float] | None = None
    counts = {"blurs": 0, "fullscreen_exits": 0, "resizes": 0}
    rtts: list[float] = []
    for kind, page, t, value in events:
        if kind == "hidden" and t is not None:
            since = (page, float(t))
        elif kind == "visible" and since is not None and t is not None:
            if since[0] == page and float(t) >= since[1]:
                hidden += (float(t) - since[1]) / 1000.0
            since = None
        elif kind == "blur":
            counts["blurs"] += 1
        elif kind == "fullscreen_exit":
            counts["fullscreen_exits"] += 1
        elif kind == "resize":
            counts["resizes"] += 1
        elif kind == "rtt" and value is not None:
            rtts.append(float(value))
    return {
        "hidden_s": round(hidden, 1),
        **counts,
        "rtt_ms": round(median(rtts), 1) if rtts else None,
    }


__all__ = ["MAX_EVENTS", "BadBatch", "InteractionIn", "parse_batch", "summarise"]
